"""A throw-away single-node SLURM cluster for tests (munge + slurmctld + slurmd, no systemd).

Not a test module: ``test_slurm_harness.py`` and later workflow tests import it to run the
Snakemake workflow through ``snakemake-executor-plugin-slurm`` on the machine they run on.

Everything the cluster writes (``slurm.conf``, the munge key and socket, state and spool
directories, daemon logs) lives in the ``workdir`` given to :class:`LocalSlurm`; nothing is
written to ``/etc``. Each daemon runs in its own session started here and is stopped by the
pid recorded here, so nothing is left running after ``__exit__``.

Requirements: Linux, root (``SlurmUser=root``; ``slurmd`` starts jobs as their submitting
user), the SLURM tools (``slurm-wlm``, installed once with ``apt-get`` when missing and root
and ``apt-get`` are available) and the Python package ``snakemake-executor-plugin-slurm``.
:func:`slurm_unavailable_reason` says which of these is missing.
"""

from __future__ import annotations

import ast
import contextlib
import fcntl
import functools
import importlib.util
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import TracebackType

import yaml

from facedyn._atomic import atomic_path

__all__ = [
    "LocalSlurm",
    "SlurmHarnessError",
    "SnakemakeTimeoutError",
    "run_snakemake",
    "slurm_unavailable_reason",
]

#: Programs the harness needs; all come with Debian's ``slurm-wlm`` (and its ``munge`` dep).
REQUIRED_TOOLS = ("sinfo", "squeue", "sbatch", "scancel", "slurmctld", "slurmd", "munged")
#: Client programs wrapped so that they always talk to the harness's cluster.
SLURM_CLIENTS = ("sbatch", "srun", "squeue", "scancel", "sinfo", "scontrol", "sacct", "salloc")
APT_PACKAGE = "slurm-wlm"
PLUGIN_MODULE = "snakemake_executor_plugin_slurm"
#: Set in :attr:`LocalSlurm.env` to the cluster's workdir; every process of the cluster
#: (daemons, slurmstepd, jobs) inherits it, which is how ``__exit__`` finds stragglers.
MARKER_VAR = "FACEDYN_LOCAL_SLURM"
#: Unix socket paths are limited to 108 bytes (sun_path); stay well below.
_MAX_SOCKET_PATH = 96


class SlurmHarnessError(RuntimeError):
    """The local SLURM cluster could not be installed, started or stopped cleanly."""


class SnakemakeTimeoutError(subprocess.TimeoutExpired):
    """Snakemake did not finish within the hard timeout; its whole process group was killed."""

    def __str__(self) -> str:
        def tail(text: str | bytes | None) -> str:
            if isinstance(text, bytes):
                text = text.decode(errors="replace")
            return "\n".join((text or "").splitlines()[-30:])

        return (
            f"snakemake did not finish within {self.timeout:g} s and was killed with its "
            f"process group (command: {' '.join(map(str, self.cmd))}). Raise timeout_s if the "
            "workflow is simply slow; otherwise look for a job the executor waits on forever "
            "(e.g. the SLURM plugin polling `sacct` without accounting).\n"
            f"--- stdout (tail) ---\n{tail(self.output)}\n--- stderr (tail) ---\n"
            f"{tail(self.stderr)}"
        )


