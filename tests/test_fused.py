"""The fused CPU kernels as an option (agents/common/fused.py, the config's ``fused_kernels``): both
paths give the same values and gradients in every layer that uses the kernels, ``off`` never calls
them, ``on`` refuses to run without them, and the cache key and the import ask nothing of a system
that may not be Linux."""
from __future__ import annotations

import logging
import os
import shutil
import subprocess
import sys

import pytest
import torch

from agents.common import fused
from agents.common.math import TwoHot
from agents.common.nets import SimNorm, mlp
from tests.helpers import ROOT

HAS_COMPILER = shutil.which((os.environ.get("CC") or "cc").split()[0]) is not None
needs_compiler = pytest.mark.skipif(not HAS_COMPILER, reason="no C compiler ($CC or cc): the kernels cannot build")


@pytest.fixture(autouse=True)
def _auto_afterwards():
    """Each test leaves the process as it found it: auto, the library found again on its next use."""
    yield
    fused._mode = "auto"
    fused.library.cache_clear()


def _forward_backward(net, x, **kwargs):
    """The output and the gradients of the input and every parameter, dropout masks drawn alike."""
    net.zero_grad(set_to_none=True)
    x = x.clone().requires_grad_()
    torch.manual_seed(1)
    out = net(x, **kwargs)
    torch.manual_seed(2)
    out.backward(torch.randn_like(out))
    return [out.detach(), x.grad, *(p.grad for p in net.parameters() if p.grad is not None)]


def _both_paths(fn):
    """fn() with the kernels (fused_kernels=on) and without them (off)."""
    assert fused.configure("on")
    ours = fn()
    assert not fused.configure("off")
    return ours, fn()


def _close(ours, reference):
    assert len(ours) == len(reference)
    for a, b in zip(ours, reference):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * max(1.0, float(b.abs().max())))


def _nontrivial(net):
    """Linear biases, gains and biases away from their initial 0, 1, 0, so a wrong term shows."""
    with torch.no_grad():
        for p in net.parameters():
            p.add_(torch.randn_like(p) * 0.5)
    return net


@needs_compiler
@pytest.mark.parametrize("case", ["network", "ensemble", "ensemble, two members, dropout"])
def test_layer_norm_mish_blocks_match_with_and_without_the_kernels(case):
    torch.manual_seed(0)
    members, dropout, kwargs = {"network": (None, 0.0, {}), "ensemble": (3, 0.0, {}),
                                "ensemble, two members, dropout": (5, 0.3, {"members": torch.tensor([3, 1])})}[case]
    net = _nontrivial(mlp(13, [32, 19], 4, members=members, dropout=dropout))  # 19: a vector loop's tail
    x = torch.randn(2, 24, 13)
    ours, reference = _both_paths(lambda: _forward_backward(net, x, **kwargs))
    assert len(ours) == 2 + 2 * 4 + 2  # out, x, each block's linear weight and bias, gain and bias; the head's 2
    _close(ours, reference)
    with torch.no_grad():  # planning: no autograd record (the kernel may write over its input)
        torch.manual_seed(1)
        _close(_both_paths(lambda: [net(x, **kwargs)])[0], [ours[0]])


@needs_compiler
@pytest.mark.parametrize("group", [8, 5])
def test_layer_norm_simnorm_block_matches_with_and_without_the_kernels(group):
    torch.manual_seed(0)
    net = _nontrivial(mlp(11, [16], group * 3, out_act=SimNorm(group)))
    x = torch.randn(40, 11)
    ours, reference = _both_paths(lambda: _forward_backward(net, x))
    _close(ours, reference)
    with torch.no_grad():
        _close(*_both_paths(lambda: [net(x)]))


@needs_compiler
def test_two_hot_decoding_matches_with_and_without_the_kernels():
    torch.manual_seed(0)
    two_hot, logits = TwoHot(101, -10, 10), torch.randn(3, 17, 101) * 3
    with torch.no_grad():
        ours, reference = _both_paths(lambda: [two_hot.decode(logits)])
    _close(ours, reference)


