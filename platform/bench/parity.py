"""TD-MPC2 parity with the official code: the same weights, batch and noise, compared number by number.

    python -m platform.bench.parity --official-src CHECKOUT/tdmpc2 --official-python VENV/bin/python

Model size 5, a 43-dim state and a 7-dim action. Our agent's weights are randomised (every bias,
LayerNorm gain and zero-initialised head too, and the target Qs apart from the online ones, so
that no path is trivially zero), renamed to the official state-dict keys (``official_name``) and
loaded into the official agent, which ``official_tdmpc2_harness.py`` runs unmodified in its own
venv (torch 2.13.0, tensordict 0.12.4; the project does not depend on it). What is random is made
the same: dropout off in both, and torch's generator seeded identically before each compared call;
both draw the policy noise, the MPPI samples and the two Q members in the same order and shapes,
so they get the same numbers. Everything runs twice, in float32 (what training uses) and in
float64 (``torch.set_default_dtype`` in both processes): float32 results may part by rounding,
as the two codes order their floating-point operations differently (vmap against batched
matmuls, two Mish formulas), and chaotic steps (Adam's first step is about lr x sign(gradient);
MPPI's elite weights are exponentials of value gaps) magnify that; in float64 the same rounding
is ~1e-9 times smaller, so a row that agrees there and not in float32 differs by rounding alone,
and a row that differs in float64 differs in the algorithm. Compared, to 1e-5 relative in float32
(max |ours - theirs| / max |theirs|), and to 1e-8 in float64: the official code's own guards
(+1e-9 in MPPI's weight normalisation, +1e-8 under the entropy scale) part the two by ~1e-9,
while one float32 rounding anywhere would show as ~6e-8. In float64 the harness also maps the
official modules' hard-coded ``torch.float32`` / ``torch.float`` to float64 (the planner's
termination mask and initial std, the Q scale's buffers), as it maps their ``cuda`` to the CPU.

- the TD targets on one fixed batch of 256 sub-trajectories;
- one update on that batch: each loss term, the gradient norm, the Q scale, every gradient (after
  clipping) and every parameter after the step;
- two plans on one fixed observation (a cold start, then warm-started from the first): the MPPI
  mean, std and elite weights after each iteration.

Differences by design, listed in the table with why they leave the compared numbers unchanged:
we evaluate only the two sampled Q members (the official evaluates all five, then indexes the
same two); and the elite that is finally acted on is drawn with ``torch.multinomial`` from the
elite weights, the official with the Gumbel-max trick: the same categorical law, a different draw,
so the harness compares the two samplers' frequencies over many draws instead of one action.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

import gymnasium as gym
import numpy as np
import torch
from omegaconf import OmegaConf

from agents.common.planner import MPPI
from agents.tdmpc2 import TDMPC2Agent
from platform.bench.official_tdmpc2_harness import capture_grads, trace_after

OBS_DIM, ACTION_DIM, EPISODE, BATCH, HORIZON, SEED = 43, 7, 100, 256, 3, 0
TOLERANCE = {torch.float32: 1e-5, torch.float64: 1e-8}
DRAWS = 20_000  # elite draws per sampler for the selection-law check

LEAVES = {"linear.weight": "weight", "linear.bias": "bias", "norm.weight": "ln.weight", "norm.bias": "ln.bias"}
PREFIXES = {"_encoder": "_encoder.state", "_Qs": "_Qs.params", "_target_Qs": "_target_Qs_params"}


def official_name(name: str) -> str:
    """Our parameter name -> the official state-dict key: ``_dynamics.layers.0.linear.weight`` ->
    ``_dynamics.0.weight``, ``.norm.*`` -> ``.ln.*``, the encoder under ``_encoder.state``, the Q
    ensemble under ``_Qs.params`` and ``_target_Qs_params``; a plain output layer keeps its leaf."""
    module, _, rest = name.partition(".layers.")
    index, _, leaf = rest.partition(".")
    return f"{PREFIXES.get(module, module)}.{index}.{LEAVES.get(leaf, leaf)}"


def to_official(tensor: torch.Tensor) -> torch.Tensor:
    """Our ensemble layout -> the official one: weights (K, in, out) -> (K, out, in); biases and
    LayerNorm parameters (K, 1, out) -> (K, out). Single networks share nn.Linear's layout."""
    if tensor.dim() == 3 and tensor.shape[1] == 1:
        return tensor.squeeze(1)
    return tensor.transpose(1, 2) if tensor.dim() == 3 else tensor