@functools.cache
def _install_reason() -> str | None:
    """Install ``slurm-wlm`` with apt-get if its tools are missing; None when they are present."""
    missing = [t for t in REQUIRED_TOOLS if shutil.which(t) is None]
    if not missing:
        return None
    if os.geteuid() != 0:
        return f"SLURM tools {missing} are missing and installing {APT_PACKAGE} needs root"
    apt = shutil.which("apt-get")
    if apt is None:
        return (
            f"SLURM tools {missing} are missing and there is no apt-get to install "
            f"{APT_PACKAGE}; install SLURM (slurmctld, slurmd, munge) by hand"
        )
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    # one install at a time across processes (pytest -n runs two SLURM test files at once)
    with open(Path(tempfile.gettempdir()) / "facedyn-slurm-install.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if all(shutil.which(t) for t in REQUIRED_TOOLS):
            return None  # the other process installed it meanwhile
        for cmd in ([apt, "update", "-q"], [apt, "install", "-y", "-q", APT_PACKAGE]):
            try:
                res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
            except subprocess.TimeoutExpired:
                return f"`{' '.join(cmd)}` did not finish within 600 s"
            if res.returncode != 0:
                err = "\n".join(res.stderr.splitlines()[-5:])
                return f"`{' '.join(cmd)}` failed (exit {res.returncode}): {err}"
    still = [t for t in REQUIRED_TOOLS if shutil.which(t) is None]
    if still:
        return f"installed {APT_PACKAGE} but {still} are still not on PATH"
    return None


def slurm_unavailable_reason() -> str | None:
    """Say why :class:`LocalSlurm` cannot run here, or return None when it can.

    Installs ``slurm-wlm`` with apt-get (once per process) when its tools are missing and
    this process is root with apt-get available.

    Returns
    -------
    str or None
        A sentence naming what is missing (not Linux, not root, no apt-get, the install
        failed, the Snakemake SLURM plugin is not installed), or None.
    """
    if not sys.platform.startswith("linux"):
        return f"the local SLURM harness needs Linux, this is {sys.platform}"
    if os.geteuid() != 0:
        return (
            "the local SLURM harness needs root (slurmd runs as root, SlurmUser=root); "
            "run the tests as root, e.g. in a container"
        )
    if importlib.util.find_spec(PLUGIN_MODULE) is None:
        return (
            "snakemake-executor-plugin-slurm is not installed in this environment; "
            "`pip install -e .[slurm]`"
        )
    return _install_reason()


def local_rules() -> frozenset[str]:
    """The workflow's ``localrules:`` (workflow/rules/common.smk): the jobs that run on the
    login node under SLURM, never through sbatch. Read from the rules file, the one place
    they are listed."""
    text = (Path(__file__).resolve().parents[2] / "workflow/rules/common.smk").read_text()
    block = re.search(r"^localrules:\n((?:    \w+,?\n)+)", text, re.M)
    if block is None:
        raise RuntimeError("workflow/rules/common.smk has no localrules: block")
    return frozenset(re.findall(r"\w+", block.group(1)))


def profile_groups() -> dict[str, frozenset[str]]:
    """{group: its rules} from the ``groups:`` (``rule=group``) of ``profiles/slurm``: under
    SLURM the connected jobs of one group (a dataset's fit and baselines) are one sbatch job."""
    profile = Path(__file__).resolve().parents[2] / "profiles/slurm/config.yaml"
    groups: dict[str, set[str]] = {}
    for entry in yaml.safe_load(profile.read_text()).get("groups", []):
        rule, _, group = entry.partition("=")
        groups.setdefault(group, set()).add(rule)
    return {group: frozenset(rules) for group, rules in groups.items()}


def batch_groups() -> dict[str, str]:
    """{stage: group} of the batch rules grouped under a cluster executor: ``BATCH_GROUPS``
    of workflow/rules/common.smk, read from the rules file, the one place it is written."""
    text = (Path(__file__).resolve().parents[2] / "workflow/rules/common.smk").read_text()
    block = re.search(r"^BATCH_GROUPS = (\{\n(?:    .*\n)+\})", text, re.M)
    if block is None:
        raise RuntimeError("workflow/rules/common.smk has no BATCH_GROUPS")
    return ast.literal_eval(block.group(1))


def sbatch_jobs(counts: dict[str, int]) -> int:
    """The sbatch jobs of a plan under ``profiles/slurm``, from its job table ``{rule: jobs}``
    (with ``total``): every job but the localrules, a profile group's jobs of one dataset as
    one (each rule of a profile group has one job per dataset), and the grouped batch rules of
    one batch (``{stage}_{dataset}_{b}``, :func:`batch_groups`) as one."""
    local, grouped = local_rules() | {"total"}, batch_groups()
    remote = sum(n for rule, n in counts.items() if rule not in local)
    for rules in profile_groups().values():
        n = [counts.get(rule, 0) for rule in rules]
        remote -= sum(n) - max(n, default=0)
    batches: dict[tuple[str, str], int] = {}
    for rule, n in counts.items():
        for stage, group in grouped.items():
            if rule.startswith(f"{stage}_"):
                key = (group, rule[len(stage) + 1 :])
                batches[key] = batches.get(key, 0) + n
    return remote - sum(n - 1 for n in batches.values())


def local_cluster_overrides(*, mem_mb: int, jobs: int) -> list[str]:
    """Command-line overrides of ``profiles/slurm`` for the one-node test cluster.

    The profile's placeholders (partition, account) are replaced, status checks start after
    1 s, successful jobs keep their logs, and nothing is retried, so a failure shows at once.
    """
    return [
        "--default-resources",
        "slurm_partition=debug",
        f"mem_mb={mem_mb}",
        "runtime=10",
        "--slurm-no-account",
        "--slurm-init-seconds-before-status-checks",
        "1",
        "--slurm-keep-successful-logs",
        "--latency-wait",
        "5",
        "--retries",
        "0",
        "--jobs",
        str(jobs),
    ]


def run_snakemake(
    args: list[str],
    cwd: Path,
    env: dict[str, str],
    timeout_s: float,
    *,
    steady_polls: bool = False,
) -> subprocess.CompletedProcess[str]:
    """Run ``python -m snakemake *args`` under a hard timeout that kills its process group.

    Parameters
    ----------
    args : list of str
        Snakemake's arguments (without the program name), e.g. ``["--cores", "2"]``.
    cwd : Path
        The workflow directory (holding the Snakefile).
    env : dict
        The full environment, e.g. ``LocalSlurm.env``.
    timeout_s : float
        Seconds after which snakemake and every process in its session get SIGKILL.
    steady_polls : bool, default False
        Run it through ``_steady_polls.py``: the SLURM plugin checks job states at its
        initial interval every time, without its 10-s back-off (the test cluster's jobs take
        seconds).

    Returns
    -------
    subprocess.CompletedProcess
        With ``returncode``, ``stdout`` and ``stderr`` (text); a non-zero exit is returned,
        not raised.

    Raises
    ------
    SnakemakeTimeoutError
        When the timeout expired; the message carries the tails of stdout and stderr.

    Notes
    -----
    Snakemake is started in a new session (``start_new_session=True``) so that on timeout
    ``os.killpg(SIGKILL)`` reaches it and everything it spawned (sbatch, squeue, local
    jobs). The SLURM plugin can ignore SIGTERM while it polls, hence SIGKILL. SLURM jobs
    themselves run under slurmd, not in this group: :meth:`LocalSlurm.__exit__` cancels them.
    """
    launcher = ["-m", "snakemake"]
    if steady_polls:
        launcher = [str(Path(__file__).with_name("_steady_polls.py"))]
    cmd = [sys.executable, *launcher, *map(str, args)]
    proc = subprocess.Popen(
        cmd,
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise SnakemakeTimeoutError(cmd, timeout_s, output=out, stderr=err) from None
    finally:
        # A daemonised grandchild could survive the leader: sweep the group once more.
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _real_memory_mib() -> int:
    """Memory to declare for the node: 90 % of MemTotal (slurmd refuses to claim more)."""
    with open("/proc/meminfo") as fh:
        for line in fh:
            if line.startswith("MemTotal:"):
                return max(256, int(int(line.split()[1]) / 1024 * 0.9))
    return 1024


def render_slurm_conf(
    *,
    host: str,
    cpus: int,
    real_memory_mib: int,
    state_dir: Path,
    spool_dir: Path,
    log_dir: Path,
    munge_socket: Path,
    ctld_port: int,
    slurmd_port: int,
) -> str:
    """The text of a one-node ``slurm.conf`` (no cgroups, no accounting, partition ``debug``)."""
    return f"""\
# Written by tests/workflow/slurm_harness.py for a throw-away single-node cluster.
ClusterName=facedyn-test
SlurmctldHost={host}(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
SlurmUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={munge_socket}
StateSaveLocation={state_dir}
SlurmdSpoolDir={spool_dir}
SlurmctldPidFile={state_dir}/slurmctld.pid
SlurmdPidFile={spool_dir}/slurmd.pid
SlurmctldLogFile={log_dir}/slurmctld.log
SlurmdLogFile={log_dir}/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
MailProg=/bin/true
# Keep finished jobs visible to squeue long enough for the plugin's status poll.
MinJobAge=300
SchedulerType=sched/backfill
# Start batch jobs as soon as they are submitted or a CPU frees up (a test cluster is idle).
SchedulerParameters=batch_sched_delay=0,sched_min_interval=0
NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={real_memory_mib} State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
"""


#: The niceness of the caller's session while a :class:`LocalSlurm` is up. slurmstepd starts
#: every job in a session of its own, and Linux's autogroup scheduler (where
#: /proc/sys/kernel/sched_autogroup_enabled is 1) shares the CPU between sessions before the
#: niceness of their processes counts: on 2 cores, with the other pytest workers busy (at a
#: lower niceness, tests/conftest.py), the two-dataset run's jobs took about 10 s each instead
#: of 7. Lowering the caller's session for the cluster's lifetime gives its jobs the CPU first,
#: as the whole runs of the pytest session have it. Not to the lowest: the session holds the
#: run's own Snakemake too, which runs the local rules between the jobs.
JOBS_FIRST_NICE = 10


#: This process's autogroup: "/autogroup-1301 nice 0", or empty where the process is in the
#: root group (a session started before autogroups were enabled, or a container's init
#: session: CI's runner), or absent (not Linux, or a kernel built without autogroups).
AUTOGROUP = Path("/proc/self/autogroup")


def autogroup_nice_now() -> int | None:
    """The niceness of this process's autogroup, or None where it has none."""
    try:
        fields = AUTOGROUP.read_text().split()
    except OSError:
        return None
    if len(fields) != 3 or fields[1] != "nice":
        return None
    try:
        return int(fields[2])
    except ValueError:
        return None


def _autogroup_nice(nice: int) -> int | None:
    """Set the niceness of this process's autogroup (its session) to ``nice``; return the one
    it had, or None where there is none to set (no autogroup, not Linux, not allowed)."""
    old = autogroup_nice_now()
    if old is None:
        return None
    if old != nice:
        try:
            AUTOGROUP.write_text(f"{nice}\n")
        except OSError:
            return None
    return old


class LocalSlurm:
    """A single-node SLURM cluster living in ``workdir``, as a context manager.

    Parameters
    ----------
    workdir : Path
        Empty or new directory for ``slurm.conf``, the munge key and socket, state, spool
        and logs (``log/slurmctld.log``, ``log/slurmd.log``, ``log/munged.log``).
    timeout_s : float
        Seconds to wait for the node to become idle on enter, and for jobs and daemons to
        stop on exit.

    Attributes
    ----------
    env : dict
        Environment to run SLURM clients and snakemake with: ``SLURM_CONF`` pointing at this
        cluster's ``slurm.conf``; ``PATH`` starting with ``workdir/bin`` (client wrappers that
        pin ``SLURM_CONF``, see :meth:`_write_client_wrappers`) and this interpreter's bin
        directory; :data:`MARKER_VAR` set to ``workdir``.
    conf : Path
        The ``slurm.conf`` written on enter.
    pids : dict
        Daemon name -> pid of every daemon this instance started.

    Examples
    --------
    >>> with LocalSlurm(tmp_path / "slurm") as cluster:  # doctest: +SKIP
    ...     run_snakemake(["--executor", "slurm", "-j", "4"], wf, cluster.env, 120)
    """

    def __init__(self, workdir: Path, timeout_s: float = 60) -> None:
        self._yielded: int | None = None
        self.workdir = Path(workdir)
        self.timeout_s = float(timeout_s)
        self.env: dict[str, str] = {}
        self.conf = self.workdir / "slurm.conf"
        self.pids: dict[str, int] = {}
        self._procs: dict[str, subprocess.Popen[bytes]] = {}
        self._short_dir: Path | None = None
        self.host = socket.gethostname().split(".")[0]

    # ---------------------------------------------------------------- paths
    @property
    def log_dir(self) -> Path:
        return self.workdir / "log"

    def log_text(self, daemon: str) -> str:
        """The log of ``daemon`` (``slurmctld``, ``slurmd`` or ``munged``), '' if none yet."""
        path = self.log_dir / f"{daemon}.log"
        return path.read_text(errors="replace") if path.is_file() else ""

    # ---------------------------------------------------------------- enter
    def __enter__(self) -> LocalSlurm:
        reason = slurm_unavailable_reason()
        if reason is not None:
            raise SlurmHarnessError(f"cannot start a local SLURM cluster: {reason}")
        try:
            self._start()
        except BaseException:
            self._stop()
            raise
        self._yielded = _autogroup_nice(JOBS_FIRST_NICE)
        return self

    def _start(self) -> None:
        wd = self.workdir.resolve()
        self.workdir = wd
        self.conf = wd / "slurm.conf"
        state, spool, logs, munge_dir = wd / "state", wd / "spool", wd / "log", wd / "munge"
        for d in (state, spool, logs, munge_dir):
            d.mkdir(parents=True, exist_ok=True)
        munge_dir.chmod(0o700)
        sock_dir = munge_dir
        if len(str(sock_dir / "munge.socket.2")) > _MAX_SOCKET_PATH:
            self._short_dir = Path(tempfile.mkdtemp(prefix="fdmunge"))
            sock_dir = self._short_dir
        sock = sock_dir / "munge.socket.2"

        key = munge_dir / "munge.key"
        with atomic_path(key) as tmp:
            tmp.write_bytes(os.urandom(128))  # what `mungekey -c` writes: 1024 random bits
        key.chmod(0o400)  # after the rename: atomic_path applies the umask (munge_dir is 0700)

        with atomic_path(self.conf) as tmp:
            tmp.write_text(
                render_slurm_conf(
                    host=self.host,
                    cpus=os.cpu_count() or 1,
                    real_memory_mib=_real_memory_mib(),
                    state_dir=state,
                    spool_dir=spool,
                    log_dir=logs,
                    munge_socket=sock,
                    ctld_port=_free_port(),
                    slurmd_port=_free_port(),
                )
            )

        wrappers = self._write_client_wrappers(wd / "bin")
        self.env = {
            **os.environ,
            "SLURM_CONF": str(self.conf),
            MARKER_VAR: str(wd),
            "PATH": os.pathsep.join(
                [str(wrappers), str(Path(sys.executable).parent), os.environ.get("PATH", "")]
            ),
        }

        # munged runs as root here (it owns the key in workdir); --force accepts that.
        self._spawn(
            "munged",
            [
                "munged",
                "--foreground",
                "--force",
                f"--key-file={key}",
                f"--socket={sock}",
                f"--pid-file={munge_dir / 'munged.pid'}",
                f"--seed-file={munge_dir / 'munged.seed'}",
                f"--log-file={logs / 'munged.log'}",
            ],
        )
        self._wait(lambda: sock.exists(), "munged to create its socket", "munged")
        self._spawn("slurmctld", ["slurmctld", "-D", "-c", "-f", str(self.conf)])
        self._wait(self._ctld_up, "slurmctld to answer", "slurmctld")
        self._spawn("slurmd", ["slurmd", "-D", "-c", "-f", str(self.conf), "-N", self.host])
        self._wait(self._node_idle, f"node {self.host} to be idle in sinfo", "slurmd")

    def _write_client_wrappers(self, bindir: Path) -> Path:
        """Write ``bindir/<client>`` scripts that run the real SLURM client on this cluster.

        Inside a job, snakemake-executor-plugin-slurm-jobstep removes every ``SLURM_*``
        variable except the job's identity before it calls ``srun``, so ``SLURM_CONF`` does
        not reach it; a real node finds its config in ``/etc/slurm``. These wrappers (first
        on ``PATH`` in :attr:`env`, which sbatch's ``--export=ALL`` passes on) pin
        ``SLURM_CONF`` instead, so nothing is written outside ``workdir``.
        """
        for client in SLURM_CLIENTS:
            real = shutil.which(client)
            if real is None:
                continue
            with atomic_path(bindir / client) as tmp:
                tmp.write_text(
                    f"#!/bin/sh\n# {client} of the test cluster in {self.workdir}\n"
                    f'SLURM_CONF={shlex.quote(str(self.conf))} exec {shlex.quote(real)} "$@"\n'
                )
            (bindir / client).chmod(0o755)  # after the rename (atomic_path applies the umask)
        return bindir

    def _spawn(self, name: str, cmd: list[str]) -> None:
        out = open(self.log_dir / f"{name}.stdout", "wb")  # the child keeps its own copy
        try:
            proc = subprocess.Popen(
                cmd,
                env=self.env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        finally:
            out.close()
        self._procs[name] = proc
        self.pids[name] = proc.pid

    def _client(self, *cmd: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            list(cmd), env=self.env, capture_output=True, text=True, timeout=20, check=False
        )

    def _ctld_up(self) -> bool:
        return self._client("scontrol", "ping").stdout.find("UP") >= 0

    def _node_idle(self) -> bool:
        res = self._client("sinfo", "-h", "-N", "-n", self.host, "-o", "%t")
        return res.returncode == 0 and res.stdout.strip() == "idle"

    def _wait(self, ready, what: str, daemon: str) -> None:
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            for name, proc in self._procs.items():
                if proc.poll() is not None:
                    raise SlurmHarnessError(
                        f"{name} exited with code {proc.returncode} while waiting for {what}; "
                        f"its log ({self.log_dir}) ends with:\n{self._tail(name)}"
                    )
            with contextlib.suppress(subprocess.TimeoutExpired):
                if ready():
                    return
            time.sleep(0.2)
        raise SlurmHarnessError(
            f"timed out after {self.timeout_s:g} s waiting for {what}; {daemon} log "
            f"({self.log_dir}) ends with:\n{self._tail(daemon)}"
        )

    def _tail(self, name: str, n: int = 15) -> str:
        text = self.log_text(name)
        stdout = self.log_dir / f"{name}.stdout"
        if stdout.is_file():
            text += stdout.read_text(errors="replace")
        return "\n".join(text.splitlines()[-n:])

    # ---------------------------------------------------------------- exit
    def job_ids(self) -> list[str]:
        """Ids of the jobs slurmctld still knows (pending, running, or recently finished)."""
        res = self._client("squeue", "-h", "-a", "-t", "all", "-o", "%i")
        return res.stdout.split() if res.returncode == 0 else []

    def active_job_ids(self) -> list[str]:
        """Ids of the jobs that are pending, running or completing."""
        res = self._client("squeue", "-h", "-a", "-t", "PD,R,CG,CF,S", "-o", "%i")
        return res.stdout.split() if res.returncode == 0 else []

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._yielded is not None:
            _autogroup_nice(self._yielded)
            self._yielded = None
        problems = self._stop()
        if problems and exc is None:
            raise SlurmHarnessError(
                "the local SLURM cluster did not stop cleanly: " + "; ".join(problems)
            )

    def _stop(self) -> list[str]:
        """Cancel every job, then stop slurmd, slurmctld and munged by their pids.

        Returns the problems met (a daemon that needed SIGKILL, jobs that would not end).
        """
        problems: list[str] = []
        ctld = self._procs.get("slurmctld")
        if ctld is not None and ctld.poll() is None:
            with contextlib.suppress(subprocess.TimeoutExpired, OSError):
                ids = self.active_job_ids()
                if ids:
                    self._client("scancel", *ids)
                deadline = time.monotonic() + self.timeout_s
                while (left := self.active_job_ids()) and time.monotonic() < deadline:
                    time.sleep(0.3)
                if left:
                    problems.append(f"jobs {left} still active {self.timeout_s:g} s after scancel")
        for name in ("slurmd", "slurmctld", "munged"):
            proc = self._procs.pop(name, None)
            if proc is None:
                continue
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    problems.append(f"{name} (pid {proc.pid}) ignored SIGTERM; killed")
                    proc.kill()
                    proc.wait()
        if self.env:
            stray = self._kill_marked()
            if stray:
                problems.append(f"killed stray job/step processes {stray}")
        if self._short_dir is not None:
            shutil.rmtree(self._short_dir, ignore_errors=True)
            self._short_dir = None
        return problems

    def remaining_pids(self) -> list[int]:
        """Live processes (daemons, slurmstepd, jobs) of this cluster; empty after exit."""
        marker = f"{MARKER_VAR}={self.workdir}".encode()
        return [pid for pid in _pids_with_env(marker) if pid != os.getpid()]

    def _kill_marked(self, wait_s: float = 5.0) -> list[int]:
        """SIGKILL every process that carries this cluster's marker in its environment.

        slurmstepd daemonises into a session of its own (parent: init), so the jobs this
        cluster ran are found by :data:`MARKER_VAR`, which :attr:`env` sets and every daemon,
        step and job process inherits (``sbatch --export=ALL``; the jobstep plugin strips
        only ``SLURM_*``, ``SRUN_*`` and ``SBATCH_*``). Waits up to ``wait_s`` for them to
        go; zombies (already dead, waiting for init to reap them) are not waited for.
        Returns the pids that had to be killed.
        """
        killed: set[int] = set()
        deadline = time.monotonic() + wait_s
        while True:
            alive = self.remaining_pids()
            if not alive or time.monotonic() > deadline:
                return sorted(killed)
            for pid in alive:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
                    killed.add(pid)
            time.sleep(0.1)


def _pids_with_env(entry_bytes: bytes) -> list[int]:
    """Pids of live (non-zombie) processes whose environment holds ``entry_bytes`` exactly."""
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            stat = (proc / "stat").read_text()
            if stat[stat.rfind(")") + 2] == "Z":
                continue
            environ = (proc / "environ").read_bytes()
        except OSError:
            continue
        if entry_bytes in environ.split(b"\0"):
            pids.append(int(proc.name))
    return pids
