"""
Benchmark harness for the OFFICIAL TD-MPC2 agent (nicklashansen/tdmpc2) on CPU, run by
``python -m platform.bench.tdmpc2 --official-src DIR --official-python PY``:
    PY official_tdmpc2_harness.py DIR    (DIR: a checkout's tdmpc2/ folder, unmodified)
It is not imported by the project; PY is a venv with torch 2.13.0 and tensordict 0.12.4.

CPU adaptation (harness-only): the official agent hard-codes torch.device('cuda:0')
(tdmpc2.py, common/scale.py) and builds Adam with capturable=True (CUDA-only on
torch 2.13). We give exactly those two official modules a thin proxy of the
`torch` module in which
  * torch.device('cuda...')               -> torch.device('cpu')
  * torch.optim.Adam(..., capturable=True) -> capturable=False
Every other attribute is forwarded to the real torch module.
"""
import os, sys, time, types, statistics

sys.path.insert(0, os.path.abspath(sys.argv[1]))  # the official code imports `common.*`

import torch
torch.set_num_threads(2)
torch.manual_seed(0)

import common.scale as official_scale
import tdmpc2 as official_agent_mod
from common import MODEL_SIZE


# ---------------------------------------------------------------- CPU shim
_real_device = torch.device

def _cpu_device(*args, **kwargs):
    if args and isinstance(args[0], str) and args[0].startswith("cuda"):
        return _real_device("cpu")
    return _real_device(*args, **kwargs)

class _OptimProxy(types.ModuleType):
    def __init__(self):
        super().__init__("torch.optim")
    def __getattr__(self, name):
        return getattr(torch.optim, name)
    @staticmethod
    def Adam(*args, **kwargs):
        kwargs["capturable"] = False
        return torch.optim.Adam(*args, **kwargs)

class _TorchProxy(types.ModuleType):
    def __init__(self):
        super().__init__("torch")
        self.device = _cpu_device
        self.optim = _OptimProxy()
    def __getattr__(self, name):
        return getattr(torch, name)

_proxy = _TorchProxy()
official_agent_mod.torch = _proxy
official_scale.torch = _proxy


# ---------------------------------------------------------------- config
class Cfg(dict):
    __getattr__ = dict.__getitem__
    def __setattr__(self, k, v):
        self[k] = v

def make_cfg():
    cfg = Cfg(
        # environment
        task="bench", obs="state", episodic=False,
        # training (official config.yaml defaults)
        steps=10_000_000, batch_size=256, reward_coef=0.1, value_coef=0.1,
        termination_coef=1, consistency_coef=20, rho=0.5, lr=3e-4, enc_lr_scale=0.3,
        grad_clip_norm=20, tau=0.01, discount_denom=5, discount_min=0.95,
        discount_max=0.995, buffer_size=1_000_000,
        # planning
        mpc=True, iterations=6, num_samples=512, num_elites=64, num_pi_trajs=24,
        horizon=3, min_std=0.05, max_std=2, temperature=0.5,
        # actor
        log_std_min=-10, log_std_max=2, entropy_coef=1e-4,
        # critic
        num_bins=101, vmin=-10, vmax=+10,
        # architecture (config.yaml defaults, then overwritten by MODEL_SIZE[5] below)
        model_size=5, num_enc_layers=2, enc_dim=256, num_channels=32, mlp_dim=512,
        latent_dim=512, task_dim=96, num_q=5, dropout=0.01, simnorm_dim=8,
        # misc
        compile=False, seed=1,
        # env-derived (what parser.py / make_env fill in)
        obs_shape={"state": (43,)}, action_dim=7, episode_length=100,
    )
    # --- same derivations as official common/parser.py::parse_cfg ---
    cfg.bin_size = (cfg.vmax - cfg.vmin) / (cfg.num_bins - 1)
    for k, v in MODEL_SIZE[cfg.model_size].items():
        cfg[k] = v
    cfg.multitask = False
    cfg.task_dim = 0
    cfg.tasks = [cfg.task]
    return cfg


def main():
    print("# loadavg at start (1/5/15 min): %.2f %.2f %.2f  (>~0.5 means another process competes for the 2 cores)" % os.getloadavg())
    cfg = make_cfg()
    agent = official_agent_mod.TDMPC2(cfg)
    print("official params", agent.model.total_params)

    # ------------------------------------------------ planning (agent.act)
    obs = torch.randn(43)
    n_warm, n_rep = 2, 8
    for _ in range(n_warm):
        agent.act(obs, t0=False, eval_mode=False)
    plan_times = []
    for _ in range(n_rep):
        t = time.perf_counter()
        a = agent.act(obs, t0=False, eval_mode=False)
        plan_times.append((time.perf_counter() - t) * 1e3)
    assert a.shape == (cfg.action_dim,)

    # ------------------------------------------------ one gradient update (agent._update)
    H, B = cfg.horizon, cfg.batch_size
    def batch():
        o = torch.randn(H + 1, B, 43)
        act = torch.rand(H, B, cfg.action_dim) * 2 - 1
        rew = torch.randn(H, B, 1)
        term = torch.zeros(H, B, 1)
        return o, act, rew, term
    u_warm, u_rep = 2, 5
    for _ in range(u_warm):
        agent._update(*batch())
    upd_times = []
    for _ in range(u_rep):
        b = batch()
        t = time.perf_counter()
        info = agent._update(*b)
        upd_times.append((time.perf_counter() - t) * 1e3)
    assert torch.isfinite(info["total_loss"]), info

    print("official plan_ms %.2f" % statistics.median(plan_times))
    print("official update_ms %.2f" % statistics.median(upd_times))
    print("# plan_ms samples:", " ".join("%.1f" % x for x in plan_times),
          "| median %.2f" % statistics.median(plan_times))
    print("# update_ms samples:", " ".join("%.1f" % x for x in upd_times),
          "| median %.2f" % statistics.median(upd_times))
    print("# loadavg at end: %.2f %.2f %.2f" % os.getloadavg())
    print("# torch", torch.__version__, "threads", torch.get_num_threads(),
          "| total_loss %.4f" % float(info["total_loss"]))


if __name__ == "__main__":
    main()