def build_agent():
    params = OmegaConf.to_container(OmegaConf.load("conf/method/tdmpc2.yaml"))
    params.update(model_size=5, episode_length=EPISODE, buffer_size=1000, dropout=0.0)
    obs_space = gym.spaces.Dict({"state": gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)})
    agent = TDMPC2Agent(obs_space, gym.spaces.Box(-1, 1, (ACTION_DIM,), np.float32), params, seed=SEED)
    generator = torch.Generator().manual_seed(SEED)
    with torch.no_grad():
        for name, p in agent.model.named_parameters():
            if not name.endswith("weight") or "norm" in name or not p.any():  # biases, gains, zeroed heads
                p.add_(0.1 * torch.randn(p.shape, generator=generator))
        for target, online in zip(agent.model._target_Qs.parameters(), agent.model._Qs.parameters()):
            target.copy_(online + 0.01 * torch.randn(online.shape, generator=generator))
    return agent


def official_state(model) -> dict[str, torch.Tensor]:
    state = {}
    for name, tensor in model.state_dict().items():
        key = official_name(name)
        state[key] = to_official(tensor).contiguous().clone()
        if key.startswith("_Qs.params."):  # the official detached view of the same Qs
            state[key.replace("_Qs.params.", "_detach_Qs_params.")] = state[key]
    return state


def run_ours(agent, obs, batch) -> dict:
    out = {}
    torch.manual_seed(SEED)
    out["td_target"] = agent.targets(batch["obs"]["state"], batch["reward"])[1]
    out["mppi"] = []
    for cold in (True, False):
        record = []
        if cold:
            agent.reset(explore=False)
        torch.manual_seed(SEED)
        with trace_after(MPPI.search, "std = torch.maximum(new_std", ("mean", "std", "score"), record), \
                torch.no_grad():
            agent.plan(agent.model.encode(obs.unsqueeze(0)), explore=False)  # act() past the seed phase
        out["mppi"].append(record)
    names = {id(p): official_name(n) for n, p in agent.model.named_parameters()}
    grads = {}
    capture_grads(agent.optim, grads, names)
    capture_grads(agent.pi_optim, grads, names)
    torch.manual_seed(SEED)
    metrics = agent.learn(batch)
    cfg = agent.cfg
    metrics["total_loss"] = (cfg["consistency_coef"] * metrics["consistency_loss"] + cfg["reward_coef"]
                             * metrics["reward_loss"] + cfg["value_coef"] * metrics["value_loss"])
    out["losses"] = metrics
    out["grads"] = {k: to_official(v) for k, v in grads.items()}
    out["params"] = official_state(agent.model)
    score = out["mppi"][0][-1]["score"]
    torch.manual_seed(SEED)
    out["elite_draws"] = torch.multinomial(score, DRAWS, replacement=True)
    out["elite_draws_again"] = torch.multinomial(score, DRAWS, replacement=True)
    return out


def relative(ours: torch.Tensor, theirs: torch.Tensor) -> float:
    ours, theirs = ours.reshape(theirs.shape).double(), theirs.double()
    return float((ours - theirs).abs().max() / theirs.abs().max().clamp(min=1e-12))


def worst(ours: dict, theirs: dict) -> tuple[float, str]:
    assert ours.keys() == theirs.keys(), sorted(ours.keys() ^ theirs.keys())
    return max((relative(ours[k], theirs[k]), k) for k in theirs)


def total_variation(a: torch.Tensor, b: torch.Tensor, n: int) -> float:
    return 0.5 * float((torch.bincount(a, minlength=n) - torch.bincount(b, minlength=n)).abs().sum()) / len(a)


def table(ours: dict, theirs: dict) -> list[tuple[str, str, str, float | None, str]]:
    """(quantity, ours, official, relative difference, note) rows."""
    rows = [("TD targets (3 x 256)", f"{ours['td_target'].norm():.6g}", f"{theirs['td_target'].norm():.6g}",
             relative(ours["td_target"], theirs["td_target"]), "norm")]
    for key, label in (("consistency_loss", "consistency loss"), ("reward_loss", "reward loss"),
                       ("value_loss", "value loss"), ("total_loss", "total model loss"), ("pi_loss", "policy loss"),
                       ("grad_norm", "model gradient norm (before clipping)"), ("q_scale", "Q scale after update")):
        a, b = ours["losses"][key], theirs["losses"]["pi_scale" if key == "q_scale" else key]
        rows.append((label, f"{a:.7g}", f"{b:.7g}", abs(a - b) / max(abs(b), 1e-12), ""))
    diff, name = worst(ours["grads"], theirs["grads"])
    rows.append((f"gradients ({len(theirs['grads'])} tensors, clipped)", "", "", diff, f"worst: {name}"))
    diff, name = worst(ours["params"], theirs["params"])
    rows.append((f"parameters after the update ({len(theirs['params'])} tensors)", "", "", diff, f"worst: {name}"))
    for plan, label in enumerate(("cold start", "warm start")):
        for i, (a, b) in enumerate(zip(ours["mppi"][plan], theirs["mppi"][plan])):
            for key in ("mean", "std", "score"):
                rows.append((f"MPPI {label}, iteration {i + 1}: {key}", f"{a[key].norm():.6g}", f"{b[key].norm():.6g}",
                             relative(a[key], b[key]), "norm"))
    n = len(theirs["mppi"][0][-1]["score"])
    rows.append(("elite drawn to act on: total variation, multinomial vs Gumbel-max",
                 f"{total_variation(ours['elite_draws'], theirs['elite_draws'], n):.4f}",
                 f"{total_variation(ours['elite_draws'], ours['elite_draws_again'], n):.4f}", None,
                 f"by design; the second column: two multinomial samples of {DRAWS} (sampling noise alone)"))
    return rows


