"""LayerNorm, its gain and bias, and Mish in one pass on the CPU (``layer_norm_mish.c``).

Every hidden layer of TD-MPC2 ends in these three; in torch they are ~8 elementwise passes and
allocations, which on a CPU cost about a quarter of a plan at model size 1. The C file is built
once per machine and CPU with the system C compiler (``$CC``, else ``cc``; well under a second) into
``$XDG_CACHE_HOME/cgthwm/kernels`` and loaded with ctypes. Its OpenMP runtime is the one torch
already loaded, so it runs on torch's threads. Where it cannot run (no compiler, a GPU tensor, under
torch.compile, which fuses the same ops itself) nets.Block takes the torch ops instead.
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import subprocess
import tempfile
import warnings
from pathlib import Path

import torch

SOURCE = Path(__file__).with_name("layer_norm_mish.c")
FLAGS = ["-O3", "-march=native", "-fno-math-errno", "-fopenmp", "-shared", "-fPIC"]


def _cpu_flags() -> str:
    """The CPU's feature flags: a library built with -march=native must not move to another CPU."""
    try:
        return next((line for line in open("/proc/cpuinfo") if line.startswith("flags")), "")
    except OSError:  # not Linux
        return os.uname().machine


@functools.cache
def library() -> ctypes.CDLL | None:
    """The built kernel (cached per source, flags, compiler and CPU), or None with a warning."""
    compiler = os.environ.get("CC", "cc")
    key = hashlib.sha256("\0".join([SOURCE.read_text(), *FLAGS, compiler, _cpu_flags()]).encode()).hexdigest()[:16]
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "cgthwm" / "kernels"
    path = cache / f"layer_norm_mish-{key}.so"
    if not path.exists():
        cache.mkdir(parents=True, exist_ok=True)
        fd, partial = tempfile.mkstemp(suffix=".so", dir=cache)
        os.close(fd)
        try:
            subprocess.run([compiler, *FLAGS, str(SOURCE), "-o", partial], check=True, capture_output=True, text=True)
        except (OSError, subprocess.CalledProcessError) as error:
            os.unlink(partial)
            detail = (getattr(error, "stderr", None) or str(error)).strip().splitlines()[-1:]
            warnings.warn(f"the fused LayerNorm+Mish CPU kernel did not build ({' '.join(detail)}); "
                          f"using torch ops (slower). Fix: install a C compiler with OpenMP (apt install gcc) or set CC")
            return None
        os.replace(partial, path)  # atomic: parallel test workers may build at the same time
    lib = ctypes.CDLL(str(path))
    floats, i64 = ctypes.c_void_p, ctypes.c_int64
    lib.forward.argtypes = [floats] * 6 + [i64, ctypes.c_int, i64]
    lib.backward.argtypes = [floats] * 9 + [i64, ctypes.c_int, i64, i64, ctypes.c_int]
    return lib


def usable(x: torch.Tensor) -> bool:
    return (x.device.type == "cpu" and x.dtype == torch.float32 and not torch.compiler.is_compiling()
            and library() is not None)


def _layout(x: torch.Tensor, gain: torch.Tensor) -> tuple[int, int, int, int]:
    """(rows, dim, rows per member, members): one gain per row block of an ensemble (K, N, dim)."""
    dim = x.shape[-1]
    rows = x.numel() // dim
    members = gain.numel() // dim
    return rows, dim, rows // members, members


def _pointers(*tensors: torch.Tensor) -> list[int]:
    return [t.data_ptr() for t in tensors]


class _LayerNormMish(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, gain, bias):
        x, gain, bias = x.contiguous(), gain.contiguous(), bias.contiguous()
        rows, dim, per_member, _ = _layout(x, gain)
        y, mean, rstd = torch.empty_like(x), x.new_empty(rows), x.new_empty(rows)
        library().forward(*_pointers(x, gain, bias, y, mean, rstd), rows, dim, per_member)
        ctx.save_for_backward(x, gain, bias, mean, rstd)
        return y

    @staticmethod
    def backward(ctx, dy):
        x, gain, bias, mean, rstd = ctx.saved_tensors
        dy = dy.contiguous()
        rows, dim, per_member, members = _layout(x, gain)
        threads = torch.get_num_threads()  # each thread sums its rows' gain and bias gradients apart
        dx = torch.empty_like(x)
        dgain, dbias = x.new_zeros(threads, members, dim), x.new_zeros(threads, members, dim)
        library().backward(*_pointers(x, gain, bias, mean, rstd, dy, dx, dgain, dbias), rows, dim, per_member,
                           members, threads)
        return dx, dgain.sum(0).view_as(gain), dbias.sum(0).view_as(bias)


def layer_norm_mish(x: torch.Tensor, gain: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """Mish(LayerNorm(x) gain + bias) over the last dim; ``gain`` and ``bias`` are (dim) vectors,
    or (K, 1, dim) for an ensemble's (K, N, dim). Needs ``usable(x)``."""
    return _LayerNormMish.apply(x, gain, bias)
