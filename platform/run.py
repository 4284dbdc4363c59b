"""Entry point: ``python -m platform.run [-m] [key=value ...]``; one job is one MLflow run.

``seed=0-4`` (any ``key=A-B`` of integers) expands to a sweep and implies ``-m``.
Every job of the command is checked before the first one starts.
"""
from __future__ import annotations

import logging
import signal
import socket
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from platform import cli, tracking
from platform.loop import train

log = logging.getLogger("platform.run")


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


@hydra.main(config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    if cfg.torch_threads:
        import torch

        torch.set_num_threads(cfg.torch_threads)
    cli.apply_budget(cfg)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    tags = {
        "method": cfg.method.name, "env": cfg.env.name, "ablation": cfg.ablation.name, "seed": cfg.seed,
        "budget": cfg.budget.name, "git_commit": tracking.git_commit(), "host": socket.gethostname(),
        "launcher": hydra_cfg.runtime.choices.get("hydra/launcher", "basic"),
        "hydra_job_num": hydra_cfg.job.num if multirun else 0,
        "hydra_sweep_dir": hydra_cfg.sweep.dir if multirun else "",
        "hydra_output_dir": hydra_cfg.runtime.output_dir,
    }
    run_name = f"{cfg.method.name}-{cfg.env.name}-{cfg.ablation.name}-s{cfg.seed}"
    run = tracking.Run(cfg.tracking.uri, cfg.tracking.experiment, run_name, tags,
                       params=tracking.flatten(resolved), flush_every_s=cfg.tracking.flush_every_s)
    run.log_text(OmegaConf.to_yaml(resolved), "config.yaml")
    run.log_text("\n".join(hydra_cfg.overrides.task) + "\n", "overrides.txt")
    # SIGTERM (scancel, preemption, a killed sweep) ends the job like Ctrl-C: the run is marked KILLED.
    signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        success = train(cfg, run)
    except KeyboardInterrupt:
        run.finish("KILLED")
        raise
    except BaseException:
        run.finish("FAILED")
        raise
    run.finish("FINISHED")
    uri = tracking.resolve_uri(cfg.tracking.uri)
    ui = f"mlflow ui --backend-store-uri {uri}" if uri.startswith("sqlite") else f"open {uri}"
    log.info("run %s finished in experiment '%s' | browse: %s | figures: make figures EXPERIMENT=%s "
             "-> reports/figures/success_rate.png", run.run_id, cfg.tracking.experiment, ui,
             cfg.tracking.experiment)
    return success


if __name__ == "__main__":
    sys.argv = sys.argv[:1] + cli.run_preflight_or_exit(sys.argv[1:])
    main()
