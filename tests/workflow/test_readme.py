"""Every command in README.md's ``sh`` code blocks runs as written on a fresh clone.

The worktree is cloned into a temporary folder (with its uncommitted changes laid over), and
each command is run there, in the README's order, through ``bash`` with the machine's plain
environment: no virtualenv on PATH. Where a run would be long, the clone gets a tiny config or
the environment points a documented make variable at one (``PYTEST_ARGS=`` and
``TEST_WORKERS=`` for ``make test``, ``GRID_URL=`` for ``make grid``, which then downloads
from a server on 127.0.0.1 serving archives made here from ../shared's GRID files); the
command line itself is the README's.
``make demo`` runs as it is, on config/config.yaml: the README's demo table is what it gives
(bench/eval_tables.py --readme). The clone shares this checkout's install when it is current
(CI's own ``make test`` has just made it from a fresh clone; test_make_demo_installs_first
checks that ``make demo`` would install first). The files a user would bring (``take1.mp4``
...) are made from the demo clip (its first 4 s).
"""

from __future__ import annotations

import http.server
import importlib.util
import os
import re
import shutil
import subprocess
import threading
import warnings
import zipfile
from pathlib import Path
from types import SimpleNamespace

import pytest
import soundfile as sf
import yaml
from conftest import cli_fit, compare_file

REPO = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get("FACEDYN_SHARED", REPO.parent / "shared"))
#: Commands that need a SLURM cluster: the README shows them, tests/workflow/test_slurm_datasets.py
#: runs the same profile on a one-node SLURM it starts itself.
NEEDS_CLUSTER = {".venv/bin/snakemake --profile profiles/slurm --configfile config/grid.yaml"}

pytestmark = pytest.mark.slow


def readme_commands(text: str) -> list[str]:
    """The command lines of the ``sh`` blocks (comments after ``#`` dropped), in order."""
    commands = []
    for _indent, body in re.findall(r"^( *)```sh\n(.*?)^\1```", text, re.M | re.S):
        for line in body.splitlines():
            line = re.sub(r"\s+#.*$", "", line.strip())
            if line and not line.startswith("#"):
                commands.append(line)
    return commands


def test_readme_lists_the_commands_it_documents():
    cmds = readme_commands((REPO / "README.md").read_text())
    for expected in ("make demo", "make test", "make grid SPEAKER=s1", "make install"):
        assert expected in cmds
    assert any(c.startswith(".venv/bin/facedyn fit --config") for c in cmds)


def _fresh_clone(dest: Path) -> Path:
    subprocess.run(["git", "clone", "-q", str(REPO), str(dest)], check=True)
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard", "-z"],
        cwd=REPO,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for rel in filter(None, (f.decode() for f in files)):
        src, dst = REPO / rel, dest / rel
        if src.is_file():
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
        elif dst.exists():  # deleted in the worktree, not yet committed
            dst.unlink()
    return dest


