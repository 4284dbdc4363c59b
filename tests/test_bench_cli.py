"""The speed benchmark: a bad flag value stops it with one error line before anything is timed, and
its timers of the kernels and of the products leave what they time as it is."""
import ast
import inspect
import subprocess
import sys

import pytest
import torch

from agents.common import fused
from platform.bench.tdmpc2 import TIMERS, _work
from tests.helpers import ROOT


@pytest.mark.parametrize("flag, value", [("--threads", "0"), ("--official-rounds", "0"), ("--repeats", "0")])
def test_a_bad_count_stops_the_bench_before_it_builds_an_agent(flag, value):
    done = subprocess.run([sys.executable, "-m", "platform.bench.tdmpc2", flag, value], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stdout == ""  # nothing measured: its first line (torch, threads) is never printed
    assert done.stderr.splitlines()[-1].endswith(f"argument {flag}: must be at least 1, got {value}")


@pytest.mark.parametrize("timer", TIMERS)
def test_timing_kernels_or_products_leaves_plans_and_updates_as_they_are(timer):
    """The bench's last lines time a plan's and an update's kernels and products inside them. Timing
    the kernels hot runs every kernel call twice: the second run must not reach the results (a kernel
    that writes over its input is repeated on a copy); the products are timed inside a dispatch mode."""
    callers = {node.name for node in ast.walk(ast.parse(inspect.getsource(fused)))
               if isinstance(node, ast.FunctionDef) and "library()." in ast.unparse(node)}
    assert callers == set(fused.KERNEL_CALLS), "every function calling the C library must be timed"
    originals = {name: getattr(fused, name) for name in fused.KERNEL_CALLS}
    runs = []
    for timed in (False, True):
        torch.manual_seed(0)
        agent, work = _work(1, "cpu")
        out, seconds = [], []
        for name in ("plan", "update", "plan"):  # the update trains with dropout; the second plan sees its result
            def step(name=name):
                out.append(work[name]())
            if timed:
                seconds.append(TIMERS[timer](step))
            else:
                step()
        runs.append((out, [p.detach().clone() for p in agent.model.parameters()], seconds))
    (plain, plain_params, _), (timed, timed_params, seconds) = runs
    assert len(seconds) == 3 and all(s > 0 for s in seconds)
    assert {name: getattr(fused, name) for name in fused.KERNEL_CALLS} == originals
    for a, b in zip(plain, timed):
        if isinstance(a, dict):
            assert a == b
        else:
            assert torch.equal(torch.as_tensor(a), torch.as_tensor(b))
    assert all(torch.equal(a, b) for a, b in zip(plain_params, timed_params))
