"""pytest plugin of bench/test_cpu.py: each test's wall and CPU seconds, one JSON line a test.

CPU is the user + system time of the process running the test and of the children it waited
for (a test's Snakemake with its jobs, a command it ran), from ``getrusage``, from the start
of the test's setup to the end of its teardown: a fixture's work counts where it is made.
Under pytest-xdist the workers record (the controller only relays their reports). The lines
go to the file named by ``FACEDYN_TEST_CPU_OUT``. Loaded with ``-p cpu_time`` and
bench/_plugins on ``PYTHONPATH`` (a folder of its own: bench/'s scripts would shadow other
modules); plain hook functions, so it imports nothing of pytest.
"""

from __future__ import annotations

import json
import os
import resource
import time

_started: dict[str, tuple[float, float, float]] = {}
_record = True


def _cpu() -> tuple[float, float]:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


def pytest_configure(config) -> None:
    global _record
    # the xdist controller sees every test's log hooks too, relayed from the workers
    workers = getattr(config.option, "numprocesses", None)
    _record = bool(hasattr(config, "workerinput") or not workers)


def pytest_runtest_logstart(nodeid: str, location) -> None:
    if _record:
        _started[nodeid] = (time.perf_counter(), *_cpu())


def pytest_runtest_logfinish(nodeid: str, location) -> None:
    if not _record or nodeid not in _started:
        return
    t0, own0, kids0 = _started.pop(nodeid)
    own1, kids1 = _cpu()
    row = {
        "test": nodeid,
        "wall": time.perf_counter() - t0,
        "cpu_self": own1 - own0,
        "cpu_children": kids1 - kids0,
    }
    with open(os.environ["FACEDYN_TEST_CPU_OUT"], "a") as fh:
        fh.write(json.dumps(row) + "\n")
