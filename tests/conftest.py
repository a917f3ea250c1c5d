"""Shared fixtures: seeds, the real-data folders (skipped cleanly when absent), temp dirs."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("FACEDYN_SHARED", REPO.parent / "shared"))


@pytest.fixture
def seed() -> int:
    """The one seed tests use unless they loop over several."""
    return 20040511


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


#: Test files that share a session fixture's workflow run (tests/workflow/conftest.py): run on
#: one worker under ``pytest -n`` (``make test``), so that the run is made once.
SHARED_RUNS = {
    "test_workflow.py": "tiny_run",
    "test_reruns.py": "tiny_run",
    "test_resume.py": "tiny_run",
    "test_cli_equivalence.py": "tiny_run",
    "test_datasets.py": "two_datasets",
    "test_slurm_datasets.py": "two_datasets",
}
#: The longest groups first, so that two workers end together (measured with --durations).
FIRST = ("two_datasets", "tiny_run", "test_readme.py", "test_slurm_harness.py")


def pytest_itemcollected(item):
    """Under pytest-xdist's ``--dist loadgroup`` (``make test``), every test file is one group
    (its module-scoped fixtures are computed once) and the files of a shared workflow run are
    one group. Marked here, as each test is collected: before any collection_modifyitems hook
    (xdist's reads the groups there)."""
    if item.config.pluginmanager.hasplugin("xdist"):
        name = item.path.name
        item.add_marker(pytest.mark.xdist_group(SHARED_RUNS.get(name, name)))


def pytest_collection_modifyitems(config, items):
    """The longest groups first, so that the workers end together (``--no-loadscope-reorder``
    keeps this order); the controller takes the order the workers collected."""
    if getattr(config.option, "numprocesses", None) or hasattr(config, "workerinput"):

        def rank(item):
            group = SHARED_RUNS.get(item.path.name, item.path.name)
            return FIRST.index(group) if group in FIRST else len(FIRST)

        items.sort(key=rank)  # stable: the order inside a group is kept
