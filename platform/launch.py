"""Where jobs run: the launcher choices' shared values, and stopping a job cleanly on a signal.

Hydra's launchers do the launching (``conf/hydra/launcher/``): ``local`` runs jobs one after another
in this process, ``parallel`` runs them as processes on this machine through submitit, ``slurm``
submits them to SLURM through submitit (``platform/job_sweeper.py`` hands them a sweep's jobs). This
module derives how many run at once and how many threads each gets, and ``StopRequest`` turns
SIGTERM / SIGUSR2 (preemption, a time limit, ``scancel``) into a checkpoint at the next step boundary.
"""
from __future__ import annotations

import os
import signal

PARALLEL_LAUNCHERS = ("parallel",)     # jobs share this machine's cores
STOP_SIGNALS = (signal.SIGTERM, signal.SIGUSR2)


def cores() -> int:
    """The cores this process may use (a SLURM allocation or a cgroup may give fewer than the machine)."""
    return len(os.sched_getaffinity(0))


def parallelism(launcher: str, max_parallel: int | None, torch_threads: int | None) -> tuple[int | None, int]:
    """(jobs at once, torch threads per job). Null values split the cores this process may use between
    the jobs that share them: with ``parallel``, max_parallel = cores // torch_threads and torch_threads
    = cores // max_parallel; elsewhere a job has its cores to itself (``local`` runs one at a time, a
    SLURM task gets its own allocation), so torch_threads = cores and max_parallel stays as given (SLURM's
    array limit). torch's own default counts the machine's cores, not the allocation's."""
    if launcher not in PARALLEL_LAUNCHERS:
        return max_parallel, torch_threads or cores()
    if max_parallel is None:
        max_parallel = max(1, cores() // (torch_threads or 1))
    if torch_threads is None:
        torch_threads = max(1, cores() // max_parallel)
    return max_parallel, torch_threads


def sweep_batch(launcher: str, max_parallel, torch_threads):
    """Hydra's sweeper launches this many jobs at a time; null: all at once (the launcher queues)."""
    return parallelism(launcher, max_parallel, torch_threads)[0] if launcher in PARALLEL_LAUNCHERS else None


class StopRequest:
    """Records SIGUSR2 and SIGTERM instead of raising mid-step: the loop checks ``signum`` at step
    boundaries, writes a checkpoint and stops. ``chain()`` then hands the signal to the handler that
    was there before: submitit's SIGUSR2 handler requeues the SLURM job and exits. Where submitit
    already handles SIGTERM (it ignores SLURM's SIGTERM and waits for SIGUSR2), SIGTERM is left to it."""

    def __init__(self):
        self.signum: int | None = None
        self._previous = {}

    def __enter__(self) -> StopRequest:
        for signum in STOP_SIGNALS:
            if signum == signal.SIGTERM and callable(signal.getsignal(signum)):
                continue
            self._previous[signum] = signal.signal(signum, self._record)
        return self

    def _record(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def chain(self) -> None:
        """Passes the recorded signal on to the previous handler, if that was a Python function."""
        handler = self._previous.get(self.signum)
        if callable(handler):
            # submitit's handler runs `scontrol requeue`, and the requeue SIGTERMs every process of
            # the job, that scontrol too if it has not returned yet (seen on a loaded machine). An
            # ignored signal stays ignored across exec, so the child finishes its call.
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            handler(self.signum, None)


class Stopped(Exception):
    """The job stopped on a signal after writing its checkpoint; the run is resumable."""

    def __init__(self, signum: int, step: int):
        super().__init__(f"stopped by {signal.Signals(signum).name} at step {step}")
        self.signum, self.step = signum, step
