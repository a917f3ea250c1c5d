# facedyn: two commands do everything on a fresh machine with python3 >= 3.11 and PyPI.
#   make demo   install (once), run the workflow on the synthetic demo clip, print where outputs are
#   make test   install (once, with test tools), ruff, pytest, snakemake --lint, dry run
#   make grid SPEAKER=s1   get one GRID speaker into data/grid/s1 (checked against kept SHA-256s)
# The rules call the package through script adapters run by Snakemake's own interpreter, so
# nothing here (or in the README's commands) needs the venv on PATH.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
CORES ?= 2
# The workflow config `make demo` and `make report` run (the tests point it at a tiny one).
CONFIG ?= config/config.yaml
# Arguments of pytest in `make test` (default: the whole suite as configured in pyproject.toml).
PYTEST_ARGS ?=
# pytest-xdist workers of `make test`: one more than the cores. Each test file is one group,
# the files sharing a session's workflow run one group (tests/conftest.py), the longest groups
# first. With one per core the cores idled for 15 % of the suite (a worker waiting on SLURM's
# polls, on a subprocess, or alone at the end); with one more they are busy 99.5 % of it.
TEST_WORKERS ?= $(shell echo $$(( $(CORES) + 1 )))
# GRID: the speaker, the base URL of the corpus record's files (a mirror works the same), and
# a copy already on disk that is checked and linked instead of downloading.
SPEAKER ?= s1
GRID_URL ?= https://zenodo.org/records/3625687/files
GRID_LOCAL ?= $(wildcard ../shared/data/grid/$(SPEAKER))

.PHONY: demo test report lint bench-install install landmarks-install landmarks-litert grid clean
install: $(STAMP)

# pip check, allowing only the requirements mediapipe 0.10.14 and ai-edge-litert 2.4.1 declare
# but the face mesh never imports (left out on purpose; see requirements-landmarks*.lock).
PIP_CHECK_UNUSED := ^(mediapipe 0[.]10[.]14 requires (jax|jaxlib|opencv-contrib-python|sounddevice)|ai-edge-litert 2[.]4[.]1 requires (backports-strenum|ml-dtypes|protobuf)), which is not installed[.]$$
pip-check = out="$$($(BIN)/python -m pip check)"; \
	bad="$$(printf '%s\n' "$$out" | grep -Ev '$(PIP_CHECK_UNUSED)|^No broken requirements found[.]$$')"; \
	if [ -n "$$bad" ]; then printf '%s\n' "$$bad"; exit 1; fi; echo "pip check: ok"

# The litert engine of facedyn.tracking.landmarks: the runtime (requirements-landmarks-litert.lock) and
# the three models of the mediapipe 0.10.14 wheel (Apache-2.0; its licence is copied beside
# them), fetched once here, checked against the wheel's SHA-256, extracted into
# $(VENV)/share/facedyn/models, where facedyn finds them (sys.prefix); nothing at run time.
MP_WHEEL := mediapipe-0.10.14-cp312-cp312-manylinux_2_17_x86_64.manylinux2014_x86_64.whl
MP_WHEEL_SHA256 := 9b1e72d754cd9e1b4b88d80ec9ead2f1cbe8424b7f883d3bda53341b982a9f8b
LANDMARK_MODELS := $(VENV)/share/facedyn/models
LANDMARK_MODEL_FILES := face_detection/face_detection_short_range.tflite \
	face_landmark/face_landmark.tflite face_landmark/face_landmark_with_attention.tflite
define litert-install
	$(BIN)/python -m pip install --quiet --no-deps -r requirements-landmarks-litert.lock
	@if ! ( cd $(LANDMARK_MODELS) 2>/dev/null && ls $(notdir $(LANDMARK_MODEL_FILES)) ) \
			>/dev/null 2>&1; then \
		tmp="$$(mktemp -d)" && trap 'rm -rf "$$tmp"' EXIT && \
		$(BIN)/python -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.12 \
			--platform manylinux_2_17_x86_64 -d "$$tmp" mediapipe==0.10.14 && \
		echo "$(MP_WHEEL_SHA256)  $$tmp/$(MP_WHEEL)" | sha256sum --check --quiet && \
		$(BIN)/python -c 'import sys, zipfile, pathlib; z = zipfile.ZipFile(sys.argv[1]); \
			d = pathlib.Path(sys.argv[2]); d.mkdir(parents=True, exist_ok=True); \
			[(d / n.rsplit("/", 1)[1]).write_bytes(z.read(n)) for n in sys.argv[3:]]; \
			(d / "LICENSE.mediapipe").write_bytes(z.read("mediapipe-0.10.14.dist-info/LICENSE"))' \
			"$$tmp/$(MP_WHEEL)" $(LANDMARK_MODELS) \
			$(addprefix mediapipe/modules/,$(LANDMARK_MODEL_FILES)) && \
		echo "landmarks: models extracted into $(LANDMARK_MODELS)"; fi
