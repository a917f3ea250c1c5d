"""Shared fixtures: seeds, the real-data folders (skipped cleanly when absent), temp dirs, and
the evaluation of one synthetic test part that test_protocol, test_claims and test_truth read."""

from __future__ import annotations

import contextlib
import logging
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("FACEDYN_SHARED", REPO.parent / "shared"))
#: The one seed tests use unless they loop over several (the ``seed`` fixture; session-scoped
#: fixtures, which cannot use it, read it here).
SEED = 20040511


@contextlib.contextmanager
def _logged(name: str, level: int = logging.INFO):
    """The messages logged to the logger ``name`` (and below) inside the block, as a list.
    Its own handler on that logger: ``configure_logging`` (the CLI, earlier tests in the same
    worker) stops facedyn's records before they reach the root logger, where ``caplog``
    listens."""
    said: list[str] = []
    handler = logging.Handler()
    handler.emit = lambda record: said.append(record.getMessage())  # type: ignore[method-assign]
    logger = logging.getLogger(name)
    logger.addHandler(handler)
    before, logger.level = logger.level, level
    try:
        yield said
    finally:
        logger.removeHandler(handler)
        logger.setLevel(before)


@pytest.fixture
def logged():
    """``with logged("facedyn.fit") as said:`` collects what that logger says (:func:`_logged`)."""
    return _logged


@pytest.fixture
def seed() -> int:
    """The one seed tests use unless they loop over several."""
    return SEED


@pytest.fixture
def rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


@pytest.fixture(scope="session")
def grid_dir() -> Path:
    """GRID corpus speaker s1 (../shared/data/grid/s1); skips when not present."""
    d = SHARED / "data" / "grid" / "s1"
    if not d.is_dir():
        pytest.skip(f"GRID data not found at {d} (CI has it; a user's machine may not)")
    return d


@pytest.fixture(scope="session")
def daisy_dir() -> Path:
    """DaISy benchmark records (../shared/data/daisy); skips when not present."""
    d = SHARED / "data" / "daisy"
    if not d.is_dir():
        pytest.skip(f"DaISy data not found at {d} (CI has it; a user's machine may not)")
    return d


