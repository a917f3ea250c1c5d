"""``python -m snakemake`` with the SLURM plugin's status checks at a steady interval.

Used by :func:`slurm_harness.run_snakemake` (``steady_polls=True``) for the test cluster only.
snakemake-executor-plugin-slurm 2.8 waits 10 s longer before each status check after one in
which no job finished (up to 180 s), a constant in its code: right for a real queue, where
jobs take minutes, but on the one-node test cluster, whose jobs take seconds, most of a
run's time went to those waits. Here every check waits the initial interval
(``--slurm-init-seconds-before-status-checks``) instead; submission, polling, job states and
outputs are the plugin's own. The README's profile and bench/slurm_datasets.py keep the
plugin as it is.

    python tests/workflow/_steady_polls.py <snakemake arguments>
"""

from __future__ import annotations

import sys

import snakemake_executor_plugin_slurm as slurm


def _get(self):
    if self._next_seconds_between_status_checks is None:
        return self.workflow.remote_execution_settings.seconds_between_status_checks
    return self._next_seconds_between_status_checks


def _set(self, value):
    init = self.workflow.executor_settings.init_seconds_before_status_checks
    self._next_seconds_between_status_checks = None if value is None else min(value, init)


#: The plugin's executor with every status check at the initial interval.
STEADY = property(_get, _set)

if __name__ == "__main__":
    from snakemake.cli import main

    slurm.Executor.next_seconds_between_status_checks = STEADY
    sys.argv = ["snakemake", *sys.argv[1:]]
    sys.exit(main())