def _own_clips(clone: Path) -> None:
    """A user's recordings (made from the demo clip) and my.yaml, copied from config.yaml."""
    from facedyn.io.media import Audio, read_video, write_video

    demo = clone / "data/demo"
    frames, info = read_video(demo / "demo.mp4")
    x, rate = sf.read(demo / "demo.wav", dtype="float32")
    # each take is the demo clip's first 4 s (its sound in the video, or beside it)
    take, speech = frames[: round(4 * info.fps)], x[: 4 * rate]
    write_video(clone / "take1.mp4", take, info.fps, audio=Audio(speech, rate))
    shutil.copy(clone / "take1.mp4", clone / "take3.mp4")
    sf.write(clone / "take2.wav", speech, rate)
    write_video(clone / "take2.mov", take, info.fps)
    sf.write(clone / "new_speech.wav", x[len(x) // 2 :], rate)
    (clone / "my_clips.tsv").write_text(
        "clip\tvideo\taudio\ntake1\ttake1.mp4\t\ntake2\ttake2.mov\ttake2.wav\n"
    )
    cfg = yaml.safe_load((clone / "config/config.yaml").read_text())
    cfg.update(dataset="me", clips="my_clips.tsv")
    cfg["tracking"].update(max_points=60, min_points=20)
    cfg["model"]["horizon"] = 8  # 120 training frames: the default 10 leaves too few windows
    cfg["synthesis"]["samples"] = 2
    # the scores' samples and resamples of tests/workflow/conftest.py's tiny config
    cfg["evaluate"].update(sippy=False, filmstrip_frames=3, samples=4, bootstrap=200)
    cfg["sweep"] = {"n_det": [], "n_stoch": [], "u_dim": []}
    (clone / "my.yaml").write_text(yaml.safe_dump(cfg))


def _tiny_grid(clone: Path) -> None:
    """config/grid.yaml on three of its clips (two train, one tests), no sweep."""
    rows = (clone / "config/grid_clips.tsv").read_text().splitlines()
    train = [r for r in rows[1:] if r.endswith("\ttrain")][:2]
    test = [r for r in rows[1:] if r.endswith("\ttest")][:1]
    (clone / "config/grid_clips.tsv").write_text("\n".join([rows[0], *train, *test]) + "\n")
    cfg = yaml.safe_load((clone / "config/grid.yaml").read_text())
    cfg["synthesis"]["samples"] = 2
    cfg["evaluate"].update(sippy=False, filmstrip_frames=3)
    cfg["sweep"] = {"n_det": [], "n_stoch": [], "u_dim": []}
    cfg["model"]["shape_components"] = 3  # 150 training frames: a few shape coordinates
    (clone / "config/grid.yaml").write_text(yaml.safe_dump(cfg))


def _grid_server(grid: Path, root: Path) -> http.server.ThreadingHTTPServer:
    """A 127.0.0.1 server of s1.zip and alignments.zip made from the shared GRID files."""
    files = root / "records" / "3625687" / "files"
    files.mkdir(parents=True)
    with zipfile.ZipFile(files / "s1.zip", "w") as z:
        for p in sorted(grid.glob("*.mpg")):
            z.write(p, f"s1/{p.name}")
    with zipfile.ZipFile(files / "alignments.zip", "w") as z:
        for p in sorted(grid.glob("*.align")):
            z.write(p, f"alignments/s1/{p.name}")

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *a, **k):
            super().__init__(*a, directory=str(root), **k)

        def log_message(self, *args):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd


COMMANDS = readme_commands((REPO / "README.md").read_text())


#: What the Makefile's install stamp (``.venv/.installed``) is made from.
INSTALL_INPUTS = (
    "requirements.lock",
    "requirements-landmarks.lock",
    "requirements-landmarks-litert.lock",
    "pyproject.toml",
)


def _plain_env() -> dict[str, str]:
    """This process's environment less a virtualenv and a calling make's settings.

    ``make test PYTEST_ARGS=...`` passes its command-line variables down in MAKEFLAGS, so the
    clone's ``make test`` would run the given tests (the whole suite again) instead of its own.
    """
    drop = {"VIRTUAL_ENV", "PYTHONPATH", "MAKEFLAGS", "MFLAGS", "MAKELEVEL", "MAKEOVERRIDES"}
    env = {k: v for k, v in os.environ.items() if k not in drop}
    venv_bin = str(REPO / ".venv" / "bin")
    env["PATH"] = os.pathsep.join(p for p in env["PATH"].split(os.pathsep) if p != venv_bin)
    return env


def _install_is_current(repo: Path) -> bool:
    """Whether ``make install`` in ``repo`` has nothing to do (``make -q``: exit status 0)."""
    if not (repo / ".venv" / ".installed").is_file():
        return False
    proc = subprocess.run(
        ["make", "-q", "install"], cwd=repo, env=_plain_env(), capture_output=True
    )
    return proc.returncode == 0


def _share_install(work: Path) -> bool:
    """Let the clone use this checkout's install, if it is current; return whether it does.

    ``.venv`` becomes a link to this checkout's, and the files the install stamp is made from
    get this checkout's times, so that make finds the stamp current and installs nothing. The
    clone's files are this checkout's (:func:`_fresh_clone`), so the editable install's code
    is the clone's code. CI's own ``make test`` installs from a fresh clone with the same
    recipe that ``make demo`` runs first, and test_make_demo_installs_first checks that it
    does; here the install would only repeat it (48 s). Where the install is not current, the
    clone installs its own (make would otherwise reinstall into this checkout's venv)."""
    if not _install_is_current(REPO):
        return False
    (work / ".venv").symlink_to(REPO / ".venv", target_is_directory=True)
    for name in INSTALL_INPUTS:
        st = (REPO / name).stat()
        os.utime(work / name, ns=(st.st_atime_ns, st.st_mtime_ns))
    if _install_is_current(work):
        return True
    # make would reinstall through the link, into this checkout's venv: the clone's own instead
    (work / ".venv").unlink()
    return False


def test_make_demo_installs_first(tmp_path):
    """On a fresh clone (no ``.venv``), ``make demo`` creates the venv and installs the locks
    and the package before it runs the workflow (``make -n`` prints what it would run)."""
    work = _fresh_clone(tmp_path / "facedyn")
    proc = subprocess.run(
        ["make", "-n", "demo"], cwd=work, env=_plain_env(), capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    steps = [
        "-m venv .venv",
        "pip install --quiet --no-deps --no-compile -r requirements.lock",
        "pip install --quiet --no-deps --no-build-isolation --no-index -e .",
        "-m compileall -q -j 0 ",  # what pip would compile, on every core
        "touch .venv/.installed",
        ".venv/bin/snakemake --cores 2 --profile profiles/default --configfile config/config.yaml",
    ]
    at = [next((i for i, line in enumerate(lines) if step in line), None) for step in steps]
    missing = [step for step, i in zip(steps, at, strict=True) if i is None]
    assert not missing, f"make -n demo on a fresh clone lacks {missing}:\n{proc.stdout}"
    assert at == sorted(at), f"make -n demo runs its steps out of order:\n{proc.stdout}"


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    """One fresh clone for every command (they build on each other, in the README's order):
    its folder, the plain environment (no virtualenv on PATH), what was run and not run, and
    the local GRID server once ``make grid`` has started it. The clone shares this checkout's
    install where it is current (:func:`_share_install`)."""
    tmp = tmp_path_factory.mktemp("readme")
    work = _fresh_clone(tmp / "facedyn")
    if not _share_install(work):
        warnings.warn(
            f"{REPO}'s install is not current (make -q install fails): the README test's "
            "clone installs its own venv (about a minute); run make install to share it",
            stacklevel=1,
        )
    env = _plain_env()
    env["OMP_NUM_THREADS"] = "1"
    state = SimpleNamespace(
        path=work, tmp=tmp, env=env, ran=[], not_run=[], failed=None, server=None
    )
    yield state
    if state.server is not None:
        state.server.shutdown()
        state.server.server_close()


@pytest.mark.parametrize("cmd", COMMANDS)
def test_readme_command_runs_on_a_fresh_clone(clone, cmd):
    if clone.failed is not None:
        pytest.fail(f"not run: the earlier README command {clone.failed!r} failed")
    grid = SHARED / "data" / "grid" / "s1"
    extra = {}
    if cmd in NEEDS_CLUSTER:
        clone.not_run.append(cmd)
        pytest.skip(
            "needs a SLURM cluster (tests/workflow/test_slurm_datasets.py runs the profile)"
        )
    if cmd == "make test":
        # one test file on one worker: the suite's three would each start for a second
        extra.update(PYTEST_ARGS="tests/test_defaults.py -q", TEST_WORKERS="1")
    elif cmd.endswith("--configfile my.yaml --cores 2"):
        _own_clips(clone.path)
    elif cmd.startswith("make grid"):
        if not grid.is_dir():
            clone.not_run.append(cmd)
            pytest.skip(f"no GRID data at {grid}")
        clone.server = _grid_server(grid, clone.tmp / "www")
        port = clone.server.server_address[1]
        extra["GRID_URL"] = f"http://127.0.0.1:{port}/records/3625687/files"
    elif "config/grid.yaml" in cmd:
        if not (clone.path / "data/grid/s1").is_dir():
            clone.not_run.append(cmd)
            pytest.skip("make grid did not run (no GRID data)")
        _tiny_grid(clone.path)
    clone.failed = cmd  # until it has passed
    proc = subprocess.run(
        ["bash", "-c", cmd],
        cwd=clone.path,
        env={**clone.env, **extra},
        capture_output=True,
        text=True,
        timeout=1500,
    )
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    # what a user reads says what ran: no "Shell command: None" for each script job (the
    # profiles printed shell commands, and the workflow has none), no input function's error
    # from a rule Snakemake tried and dropped
    noise = [
        line
        for line in (proc.stdout + proc.stderr).splitlines()
        if line.startswith("Shell command: None") or "InputFunctionException" in line
    ]
    assert not noise, f"{cmd} printed {len(noise)} lines like {noise[0]!r}"
    clone.failed = None
    clone.ran.append(cmd)


def test_readme_demo_table_is_what_make_demo_gives(clone):
    """The README's demo table, as bench/eval_tables.py makes it from the clone's make demo."""
    if "make demo" not in clone.ran:
        pytest.fail("make demo did not run on the fresh clone")
    dataset = yaml.safe_load((clone.path / "config/config.yaml").read_text())["dataset"]
    proc = subprocess.run(
        [".venv/bin/python", "bench/eval_tables.py", "--dataset", dataset, "--readme"],
        cwd=clone.path,
        env=clone.env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    spec = importlib.util.spec_from_file_location("eval_tables", REPO / "bench/eval_tables.py")
    tables = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tables)
    text = (clone.path / "README.md").read_text()
    here = tables.machine()
    made_on = [m for _, _, m in tables.readme_tables(text)]
    assert None not in made_on, "README.md: a demo table without a 'Made on' line after it"
    start, end = tables.readme_span(text, here)
    if text[start:end] == proc.stdout:
        return
    fix = (
        "after `make demo`, run `.venv/bin/python bench/eval_tables.py --dataset "
        f"{dataset} --update-readme README.md` (and check the text around it)"
    )
    if here in made_on:
        pytest.fail(
            f"README.md's demo table is not what make demo gives on the machine it was made on "
            f"({here}); {fix}. make demo gives:\n{proc.stdout}"
        )

    # Another CPU: the demo's numbers move with its floating-point kernels (README: "The
    # demo depends on the machine"), so only the table's frame is checked here.
    def frame(table: str) -> list[tuple[str, str]]:
        return [tuple(cells.split(" | ")[:2]) for cells in table.splitlines()]

    assert frame(text[start:end]) == frame(proc.stdout), f"the demo table's rows or columns; {fix}"
    pytest.skip(
        f"README.md's demo tables were made on {'; '.join(made_on)}; this machine ({here}) "
        f"gives other numbers, checked only where a table was made:\n{proc.stdout}"
    )


def test_cli_fit_equals_the_workflow_model_on_grid(clone):
    """``facedyn fit --config config/grid.yaml`` on the training clips of the clone's GRID run
    (config/grid.yaml on three of its clips, :func:`_tiny_grid`) gives the model that run's
    workflow wrote: every array equal, the JSON header equal but for wall-clock timings."""
    grid_cmd = ".venv/bin/snakemake --configfile config/grid.yaml --cores 2"
    if grid_cmd not in clone.ran:
        if grid_cmd in clone.not_run:
            pytest.skip("the README's GRID run did not run (no GRID data)")
        pytest.fail(f"the README command {grid_cmd!r} did not run on the fresh clone")
    work = clone.path
    cfg = yaml.safe_load((work / "config/grid.yaml").read_text())
    rows = (work / cfg["clips"]).read_text().splitlines()[1:]
    clips = [
        # relative to the clone, as the workflow's clip table resolves them (the model's
        # header lists the videos as given)
        str(Path(cfg["clips_root"]) / r.split("\t")[1])
        for r in rows
        if r.endswith("\ttrain")
    ]
    assert len(clips) == 2, rows
    model = cli_fit(work, "config/grid.yaml", clips, "cli_grid.npz", env=clone.env)
    dataset = cfg["dataset"]
    assert compare_file(work / f"results/{dataset}/model.npz", model) is None


def test_readme_commands_made_what_the_readme_says(clone):
    if clone.failed is not None:
        pytest.fail(f"the README command {clone.failed!r} failed")
    work = clone.path
    assert (work / "results/report.html").is_file()  # make demo built the report
    assert (work / "me_talking.mp4").stat().st_size > 0
    assert (work / "take3.tracks.npz").is_file()
    assert (work / "me_live.mp4").stat().st_size > 0
    unexpected = [c for c in clone.not_run if c not in NEEDS_CLUSTER]
    if unexpected:
        pytest.skip(f"ran {len(clone.ran)} commands; not run (no GRID data): {unexpected}")
    assert (work / "data/grid/s1/UNVERIFIED.txt").exists() is False  # all 480 files had sums
    assert (work / "results/grid_s1/metrics.tsv").is_file()
