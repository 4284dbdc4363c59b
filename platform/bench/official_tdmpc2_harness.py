"""
Harness for the OFFICIAL TD-MPC2 agent (nicklashansen/tdmpc2) on CPU, run unmodified by
    PY official_tdmpc2_harness.py DIR [SIZE [THREADS]]  speed at model size SIZE (default 5) on THREADS torch
                                                      threads (default 2; python -m platform.bench.tdmpc2),
                                                      and over its own matrix products (matmul_floor.py)
    PY official_tdmpc2_harness.py DIR parity IN OUT   parity (python -m platform.bench.parity)
DIR: a checkout's tdmpc2/ folder; PY: a venv with torch 2.13.0 and tensordict 0.12.4. The project
never imports the official code; ``platform.bench.parity`` imports only ``trace_after`` from here.

CPU adaptation (harness-only): the official agent hard-codes torch.device('cuda:0')
(tdmpc2.py, common/scale.py) and builds Adam with capturable=True (CUDA-only on
torch 2.13). We give exactly those two official modules a thin proxy of the
`torch` module in which
  * torch.device('cuda...')               -> torch.device('cpu')
  * torch.optim.Adam(..., capturable=True) -> capturable=False
  * parity in float64 only: torch.float32 and torch.float -> torch.float64
Every other attribute is forwarded to the real torch module.
"""
import contextlib
import inspect
import os
import statistics
import sys
import time
import types

import torch


@contextlib.contextmanager
def trace_after(function, marker: str, names: tuple, record: list):
    """While active, appends the locals ``names`` (cloned) of every frame of ``function`` just after
    each execution of its source line containing ``marker``: values inside a loop, no code changed."""
    function = inspect.unwrap(function)  # past decorators such as torch.no_grad
    lines, first = inspect.getsourcelines(function)
    target = first + next(i for i, line in enumerate(lines) if marker in line)
    code, pending = function.__code__, False

    def local(frame, event, arg):
        nonlocal pending
        if event == "line":
            if pending:  # the marker line has just run: its assignments are visible now
                record.append({n: frame.f_locals[n].detach().clone() for n in names})
            pending = frame.f_lineno == target
        return local

    sys.settrace(lambda frame, event, arg: local if frame.f_code is code else None)
    try:
        yield record
    finally:
        sys.settrace(None)


def load_official(source: str, dtype=None):
    """The official agent module and model sizes, with the CPU shim applied (and ``dtype`` for the
    official modules' hard-coded float32, if given)."""
    sys.path.insert(0, os.path.abspath(source))  # the official code imports `common.*`
    import common.scale as official_scale
    import tdmpc2 as official_agent_mod
    from common import MODEL_SIZE

    real_device = torch.device

    def cpu_device(*args, **kwargs):
        if args and isinstance(args[0], str) and args[0].startswith("cuda"):
            return real_device("cpu")
        return real_device(*args, **kwargs)

    class OptimProxy(types.ModuleType):
        def __init__(self):
            super().__init__("torch.optim")

        def __getattr__(self, name):
            return getattr(torch.optim, name)

        @staticmethod
        def Adam(*args, **kwargs):
            kwargs["capturable"] = False
            return torch.optim.Adam(*args, **kwargs)

    class TorchProxy(types.ModuleType):
        def __init__(self):
            super().__init__("torch")
            self.device = cpu_device
            self.optim = OptimProxy()
            if dtype is not None:
                self.float32 = self.float = dtype

        def __getattr__(self, name):
            return getattr(torch, name)

    proxy = TorchProxy()
    official_agent_mod.torch = proxy
    official_scale.torch = proxy
    return official_agent_mod, MODEL_SIZE


# ---------------------------------------------------------------- config
class Cfg(dict):
    __getattr__ = dict.__getitem__
    def __setattr__(self, k, v):
        self[k] = v

def make_cfg(MODEL_SIZE, dropout=0.01, model_size=5):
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
        # architecture (config.yaml defaults, then overwritten by MODEL_SIZE[model_size] below)
        model_size=model_size, num_enc_layers=2, enc_dim=256, num_channels=32, mlp_dim=512,
        latent_dim=512, task_dim=96, num_q=5, dropout=dropout, simnorm_dim=8,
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


