"""The speed benchmark's flags: a bad value stops it with one error line before anything is timed."""
import subprocess
import sys

import pytest

from tests.helpers import ROOT


@pytest.mark.parametrize("flag, value", [("--threads", "0"), ("--official-rounds", "0"), ("--repeats", "0")])
def test_a_bad_count_stops_the_bench_before_it_builds_an_agent(flag, value):
    done = subprocess.run([sys.executable, "-m", "platform.bench.tdmpc2", flag, value], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stdout == ""  # nothing measured: its first line (torch, threads) is never printed
    assert done.stderr.splitlines()[-1].endswith(f"argument {flag}: must be at least 1, got {value}")