def compare(dtype: torch.dtype, official_src: str, official_python: str) -> tuple[dict, dict]:
    """Ours and the official agent's results, both in ``dtype``."""
    torch.set_default_dtype(dtype)
    agent = build_agent()
    generator = torch.Generator().manual_seed(SEED + 1)
    batch = {"obs": {"state": torch.randn(HORIZON + 1, BATCH, OBS_DIM, generator=generator)},
             "action": torch.rand(HORIZON, BATCH, ACTION_DIM, generator=generator) * 2 - 1,
             "reward": torch.randn(HORIZON, BATCH, 1, generator=generator)}
    obs = torch.randn(OBS_DIM, generator=generator)
    with tempfile.TemporaryDirectory() as tmp:
        inputs, outputs = os.path.join(tmp, "inputs.pt"), os.path.join(tmp, "outputs.pt")
        torch.save({"state_dict": official_state(agent.model), "seed": SEED, "obs": obs, "draws": DRAWS,
                    "dtype": str(dtype).removeprefix("torch."),
                    "batch": (batch["obs"]["state"], batch["action"], batch["reward"])}, inputs)
        harness = os.path.join(os.path.dirname(__file__), "official_tdmpc2_harness.py")
        done = subprocess.run([official_python, harness, official_src, "parity", inputs, outputs],
                              capture_output=True, text=True)
        if done.returncode:
            sys.exit(f"the official harness failed:\n{done.stderr[-3000:]}")
        theirs = torch.load(outputs)
    return run_ours(agent, obs, batch), theirs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--official-src", required=True, help="the tdmpc2/ folder of a checkout of the official code")
    parser.add_argument("--official-python", required=True, help="a Python with torch 2.13.0 and tensordict 0.12.4")
    args = parser.parse_args()
    if not os.path.isfile(os.path.join(args.official_src, "tdmpc2.py")):
        parser.error(f"--official-src {args.official_src} has no tdmpc2.py: pass the tdmpc2/ folder of a checkout "
                     "of github.com/nicklashansen/tdmpc2")
    if not os.access(args.official_python, os.X_OK):
        parser.error(f"--official-python {args.official_python} is not an executable; make one with "
                     "python -m venv V && V/bin/pip install torch==2.13.0 tensordict==0.12.4")
    torch.set_num_threads(2)
    tables = {dtype: table(*compare(dtype, args.official_src, args.official_python)) for dtype in TOLERANCE}
    print(f"TD-MPC2 parity, model size 5, {OBS_DIM} -> {ACTION_DIM}, batch {BATCH}; relative difference "
          f"max|ours - official| / max|official|; tolerance float32 {TOLERANCE[torch.float32]:g}, "
          f"float64 {TOLERANCE[torch.float64]:g}")
    print("| quantity | ours (float32) | official (float32) | difference float32 | difference float64 | verdict | |")
    print("|---|---|---|---|---|---|---|")
    failures = 0
    for row32, row64 in zip(tables[torch.float32], tables[torch.float64]):
        quantity, a, b, diff32, note = row32
        diff64 = row64[3]
        if diff32 is None:
            verdict = "by design"
        elif diff64 > TOLERANCE[torch.float64]:
            verdict, failures = "DIFFERS", failures + 1
        else:
            verdict = "ok" if diff32 <= TOLERANCE[torch.float32] else "rounding (float64 agrees)"
        fmt = lambda d: "" if d is None else f"{d:.1e}"
        print(f"| {quantity} | {a} | {b} | {fmt(diff32)} | {fmt(diff64)} | {verdict} | {note} |")
    print("by design: ours computes only the two sampled Q members in planning and the policy loss (the official "
          "computes all five and indexes the same two); the identical rows above include both")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