endef

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip>=24"

# Reinstall only when a lock or the project metadata change (idempotent second run).
# The facial landmarks (facedyn.tracking.landmarks, Apache-2.0 models) come with the install: the
# mediapipe 0.10.14 face mesh where its wheel exists (CPython <= 3.12), else the litert engine
# (the same models on ai-edge-litert, see litert-install above).
PY_LT_313 := $(shell $(if $(wildcard $(BIN)/python),$(BIN)/python,$(PYTHON)) -c "import sys; print(int(sys.version_info < (3, 13)))" 2>/dev/null)
# pip byte-compiles every module it installs, one file after the other (about 39 s of
# requirements.lock's 60 s here); the locks are installed without it and compileall then
# compiles the same files with one process per core (a fresh make install on 2 cores:
# 48-52 s against 59 s), less the packages' own test suites (2617 of the 8683 modules, in
# folders named test or tests, which nothing imports: 14.6 s of compiling against 22.1 s).
$(STAMP): requirements.lock requirements-landmarks.lock requirements-landmarks-litert.lock \
		pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --no-deps --no-compile -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation --no-index -e .
ifeq ($(PY_LT_313),1)
	$(BIN)/python -m pip install --quiet --no-deps --no-compile -r requirements-landmarks.lock
else
	@echo "landmarks: no mediapipe 0.10.14 wheel for this Python; installing the litert engine"
	$(litert-install)
endif
	$(BIN)/python -m compileall -q -j 0 -x '/tests?/' \
		"$$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_path("purelib"))')"
	@$(pip-check)
	touch $@

# the workflow, then its report from the same Snakemake (--report-after-run: one start-up and
# one plan instead of two; the same report, byte for byte)
demo: $(STAMP)
	$(BIN)/snakemake --cores $(CORES) --profile profiles/default --configfile $(CONFIG) \
		--report results/report.html --report-after-run
	@$(BIN)/python -m facedyn outputs --config $(CONFIG)

report: $(STAMP)
	$(BIN)/snakemake --cores $(CORES) --profile profiles/default --configfile $(CONFIG) \
		--report results/report.html
	@echo "report: results/report.html"

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/snakemake --lint

# One BLAS thread per process: the workflow tests run Snakemake jobs side by side on 2 cores,
# and oversubscribed BLAS threads made the identification tests several times slower.
test: $(STAMP)
	$(BIN)/ruff check .
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup \
		--no-loadscope-reorder --durations=25 $(PYTEST_ARGS)
	$(BIN)/snakemake --lint
	$(BIN)/snakemake --dry-run --cores 1 --quiet rules

grid: $(STAMP)
	$(BIN)/python -m facedyn grid --speaker $(SPEAKER) --dest data/grid --url $(GRID_URL) \
		$(if $(GRID_LOCAL),--from $(GRID_LOCAL))

bench-install: $(STAMP)
	$(BIN)/python -m pip install --quiet --no-deps -r requirements-bench.lock

# The facial landmarks alone (make install already brings them): mediapipe on CPython <= 3.12,
# the litert engine on >= 3.13.
landmarks-install: $(STAMP)
ifeq ($(PY_LT_313),1)
	$(BIN)/python -m pip install --quiet --no-deps -r requirements-landmarks.lock
else
	$(litert-install)
endif
	@$(pip-check)
	$(BIN)/python -c "import sys, facedyn.tracking.landmarks as m; print('landmarks:', m.engine()); sys.exit(0 if m.available() else 'no landmark engine works')"

# The litert engine on any Python (beside mediapipe on <= 3.12, to compare them:
# FACEDYN_LANDMARKS_ENGINE=litert or LandmarkParams(engine="litert") forces it).
landmarks-litert: $(STAMP)
	$(litert-install)
	@$(pip-check)
	$(BIN)/python -c "import sys, facedyn.tracking.landmarks as m; p = m.LandmarkParams(engine='litert'); print('landmarks:', m.engine(p)); sys.exit(0 if m.available(p) else 'the litert engine does not work')"

clean:
	rm -rf results logs .snakemake