def speed(source, model_size=5, threads=2):
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    official_agent_mod, MODEL_SIZE = load_official(source)
    print("# loadavg at start (1/5/15 min): %.2f %.2f %.2f  (>~0.5 means another process competes for the 2 cores)" % os.getloadavg())
    cfg = make_cfg(MODEL_SIZE, model_size=model_size)
    agent = official_agent_mod.TDMPC2(cfg)
    print("official params", agent.model.total_params)

    # Its own matrix products, recorded and replayed alone right after each timed call, as ours are
    # (matmul_floor.py, beside this script): the official code's time over them, free of the drift.
    import matmul_floor

    def timed(fn, n_warm, n_rep):
        """ms of each call, each call's ratio to the replay of its products just after it, their
        GFLOP, and the last call's result."""
        for _ in range(n_warm):
            fn()
        products = matmul_floor.record(fn)
        replay, ms, ratios = matmul_floor.replayer(products), [], []
        for _ in range(n_rep):
            t = time.perf_counter()
            out = fn()
            ms.append((time.perf_counter() - t) * 1e3)
            t = time.perf_counter()
            replay()
            ratios.append(ms[-1] / ((time.perf_counter() - t) * 1e3))
        return ms, ratios, matmul_floor.flops(products) / 1e9, out

    # ------------------------------------------------ planning (agent.act)
    obs = torch.randn(43)
    plan_times, plan_ratios, plan_gflop, a = timed(lambda: agent.act(obs, t0=False, eval_mode=False), 2, 8)
    assert a.shape == (cfg.action_dim,)

    # ------------------------------------------------ one gradient update (agent._update)
    H, B = cfg.horizon, cfg.batch_size
    def batch():
        o = torch.randn(H + 1, B, 43)
        act = torch.rand(H, B, cfg.action_dim) * 2 - 1
        rew = torch.randn(H, B, 1)
        term = torch.zeros(H, B, 1)
        return o, act, rew, term
    b = batch()
    upd_times, upd_ratios, upd_gflop, info = timed(lambda: agent._update(*b), 2, 5)
    assert torch.isfinite(info["total_loss"]), info

    print("official plan_ms %.2f" % statistics.median(plan_times))
    print("official update_ms %.2f" % statistics.median(upd_times))
    print("official plan_over_own %.3f" % statistics.median(plan_ratios))  # over its own products
    print("official update_over_own %.3f" % statistics.median(upd_ratios))
    print("official plan_own_gflop %.3f" % plan_gflop)
    print("official update_own_gflop %.3f" % upd_gflop)
    print("# plan_ms samples:", " ".join("%.1f" % x for x in plan_times),
          "| median %.2f" % statistics.median(plan_times))
    print("# update_ms samples:", " ".join("%.1f" % x for x in upd_times),
          "| median %.2f" % statistics.median(upd_times))
    print("# loadavg at end: %.2f %.2f %.2f" % os.getloadavg())
    print("# torch", torch.__version__, "threads", torch.get_num_threads(),
          "| total_loss %.4f" % float(info["total_loss"]))


def capture_grads(optimizer, into: dict, names: dict) -> None:
    """Before each step of ``optimizer``, the (clipped) gradient of every parameter by name."""
    def hook(opt, args, kwargs):
        for group in opt.param_groups:
            for p in group["params"]:
                if p.grad is not None:
                    into[names[id(p)]] = p.grad.detach().clone()
    optimizer.register_step_pre_hook(hook)


def parity(source, inputs_path, outputs_path):
    """Two plans, then one update, of the official agent from the weights, batch and seeds in IN."""
    torch.set_num_threads(2)
    inputs = torch.load(inputs_path)
    dtype = getattr(torch, inputs["dtype"])
    torch.set_default_dtype(dtype)
    official_agent_mod, MODEL_SIZE = load_official(source, dtype)
    from common import math as official_math
    cfg = make_cfg(MODEL_SIZE, dropout=0.0)
    agent = official_agent_mod.TDMPC2(cfg)
    missing, unexpected = agent.model.load_state_dict(inputs["state_dict"], strict=False)
    assert not unexpected, unexpected
    state = agent.model.state_dict()
    for name, value in inputs["state_dict"].items():  # every weight arrived, detached Qs included
        assert torch.equal(state[name], value), name
    names = {id(p): n for n, p in agent.model.named_parameters()}
    seed, (obs, action, reward) = inputs["seed"], inputs["batch"]
    terminated = torch.zeros_like(reward)
    out = {}

    torch.manual_seed(seed)
    with torch.no_grad():
        out["td_target"] = agent._td_target(agent.model.encode(obs[1:], None), reward, terminated, None)

    out["mppi"] = []
    for t0 in (True, False):  # a cold start, then a warm start from the first plan's mean
        record = []
        torch.manual_seed(seed)
        with trace_after(official_agent_mod.TDMPC2._plan, "std = std.clamp(", ("mean", "std", "score"), record):
            agent.act(inputs["obs"], t0=t0, eval_mode=True)
        out["mppi"].append(record)
    grads = {}
    capture_grads(agent.optim, grads, names)
    capture_grads(agent.pi_optim, grads, names)
    torch.manual_seed(seed)
    info = agent._update(obs, action, reward, terminated)
    out["losses"] = {k: float(info[k]) for k in ("consistency_loss", "reward_loss", "value_loss", "total_loss",
                                                   "pi_loss", "grad_norm", "pi_scale")}
    out["grads"] = grads
    out["params"] = {k: v.detach().clone() for k, v in agent.model.state_dict().items()
                     if k in inputs["state_dict"]}

    score = out["mppi"][0][-1]["score"].squeeze(1)
    torch.manual_seed(seed)
    out["elite_draws"] = torch.stack([official_math.gumbel_softmax_sample(score)
                                      for _ in range(inputs["draws"])])
    torch.save(out, outputs_path)


if __name__ == "__main__":
    if sys.argv[2:3] == ["parity"]:
        parity(*sys.argv[1:2], *sys.argv[3:5])
    else:
        speed(sys.argv[1], *map(int, sys.argv[2:4]))
