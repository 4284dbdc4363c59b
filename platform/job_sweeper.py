"""``hydra/sweeper=jobs``, every sweep's (the default): Hydra's basic sweeper, the product of the
command's comma lists and an experiment's matrix, launched max_batch_size jobs at a time, with what
the preflight planned (``progress.Job``): a job whose run already finished, or that lies outside its
experiment's design, is not launched at all; a failed job does not stop the others; the jobs' table
(platform/progress.py) is shown while they run and once more at the end.
"""
from __future__ import annotations

import sys
from pathlib import Path

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.utils import JobStatus
from omegaconf import OmegaConf

from platform import progress


class JobSweeper(BasicSweeper):
    """The sweep fails, after every job has run, if any job did. Without a plan (a sweep started
    without the preflight) every job launches."""

    plan: list[progress.Job] = []  # set by platform.run's preflight, in this process, before Hydra starts

    def __init__(self, max_batch_size: int | None = None, params: dict | None = None,
                 progress_every_s: float = 10.0):
        super().__init__(max_batch_size=max_batch_size, params=params)
        self.progress_every_s = progress_every_s

    def sweep(self, arguments: list[str]) -> list:
        parsed = OverridesParser.create(config_loader=self.hydra_context.config_loader).parse_overrides(
            self._parse_config() + arguments)
        planned = {progress.identity(job.overrides): job for job in self.plan}
        skipped = {"finished", "outside"}
        jobs = [job for batch in self.split_arguments(parsed, None) for job in batch
                if progress.identity(job) not in planned or planned[progress.identity(job)].plan not in skipped]
        sweep_dir = Path(self.config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        OmegaConf.save(self.config, sweep_dir / "multirun.yaml")  # the sweep's declaration (platform.status --sweep)
        shown = [job for job in self.plan if job.plan != "outside"]
        size = self.max_batch_size or len(jobs) or 1
        results = []
        with progress.Monitor(shown, self.progress_every_s, sys.stderr, in_place=_redraws(self.config)):
            for first in range(0, len(jobs), size):
                batch = jobs[first:first + size]
                self.validate_batch_is_legal(batch)
                results += self.launcher.launch(batch, initial_job_idx=first)
        if shown:
            print(f"sweep {sweep_dir}: {progress.summary(shown)}", file=sys.stderr, flush=True)
        failed = [r for r in results if r.status == JobStatus.FAILED]
        if failed:  # one line, as every error here (Hydra would print the sweeper's traceback)
            print(f"error: {len(failed)} of {len(results)} launched jobs failed; their rows above link their runs, "
                  f"their logs are under {sweep_dir}", file=sys.stderr, flush=True)
            raise SystemExit(1)
        return results


def _redraws(config) -> bool:
    """The table is redrawn in place on a terminal, unless jobs print there too (the local launcher)."""
    return sys.stderr.isatty() and config.hydra.runtime.choices.get("hydra/launcher") != "local"
