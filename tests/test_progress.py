"""One progress layer: a bar with total, rate and ETA on a terminal (checked under a
pseudo-terminal), silent with one log line where no terminal looks; no backend switch on import."""

from __future__ import annotations

import fcntl
import io
import logging
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios

from facedyn._progress import Progress, configure_logging


def _run_in_pty(argv: list[str], cwd, timeout: float = 120.0) -> str:
    """Run ``argv`` with stdout and stderr on a pseudo-terminal; return what it drew."""
    master, slave = pty.openpty()
    # a terminal of 24 x 100 characters (a new pty has 0 columns, where tqdm draws nothing)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    env = dict(os.environ, TERM="xterm")
    proc = subprocess.Popen(
        argv, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave, cwd=cwd, env=env
    )
    os.close(slave)
    chunks = []
    while True:
        ready, _, _ = select.select([master], [], [], timeout)
        if not ready:
            proc.kill()
            raise AssertionError("no output from the command under the pseudo-terminal")
        try:
            data = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=timeout)
    os.close(master)
    assert proc.returncode == 0, b"".join(chunks).decode(errors="replace")
    return b"".join(chunks).decode(errors="replace")


def _demo_clip(tmp_path) -> list[str]:
    """A 1 s demo clip (60 frames at 60 fps) from the command line."""
    out = str(tmp_path / "d")
    return [sys.executable, "-m", "facedyn", "demo-clip", "--out", out, "--seconds", "1"]


def test_demo_clip_draws_a_bar_with_total_and_eta_on_a_terminal(tmp_path):
    out = _run_in_pty(
        _demo_clip(tmp_path),
        cwd=tmp_path,
    )
    bars = re.findall(r"demo-clip:\s+(\d+)%\|[^|]*\|\s*(\d+)/(\d+) \[([\d:]+)<([\d:?]+)", out)
    assert bars, out
    assert bars[-1][:3] == ("100", "60", "60")  # total known: 1 s at 60 fps
    assert any(eta != "?" for *_, eta in bars)  # an ETA is shown
    assert "\r" in out  # redrawn in place


def test_no_bar_without_a_terminal_only_one_log_line(tmp_path):
    proc = subprocess.run(
        _demo_clip(tmp_path),
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "%|" not in proc.stderr and "\r" not in proc.stderr
    assert re.search(r"^demo-clip: 60/60 frame\(s\) in [\d.]+ s$", proc.stderr, re.M), proc.stderr


def test_quiet_draws_nothing(tmp_path):
    stream = io.StringIO()
    configure_logging(-1, stream=stream)
    try:
        with Progress(5, "work", file=stream) as bar:
            for _ in range(5):
                bar.update()
        assert stream.getvalue() == ""
    finally:
        configure_logging(0)


def test_summary_line_counts_steps_when_not_a_terminal():
    stream = io.StringIO()
    configure_logging(0, stream=stream)
    try:
        with Progress(3, "render", unit="frame", file=io.StringIO()) as bar:
            bar.update(3)
        assert re.fullmatch(r"render: 3/3 frame\(s\) in [\d.]+ s\n", stream.getvalue())
    finally:
        configure_logging(0)
    assert logging.getLogger("facedyn").level == logging.INFO


def test_importing_facedyn_switches_no_matplotlib_backend():
    code = (
        "import sys, matplotlib; before = matplotlib.rcParams._get_backend_or_none(); "
        "import importlib, pkgutil, facedyn; "
        "[importlib.import_module(m.name) for m in pkgutil.walk_packages(facedyn.__path__, "
        "'facedyn.') if not m.name.endswith(('__main__', 'landmarks', '_litert_mesh', 'live'))]; "
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'; "
        "assert matplotlib.rcParams._get_backend_or_none() == before"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_facedyn_warnings_print_as_one_line_without_the_source_location():
    # what a user reads on the command line and in a rule's log (both configure logging):
    # facedyn's warning and what to do, not the library line that issued it; a library's
    # warning keeps Python's format, whose location helps a bug report
    code = (
        "import warnings\n"
        "from facedyn._progress import configure_logging\n"
        "from facedyn.errors import FacedynConvergenceWarning, FacedynWarning\n"
        "configure_logging(0)\n"
        "warnings.warn('too few frames; give more', FacedynWarning)\n"
        "warnings.warn('stopped at max_iter', FacedynConvergenceWarning)\n"
        "warnings.warn('from a library', DeprecationWarning)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-W", "always", "-c", code], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    assert lines[:2] == [
        "FacedynWarning: too few frames; give more",
        "FacedynConvergenceWarning: stopped at max_iter",
    ], proc.stderr
    assert re.match(r"<string>:7: DeprecationWarning: from a library$", lines[2]), proc.stderr
