"""Entry point: ``python -m platform.run [-m] [key=value ...]``; one job is one MLflow run.

``seed=0-4`` (any ``key=A-B`` of integers) expands to a sweep and implies ``-m``.
Every job of the command is checked before the first one starts. ``hydra/launcher`` picks where
jobs run (``local``, ``parallel``, ``slurm``); with ``resume=auto`` a job whose run already finished
is skipped and an unfinished one continues from its last checkpoint, in the same MLflow run.
"""
from __future__ import annotations

import gc
import logging
import socket
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.plugins import Plugins
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf, open_dict

import agents
from platform import cli, config, job_sweeper, launch, progress, sweep, tracking

log = logging.getLogger("platform.run")
config.register_resolvers()
Plugins.instance().register(sweep.StudySweeper)  # hydra/sweeper=study, without a hydra_plugins package
Plugins.instance().register(job_sweeper.JobSweeper)  # hydra/sweeper=jobs, every other sweep's


def _device(requested: str) -> str:
    """``auto``: the GPU when the job was given one (e.g. SLURM's gpus_per_node), else the CPU."""
    if requested != "auto":
        return requested
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def _fast_exit() -> None:
    """For a process whose work is done: torch, MLflow and SQLAlchemy leave millions of objects that
    the interpreter's last collection walks at exit (~2 s of CPU); frozen, it skips them (~0.3 s)."""
    gc.freeze()


def _log_traceback() -> str:
    """Writes the exception being handled, with its traceback, to the job's log file(s) only;
    returns the file's path."""
    record = log.makeRecord(log.name, logging.ERROR, __file__, 0, "the job crashed", None, sys.exc_info())
    files = [h for h in logging.getLogger().handlers if isinstance(h, logging.FileHandler)]
    for handler in files:
        handler.handle(record)
    return files[0].baseFilename if files else "no log file"