@pytest.fixture(scope="session")
def split():
    """A FaceModel fitted on the first half of a synthetic, mostly speech-driven clip with
    Laplace innovations; its second half scored with some samples marked filled (seed
    ``split.seed``). Read by test_protocol.py, test_claims.py and test_truth.py: one xdist
    group (SHARED_RUNS), so that it is computed once."""
    from scipy.signal import lfilter

    from facedyn.evaluate.protocol import (
        EvaluateParams,
        TestPart,
        TrainingSet,
        evaluate_split,
        half_split_units,
    )
    from facedyn.io.media import Audio
    from facedyn.speech.features import AudioParams, frame_periodograms
    from facedyn.synthesis.synthesizer import FitParams, Synthesizer, TrainingClip, fit_face_model
    from facedyn.tracking.params import Tracks

    rng = np.random.default_rng(SEED)
    rate, fps, T = 16000, 50.0, 800
    n = int(T / fps * rate) + 400
    gate = np.repeat(rng.random(n // 800 + 1) > 0.4, 800)[:n]
    x = (rng.standard_normal(n) * gate * 0.2).astype(np.float32)
    audio = Audio(x, rate)
    P = frame_periodograms(x, rate, fps, T)
    drive = (P.mean(axis=1) - P.mean()) / P.std()
    y1 = lfilter([1.0], [1, -0.7], drive) + lfilter([1], [1, -0.8], rng.laplace(size=T) * 0.15)
    y2 = lfilter([0.5, 0.3], [1, -0.5], drive) + rng.laplace(size=T) * 0.1
    l = 24
    mean = rng.uniform(100, 300, size=(l, 2))
    B1, B2 = rng.standard_normal((l, 2)), rng.standard_normal((l, 2))
    pts = mean + y1[:, None, None] * B1 + y2[:, None, None] * B2
    tr = Tracks(
        points=pts.astype(np.float32),
        fps=fps,
        frame_size=(400, 400),
        reference_frame=np.zeros((400, 400, 3), np.uint8),
        reference_points=pts[0].astype(float),
        point_ids=np.arange(l),
        fb_error=np.zeros(l, np.float32),
        mask_polygon=np.zeros((0, 2)),
    )
    h = T // 2
    model = fit_face_model(
        [TrainingClip(tr, audio, (0, h))],
        AudioParams(lead_ms=0.0),
        FitParams(textures=False, seed=1),
    )
    u_all = Synthesizer(model).speech_input(audio, n_frames=T)
    points = tr.points.astype(np.float64)
    train = TrainingSet(u=[u_all[:h]], points=[points[:h]], groups=[0])
    truth = points[h:].copy()
    mask = np.ones(truth.shape[:2], bool)
    mask[40:60, 3] = False  # filled samples: whatever they hold must not count
    truth[40:60, 3] = 1e6
    truth[100:110] = np.nan  # frames outside the tracked segments
    mask[100:110] = False
    part = TestPart(
        truth, mask, Audio(x[int(h / fps * rate) :], rate), half_split_units(T - h, fps, 1.0)
    )
    params = EvaluateParams(samples=20, sippy=False)
    result = evaluate_split(model, train, part, params, seed=SEED)
    return SimpleNamespace(
        model=model, train=train, part=part, result=result, fps=fps, h=h, params=params, seed=SEED
    )


#: Test files that share a session fixture (a workflow run of tests/workflow/conftest.py, or
#: ``split`` above): run on one worker under ``pytest -n`` (``make test``), so that it is made once.
SHARED_RUNS = {
    "test_workflow.py": "tiny_run",
    "test_reruns.py": "tiny_run",
    "test_resume.py": "tiny_run",
    "test_cli_equivalence.py": "tiny_run",
    "test_datasets.py": "two_datasets",
    "test_slurm_datasets.py": "two_datasets",
    "test_protocol.py": "split",
    "test_claims.py": "split",
    "test_truth.py": "split",
}
#: The groups that run whole workflows (Snakemake runs of the tiny and two-dataset configs, the
#: README's commands on a fresh clone with ``make demo``, the SLURM harness), in two lanes.
#: Under ``make test`` each lane is one xdist group: its runs go one after the other, first,
#: on one worker at the normal priority, and the tests of the other workers run at a lower
#: one (:data:`LIGHT_NICE`) and take the CPU the whole runs leave. With fewer than 4 cores the
#: two lanes are one. Three whole runs side by side on two cores each had two thirds of a
#: core: ``make demo`` read 149-187 s of wall time; one at a time, it has the machine.
#: The two SLURM groups share a lane: one test cluster at a time (each lowers the session's
#: priority while it is up, and restores it when it stops).
WHOLE_RUN_LANES = (("test_readme.py", "tiny_run"), ("two_datasets", "test_slurm_harness.py"))
WHOLE_RUNS = tuple(g for lane in WHOLE_RUN_LANES for g in lane)
#: The files with the costliest tests of the other workers (10-25 CPU s each): last, so that
#: they run once the whole runs have ended and the lower priority costs them little.
LAST = (
    "test_tracking.py",
    "test_sysid.py",
    "test_hazards.py",
    "test_robustness.py",
    "test_landmarks.py",
    "test_batches.py",
)
#: The niceness of the tests outside :data:`WHOLE_RUNS` under ``pytest -n``: the lowest. Where
#: both want the CPU, Linux's scheduler weighs a process of niceness 19 at 15 against 1024 for
#: one at 0 (at 10: 110, so two such workers took about a tenth of the 2 cores from a whole
#: run); they still take every cycle the whole runs leave idle.
LIGHT_NICE = 19


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS
        return os.cpu_count() or 1


def _lanes() -> tuple[tuple[str, ...], ...]:
    """The lanes of the whole runs on this machine: :data:`WHOLE_RUN_LANES`, or all in one
    with fewer than 4 cores."""
    return WHOLE_RUN_LANES if _cores() >= 4 else (WHOLE_RUNS,)


def _group(item) -> str:
    """The xdist group of a test: its file, the shared run its file belongs to, or its lane of
    the whole runs (``whole_runs_0`` ...)."""
    group = SHARED_RUNS.get(item.path.name, item.path.name)
    for i, lane in enumerate(_lanes()):
        if group in lane:
            return f"whole_runs_{i}"
    return group


def pytest_itemcollected(item):
    """Under pytest-xdist's ``--dist loadgroup`` (``make test``), every test file is one group
    (its module-scoped fixtures are computed once), the files of a shared workflow run are
    one group, and each lane of the whole runs is one group. Marked here, as each test is
    collected: before any collection_modifyitems hook (xdist's reads the groups there)."""
    if item.config.pluginmanager.hasplugin("xdist"):
        item.add_marker(pytest.mark.xdist_group(_group(item)))


def pytest_collection_modifyitems(config, items):
    """The whole runs first, the files of :data:`LAST` last (``--no-loadscope-reorder`` keeps
    this order, and xdist hands the first group to the first worker); the controller takes
    the order the workers collected."""
    if getattr(config.option, "numprocesses", None) or hasattr(config, "workerinput"):
        # the lanes' first groups first: xdist hands one group to each worker as it starts
        order = [g for firsts in zip(*_lanes(), strict=True) for g in firsts]

        def rank(item):
            group = SHARED_RUNS.get(item.path.name, item.path.name)
            if group in WHOLE_RUNS:
                return order.index(group)
            return len(WHOLE_RUNS) + 1 + (item.path.name in LAST)

        items.sort(key=rank)  # stable: the order inside a group is kept


def pytest_runtest_setup(item):
    """On a pytest-xdist worker, a test outside the whole runs lowers the worker's priority to
    :data:`LIGHT_NICE` (for good: the whole runs are handed out first, so a worker that has
    run a lighter test runs no whole run after it). Whole runs that run in sessions of their
    own (the SLURM test cluster's jobs) lower the session's priority themselves
    (tests/workflow/slurm_harness.py)."""
    if hasattr(item.config, "workerinput") and not _group(item).startswith("whole_runs_"):
        try:
            if os.getpriority(os.PRIO_PROCESS, 0) < LIGHT_NICE:
                os.setpriority(os.PRIO_PROCESS, 0, LIGHT_NICE)
        except (AttributeError, OSError):  # not on Linux or macOS
            pass