def test_off_never_calls_the_kernels(monkeypatch, caplog):
    def refuse(*_, **__):
        raise AssertionError("a kernel ran with fused_kernels=off")

    for name in fused.KERNEL_CALLS:
        monkeypatch.setattr(fused, name, refuse)
    with caplog.at_level(logging.INFO, logger=fused.__name__):
        assert fused.configure("off") is False
    assert caplog.messages == ["fused CPU kernels: off (fused_kernels=off)"]
    assert not fused.usable(torch.zeros(1)) and fused.library() is None
    net = mlp(9, [16], 8, out_act=SimNorm(8), members=None)
    _forward_backward(net, torch.randn(5, 9))
    _forward_backward(mlp(9, [16, 16], 3, members=2, dropout=0.2), torch.randn(5, 9))
    with torch.no_grad():
        TwoHot().decode(torch.randn(4, 101))


@needs_compiler
def test_on_logs_the_library_it_runs(caplog):
    with caplog.at_level(logging.INFO, logger=fused.__name__):
        assert fused.configure("on") is True
    [line] = caplog.messages
    assert line.startswith("fused CPU kernels: on (") and line.endswith(".so)")
    assert os.path.exists(line[len("fused CPU kernels: on ("):-1])
    assert fused.usable(torch.zeros(1))
    assert not fused.usable(torch.zeros(1, dtype=torch.float64))


def test_without_a_compiler_on_fails_in_one_line_and_auto_falls_back_with_one_log_line(monkeypatch, tmp_path,
                                                                                      caplog):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    with pytest.raises(fused.KernelsUnavailable) as error:
        fused.configure("on")
    message = str(error.value)
    assert "\n" not in message and "install a C compiler" in message and "fused_kernels=auto" in message
    with caplog.at_level(logging.INFO, logger=fused.__name__), pytest.warns(UserWarning, match="Fix: install"):
        assert fused.configure("auto") is False
    [line] = caplog.messages
    assert line.startswith("fused CPU kernels: off (did not build") and "install a C compiler" in line
    assert not fused.usable(torch.zeros(1))
    assert not list(tmp_path.rglob("*.so"))
    with pytest.raises(ValueError, match="auto | on | off"):
        fused.configure("yes")


def test_the_cache_key_covers_compiler_flags_source_and_cpu_features(monkeypatch, tmp_path):
    compiler, flags = ["cc"], fused.flags()
    key = fused.cache_key(compiler, flags)
    assert fused.cache_key(compiler, flags) == key
    assert fused.cache_key(compiler, [*flags, "-O2"]) != key
    assert fused.cache_key([str(tmp_path / "other-cc")], flags) != key  # another compiler
    monkeypatch.setattr(fused, "_compiler_identity", lambda c: "cc (Debian 99.1) 99.1")
    assert fused.cache_key(compiler, flags) != key  # the same command, an upgraded compiler
    monkeypatch.undo()
    source = tmp_path / "fused.c"
    source.write_text(fused.SOURCE.read_text() + "\n/* changed */\n")
    monkeypatch.setattr(fused, "SOURCE", source)
    assert fused.cache_key(compiler, flags) != key
    monkeypatch.undo()
    # the CPU: x86's flags and ARM's Features lines, and without /proc/cpuinfo the machine's names
    cpuinfo = tmp_path / "cpuinfo"
    monkeypatch.setattr(fused, "CPUINFO", cpuinfo)
    keys = set()
    for text in ("processor\t: 0\nflags\t\t: fpu sse2 avx2\n", "processor\t: 0\nflags\t\t: fpu sse2 avx512f\n",
                 "processor\t: 0\nFeatures\t: fp asimd aes\nCPU part\t: 0xd0c\n",
                 "processor\t: 0\nFeatures\t: fp asimd aes sve\nCPU part\t: 0xd40\n"):
        cpuinfo.write_text(text)
        features = fused._cpu_features()
        assert features.split(":", 1)[0].strip() in ("flags", "Features")
        keys.add(fused.cache_key(compiler, flags))
    assert len(keys) == 4
    cpuinfo.unlink()
    assert fused._cpu_features().strip()  # machine and processor, through the standard library's platform


def test_import_and_flags_need_no_unix_call():
    """Importing fused (and choosing its flags) works without os.uname, which Windows lacks (numpy
    and torch, imported first, call it on Linux only)."""
    code = ("import os, numpy, torch; del os.uname; from agents.common import fused; assert fused.flags(); "
            "assert fused._cpu_features(); print('ok')")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