@hydra.main(config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    launcher = hydra_cfg.runtime.choices.get("hydra/launcher", "basic")
    if config.outside_design(cfg):
        log.info("%s with ablation %s is not in experiment %s's design: nothing to run", cfg.method.name,
                 cfg.ablation.name, cfg.experiment.name)
        return float("nan")
    config.apply_budget(cfg, hydra_cfg.overrides.task)
    cli.check_job(cfg, hydra_cfg.runtime.choices)  # a job started without the preflight (a requeued one) too
    _, threads = launch.parallelism(launcher, cfg.launch.max_parallel, cfg.torch_threads)
    # Here, not at the top: the preflight (below, in __main__) answers before torch and ManiSkill load.
    import torch

    from agents.common import fused
    from agents.common.allocator import keep_freed_memory
    from platform.loop import train

    torch.set_num_threads(threads)
    cfg.torch_threads = threads  # logged as the job's param: what it ran with, not null
    keep_freed_memory()
    try:
        fused.configure(cfg.fused_kernels)
    except fused.KernelsUnavailable as error:
        raise config.UsageError(str(error)) from None
    commit = tracking.git_commit()
    key = tracking.run_key(cfg, commit)
    cfg.device = _device(cfg.device)
    method = agents.resolved_params(cfg.method.name, OmegaConf.to_container(cfg.method, resolve=True))
    with open_dict(cfg):  # log the values the agent uses, not the nulls it fills in
        cfg.method = OmegaConf.create(method)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    if hydra_cfg.output_subdir is not None:  # Hydra saved the composed config; the job runs this one
        OmegaConf.save(resolved, Path(hydra_cfg.runtime.output_dir) / hydra_cfg.output_subdir / "config.yaml")
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    task_overrides = list(hydra_cfg.overrides.task)
    tags = {
        "method": cfg.method.name, "env": cfg.env.name, "ablation": cfg.ablation.name, "seed": cfg.seed,
        "experiment": OmegaConf.select(cfg, "experiment.name", default=""),
        "budget": cfg.budget.name, "git_commit": commit, "host": socket.gethostname(), "launcher": launcher,
        "hydra_job_num": hydra_cfg.job.num if multirun else 0,
        "hydra_sweep_dir": hydra_cfg.sweep.dir if multirun else "",
        "hydra_output_dir": hydra_cfg.runtime.output_dir, "overrides": " ".join(task_overrides),
        "total_steps": cfg.budget.total_steps, "device": cfg.device, "torch_threads": threads,
        "job_id": OmegaConf.select(hydra_cfg, "job.id", default=""),  # SLURM's <array>_<task> under submitit
    }
    trial = sweep.TrialReporter(cfg.trial, hydra_cfg.sweeper.pruner) if cfg.trial.number is not None else None
    run_name = f"{cfg.method.name}-{cfg.env.name}-{cfg.ablation.name}-s{cfg.seed}"
    parent = cfg.trial.parent_run
    if trial is not None:  # a study's trial: a child of the study's run
        tags |= {"study": cfg.trial.study, "trial": cfg.trial.number}
        run_name += f"-trial{cfg.trial.number}"
    elif cfg.tracking.multirun_key:  # a multirun's job: a child of the run the preflight opened for it
        parent = tracking.multirun_parent(cfg.tracking.uri, cfg.tracking.experiment, cfg.tracking.multirun_key,
                                          hydra_sweep_dir=hydra_cfg.sweep.dir)
    if parent:
        tags["mlflow.parentRunId"] = parent
    tags["mlflow.note.content"] = (
        f"{cfg.method.name} on {cfg.env.id}, ablation {cfg.ablation.name}, budget {cfg.budget.name} "
        f"({cfg.budget.total_steps} steps), seed {cfg.seed}, commit {commit[:10]}{'-dirty' * commit.endswith('-dirty')}"
        + (f"; part of [its parent run](#/runs/{parent})" if parent else ""))
    run = tracking.Run(cfg.tracking.uri, cfg.tracking.experiment, run_name, tags,
                       params=tracking.flatten(resolved), key=key, resume=cfg.resume == "auto",
                       flush_every_s=cfg.tracking.flush_every_s)
    if run.finished:
        log.info("run %s (key %s) already finished; skipped (resume=never starts a new one)", run.run_id, key)
        return float(run.client.get_run(run.run_id).data.metrics.get(cfg.trial.objective, float("nan")))
    run.log_system_metrics(cfg.tracking.system_metrics_every_s)
    if not run.reopened:
        run.log_text(OmegaConf.to_yaml(resolved), "config.yaml")
        run.log_text("\n".join(task_overrides) + "\n", "overrides.txt")
    with launch.StopRequest() as stop:
        try:
            success = train(cfg, run, stop, None if trial is None else trial.report)
        except launch.Stopped as stopped:
            run.finish("KILLED")
            log.info("run %s %s; checkpoint written, it resumes on the next launch", run.run_id, stopped)
            # Under submitit: requeue the SLURM job and exit, while a repeated signal is still only recorded.
            stop.chain()
            raise KeyboardInterrupt(str(stopped)) from None
        except KeyboardInterrupt:
            run.finish("KILLED")
            raise
        except BaseException as error:
            cause = f"{type(error).__name__}: {error}".splitlines()[0][:500]
            run.finish("FAILED", error=cause)  # what was logged before stays
            log_file = _log_traceback()
            log.error("run %s FAILED: %s (traceback in %s)", run.run_id, cause, log_file)
            raise
    if trial is not None:  # pruned is not failed: the run finished early, on the study's word
        run.set_tags({"optuna_state": "PRUNED" if trial.pruned else "COMPLETE"})
    run.finish("FINISHED")
    uri = tracking.resolve_uri(cfg.tracking.uri)
    log.info("run %s finished in experiment '%s' | %s | %s", run.run_id, cfg.tracking.experiment,
             progress.run_address(uri, run.client.get_run(run.run_id)), progress.next_steps(uri, cfg.tracking.experiment))
    if launcher != "local":  # submitit's one job per process; the local launcher may run another job next
        _fast_exit()
    return success


if __name__ == "__main__":
    argv, parents, job_sweeper.JobSweeper.plan = cli.run_preflight_or_exit(sys.argv[1:])
    sys.argv = sys.argv[:1] + argv
    status = "FAILED"
    try:
        main()
        status = "FINISHED"
    except SystemExit as exit_:  # how Hydra ends a multirun: 0 when every job finished
        status = "FINISHED" if exit_.code in (0, None) else "FAILED"
        raise
    except KeyboardInterrupt:
        status = "KILLED"
        raise
    finally:
        tracking.finish_parents(parents, status)
        _fast_exit()
