"""Fused CPU kernels (``fused.c``): a hidden layer's bias, dropout mask, LayerNorm, its gain and
bias, and Mish in one pass after a bias-free matrix product, and one pass back; a latent's output
layer (bias, LayerNorm, SimNorm) likewise; two-hot decoding in one pass.

Every hidden layer of TD-MPC2 ends in the first; in torch they are ~9 elementwise passes and
allocations (the bias copied into the product's output among them), which on a CPU cost about a
quarter of a plan at model size 1. Every reward and Q prediction in a plan is decoded from 101
logits: softmax, weights, sum and symexp, 8 more passes. The C file is built once per machine and
CPU with the system C compiler (``$CC``, else ``cc``; well under a second) into
``$XDG_CACHE_HOME/cgthwm/kernels`` and loaded with ctypes. Its OpenMP runtime is the one torch
already loaded, so it runs on torch's threads. Where it cannot run (no compiler, a GPU tensor,
float64) the torch ops run instead. Compiled graphs call them as operators (``_INFERENCE``, and the
custom operators with a backward for the update's losses).

Whether they run is the config's ``fused_kernels`` (``configure``, once per job): ``auto`` uses them
where they build, ``on`` refuses to run without them, ``off`` runs the torch ops only. A process that
never calls ``configure`` (tests, benchmarks) is ``auto``. Nothing here asks the system anything at
import: the compiler, the CPU and the build are looked at on the first forward (or ``configure``).
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import importlib.util
import logging
import os
import shlex
import subprocess
import sys
import sysconfig
import tempfile
import warnings
from pathlib import Path

import torch

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("fused.c")
CPUINFO = Path("/proc/cpuinfo")  # Linux's; elsewhere the key takes the machine and processor names
MODES = ("auto", "on", "off")
FIX = "install a C compiler with OpenMP (apt install gcc) or set CC"
_mode = "auto"


class KernelsUnavailable(RuntimeError):
    """fused_kernels=on, and the kernels cannot build or load; the message is one line with the fix."""


def configure(mode: str) -> bool:
    """Sets this process's path (the config's ``fused_kernels``: auto | on | off), builds or loads
    the kernels now unless ``off``, logs which path runs, and returns whether the kernels run.
    ``on`` raises KernelsUnavailable where they do not build."""
    global _mode
    if mode not in MODES:
        raise ValueError(f"fused_kernels={mode!r}: choose one of {' | '.join(MODES)}")
    _mode = mode
    library.cache_clear()
    return library() is not None


def _machine() -> str:
    """The CPU architecture, without os.uname (absent on Windows) or the platform module (which from
    the repo root is the project's package)."""
    if hasattr(os, "uname"):
        return os.uname().machine
    return os.environ.get("PROCESSOR_ARCHITECTURE", sysconfig.get_platform())


def _stdlib_platform():
    """The standard library's ``platform`` module, whichever module ``import platform`` names here."""
    module = sys.modules.get("platform")
    stdlib = Path(sysconfig.get_path("stdlib"))
    if module is not None and Path(getattr(module, "__file__", "") or "").parent == stdlib:
        return module
    spec = importlib.util.spec_from_file_location("_stdlib_platform", stdlib / "platform.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def flags() -> list[str]:
    """The compiler flags. gcc tunes its Intel AVX-512 targets for 256-bit vectors; MKL's products
    already run 512-bit ones, so the kernels lose no clock speed to them: 0.72-0.96x the 256-bit
    build's time on an Ice Lake Xeon."""
    out = ["-O3", "-march=native", "-fno-math-errno", "-fopenmp", "-shared", "-fPIC"]
    if _machine().lower() in ("x86_64", "amd64"):
        out.append("-mprefer-vector-width=512")
    return out


def _cpu_features() -> str:
    """The CPU's feature flags (x86's ``flags``, ARM's ``Features``): a library built with
    -march=native must not move to another CPU. Without /proc/cpuinfo: the machine and processor."""
    try:
        with open(CPUINFO) as info:
            lines = sorted({line.strip() for line in info if line.split(":")[0].strip() in ("flags", "Features")})
        if lines:
            return "\n".join(lines)
    except OSError:
        pass
    try:
        stdlib = _stdlib_platform()
        return f"{stdlib.machine()} {stdlib.processor()}"
    except Exception:  # noqa: BLE001 - a key that is only coarser
        return _machine()


def _compiler() -> list[str]:
    cc = os.environ.get("CC") or "cc"
    return (shlex.split(cc) if os.name == "posix" else None) or [cc]


def _compiler_identity(compiler: list[str]) -> str:
    """``cc --version``: the key changes when the compiler does (an upgrade, another CC)."""
    try:
        return subprocess.run([*compiler, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError) as error:
        return repr(error)  # it cannot run: the build below fails and says why


def cache_key(compiler: list[str], build_flags: list[str]) -> str:
    """Of the source, the flags, the compiler (its command and its --version) and the CPU's features."""
    parts = [SOURCE.read_text(), *build_flags, *compiler, _compiler_identity(compiler), _cpu_features()]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


def _unavailable(reason: str) -> None:
    """auto: the torch ops take over, with a warning and one log line; on: a one-line error."""
    if _mode == "on":
        raise KernelsUnavailable(f"fused_kernels=on but the fused CPU kernels {reason}; fix: {FIX}, "
                                 "or set fused_kernels=auto (or off) to run the torch ops")
    message = f"fused CPU kernels: off ({reason}; fix: {FIX})"
    log.warning(message)
    warnings.warn(f"the fused CPU kernels {reason}; using torch ops (slower). Fix: {FIX}")


@functools.cache
def library() -> ctypes.CDLL | None:
    """The built kernel (cached per source, flags, compiler and CPU), or None: ``off``, or (``auto``)
    with a warning where it does not build. Logs one line saying which path runs."""
    if _mode == "off":
        log.info("fused CPU kernels: off (fused_kernels=off)")
        return None
    compiler, build_flags = _compiler(), flags()
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "cgthwm" / "kernels"
    path = cache / f"fused-{cache_key(compiler, build_flags)}.so"
    if not path.exists():
        cache.mkdir(parents=True, exist_ok=True)
        fd, partial = tempfile.mkstemp(suffix=".so", dir=cache)
        os.close(fd)
        try:
            subprocess.run([*compiler, *build_flags, str(SOURCE), "-o", partial], check=True, capture_output=True,
                           text=True)
        except (OSError, subprocess.CalledProcessError) as error:
            os.unlink(partial)
            detail = " ".join((getattr(error, "stderr", None) or str(error)).strip().splitlines()[-1:])
            _unavailable(f"did not build ({detail})")
            return None
        os.replace(partial, path)  # atomic: parallel test workers may build at the same time
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as error:
        _unavailable(f"did not load ({error})")
        return None
    floats, i64 = ctypes.c_void_p, ctypes.c_int64
    lib.forward.argtypes = [floats] * 8 + [i64, ctypes.c_int, i64]
    lib.backward.argtypes = [floats] * 14 + [i64, ctypes.c_int, i64, i64, ctypes.c_int, ctypes.c_int]
    lib.layer_norm_simnorm.argtypes = [floats] * 7 + [i64, ctypes.c_int, ctypes.c_int]
    lib.two_hot_decode.argtypes = [floats] * 2 + [i64, ctypes.c_int, ctypes.c_float, ctypes.c_float]
    log.info("fused CPU kernels: on (%s)", path)
    return lib


def _built() -> bool:
    return library() is not None


def before_compile() -> None:
    """torch.compile must take ``_built``'s value at tracing, not trace the build inside it. Marking
    it imports torch._dynamo (~2 s), so only a run that compiles does it (it marks ``_built`` itself)."""
    torch.compiler.assume_constant_result(_built)


def usable(x: torch.Tensor) -> bool:
    """A CPU float32 tensor and a built library (in compiled graphs too: see ``_INFERENCE``); never
    with fused_kernels=off."""
    return x.is_cpu and x.dtype == torch.float32 and _built()


def _layout(x: torch.Tensor, gain: torch.Tensor) -> tuple[int, int, int, int]:
    """(rows, dim, rows per member, members): one gain per row block of an ensemble (K, N, dim)."""
    dim = x.shape[-1]
    rows = x.numel() // dim
    members = gain.numel() // dim
    return rows, dim, rows // members, members


# The functions that call the built library, one per C entry point (platform/bench/kernel_floor.py times them).
KERNEL_CALLS = ("_forward", "_backward", "_simnorm_forward", "_decode")


def _pointer(t: torch.Tensor | None) -> int | None:
    return None if t is None else t.data_ptr()


def _forward(x, lbias, keep, gain, bias, y=None, stats=True):
    """y (into ``y`` if given, which may be ``x``); the row means and 1 / std, or Nones without
    ``stats`` (no backward to come)."""
    rows, dim, per_member, _ = _layout(x, gain)
    y = torch.empty_like(x) if y is None else y
    mean, rstd = (x.new_empty(rows), x.new_empty(rows)) if stats else (None, None)
    library().forward(*map(_pointer, (x, lbias, keep, gain, bias, y, mean, rstd)), rows, dim, per_member)
    return y, mean, rstd


def _backward(x, lbias, keep, gain, bias, mean, rstd, y, dy, group=0, params=True):
    """The gradients of x and (with ``params``; else Nones) of lbias, gain and bias: through Mish
    (``group`` 0, ``y`` None: the kernel recomputes dMish/dh from ``bias`` and the rest) or through
    SimNorm (its ``group``, ``y`` its output, ``bias`` None: the gradient does not read it)."""
    dy = dy.contiguous()
    rows, dim, per_member, members = _layout(x, gain)
    threads = torch.get_num_threads()  # each thread sums its rows' parameter gradients apart
    dx = torch.empty_like(x)
    dlbias, dgain, dbias = (torch.empty_like(gain) for _ in range(3)) if params else (None,) * 3
    partials = x.new_empty(threads, 3, members, dim) if params else None
    library().backward(*map(_pointer, (x, lbias, keep, gain, bias, mean, rstd, y, dy, dx, dlbias, dgain, dbias,
                                       partials)), rows, dim, per_member, members, threads, group)
    return dx, dlbias, dgain, dbias


class _LayerNormMish(torch.autograd.Function):
    """Eager autograd: ~3x less per-call overhead than the operators below (~40 against ~130 us)."""

    @staticmethod
    def forward(ctx, x, lbias, gain, bias, keep):
        y, mean, rstd = _forward(x, lbias, keep, gain, bias)
        ctx.save_for_backward(x, lbias, gain, bias, mean, rstd, keep)
        return y

    @staticmethod
    def backward(ctx, dy):
        x, lbias, gain, bias, mean, rstd, keep = ctx.saved_tensors
        params = any(ctx.needs_input_grad[1:4])  # not for detached parameters (the policy objective's Q)
        return *_backward(x, lbias, keep, gain, bias, mean, rstd, None, dy, params=params), None


# The same kernels as torch operators, for torch.compile's graphs: they call them as opaque kernels,
# in place of inductor's own code for these ops.
_DENSE = [torch.Tag.needs_contiguous_strides]  # the kernels read rows by pointer


@torch.library.custom_op("cgthwm::layer_norm_mish", mutates_args=(), tags=_DENSE)
def _layer_norm_mish_op(x: torch.Tensor, lbias: torch.Tensor, gain: torch.Tensor, bias: torch.Tensor,
                        keep: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """y, the row means and 1 / std."""
    return _forward(x, lbias, keep, gain, bias)


def _output_and_row_stats(x, *_):
    """The fake (shape-only) result of both forward operators with a gradient."""
    rows = x.numel() // x.shape[-1]
    return torch.empty_like(x), x.new_empty(rows), x.new_empty(rows)


_layer_norm_mish_op.register_fake(_output_and_row_stats)


@torch.library.custom_op("cgthwm::layer_norm_backward", mutates_args=(), tags=_DENSE)
def _layer_norm_backward_op(x: torch.Tensor, lbias: torch.Tensor, keep: torch.Tensor | None, gain: torch.Tensor,
                            bias: torch.Tensor | None, mean: torch.Tensor, rstd: torch.Tensor, y: torch.Tensor | None,
                            dy: torch.Tensor, group: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor,
                                                                    torch.Tensor]:
    """Both layers' backward: through Mish (``group`` 0) or through SimNorm (see ``_backward``)."""
    return _backward(x, lbias, keep, gain, bias, mean, rstd, y, dy, group)


@_layer_norm_backward_op.register_fake
def _(x, lbias, keep, gain, bias, mean, rstd, y, dy, group):
    return torch.empty_like(x), torch.empty_like(gain), torch.empty_like(gain), torch.empty_like(gain)


def _save_for_op_backward(ctx, inputs, output):
    x, lbias, gain, bias, keep = inputs
    _, mean, rstd = output
    ctx.save_for_backward(x, lbias, gain, bias, mean, rstd, keep)


def _op_backward(ctx, dy, *_):
    x, lbias, gain, bias, mean, rstd, keep = ctx.saved_tensors
    return *_layer_norm_backward_op(x, lbias, keep, gain, bias, mean, rstd, None, dy, 0), None


_layer_norm_mish_op.register_autograd(_op_backward, setup_context=_save_for_op_backward)


@torch.library.custom_op("cgthwm::layer_norm_simnorm", mutates_args=(), tags=_DENSE)
def _layer_norm_simnorm_op(x: torch.Tensor, lbias: torch.Tensor, gain: torch.Tensor, bias: torch.Tensor,
                           group: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """y, the row means and 1 / std."""
    return _simnorm_with_stats(x, lbias, gain, bias, group)


_layer_norm_simnorm_op.register_fake(_output_and_row_stats)


def _save_for_simnorm_backward(ctx, inputs, output):
    x, lbias, gain, _, ctx.group = inputs
    y, mean, rstd = output
    ctx.save_for_backward(x, lbias, gain, mean, rstd, y)


def _simnorm_op_backward(ctx, dy, *_):
    x, lbias, gain, mean, rstd, y = ctx.saved_tensors
    return *_layer_norm_backward_op(x, lbias, None, gain, None, mean, rstd, y, dy, ctx.group), None


_layer_norm_simnorm_op.register_autograd(_simnorm_op_backward, setup_context=_save_for_simnorm_backward)


def linear_bias_layer_norm_mish(x: torch.Tensor, lbias: torch.Tensor, gain: torch.Tensor, bias: torch.Tensor,
                                keep: torch.Tensor | None = None, in_place: bool = False) -> torch.Tensor:
    """Mish(LayerNorm((x + lbias) keep) gain + bias) over the last dim, ``x`` a matrix product
    without its bias ``lbias``, ``keep`` (like ``x``) dropout's multiplier or None; ``lbias``,
    ``gain`` and ``bias`` are (dim) vectors, or (K, 1, dim) for an ensemble's (K, N, dim). Needs
    ``usable(x)``. Without a gradient to take (planning) it writes no row statistics for a backward,
    and outside torch.compile it records nothing for autograd and ``in_place`` writes the result
    over ``x`` (whose rows are then still in cache)."""
    x, lbias, gain, bias = x.contiguous(), lbias.contiguous(), gain.contiguous(), bias.contiguous()
    keep = None if keep is None else keep.contiguous()
    grad = torch.is_grad_enabled() and any(t.requires_grad for t in (x, lbias, gain, bias))
    if torch.compiler.is_compiling():
        if grad:
            return _layer_norm_mish_op(x, lbias, gain, bias, keep)[0]
        return torch.ops.cgthwm.layer_norm_mish_inference(x, lbias, gain, bias, keep)
    if grad:
        return _LayerNormMish.apply(x, lbias, gain, bias, keep)
    return _forward(x, lbias, keep, gain, bias, x if in_place else None, stats=False)[0]


class _LayerNormSimNorm(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, lbias, gain, bias, group):
        y, mean, rstd = _simnorm_with_stats(x, lbias, gain, bias, group)
        ctx.group = group
        ctx.save_for_backward(x, lbias, gain, mean, rstd, y)
        return y

    @staticmethod
    def backward(ctx, dy):
        x, lbias, gain, mean, rstd, y = ctx.saved_tensors
        params = any(ctx.needs_input_grad[1:4])
        return *_backward(x, lbias, None, gain, None, mean, rstd, y, dy, ctx.group, params), None


def _simnorm_with_stats(x, lbias, gain, bias, group):
    """y into a fresh buffer (x stays: the backward reads it), the row means and 1 / std."""
    rows = x.numel() // x.shape[-1]
    y, mean, rstd = torch.empty_like(x), x.new_empty(rows), x.new_empty(rows)
    return _simnorm_forward(x, lbias, gain, bias, group, y, mean, rstd), mean, rstd


def _simnorm_forward(x, lbias, gain, bias, group, y, mean=None, rstd=None):
    dim = x.shape[-1]
    library().layer_norm_simnorm(*map(_pointer, (x, lbias, gain, bias, y, mean, rstd)), x.numel() // dim, dim, group)
    return y


def linear_bias_layer_norm_simnorm(x: torch.Tensor, lbias: torch.Tensor, gain: torch.Tensor, bias: torch.Tensor,
                                   group: int) -> torch.Tensor:
    """SimNorm(LayerNorm(x + lbias) gain + bias) over the last dim, a softmax over each ``group``
    units, ``x`` a matrix product without its bias (the caller's own temporary, written over where
    no gradient is taken: planning, TD targets). One network; needs ``usable(x)``."""
    x, lbias, gain, bias = x.contiguous(), lbias.contiguous(), gain.contiguous(), bias.contiguous()
    grad = torch.is_grad_enabled() and any(t.requires_grad for t in (x, lbias, gain, bias))
    if torch.compiler.is_compiling():
        if grad:
            return _layer_norm_simnorm_op(x, lbias, gain, bias, group)[0]
        return torch.ops.cgthwm.layer_norm_simnorm_inference(x, lbias, gain, bias, group)
    if grad:
        return _LayerNormSimNorm.apply(x, lbias, gain, bias, group)
    return _simnorm_forward(x, lbias, gain, bias, group, x)


def _decode(logits, vmin, step):
    out = logits.new_empty(*logits.shape[:-1], 1)
    library().two_hot_decode(logits.data_ptr(), out.data_ptr(), out.numel(), logits.shape[-1], vmin, step)
    return out


def two_hot_decode(logits: torch.Tensor, vmin: float, step: float) -> torch.Tensor:
    """(..., bins) logits -> (..., 1): symexp of the softmax-weighted bin, bin_j = vmin + j step.
    No gradient (planning, TD targets); needs ``usable(logits)``."""
    logits = logits.contiguous()
    if torch.compiler.is_compiling():
        return torch.ops.cgthwm.two_hot_decode_inference(logits, vmin, step)
    return _decode(logits, vmin, step)


# Where no gradient is taken (planning, TD targets), compiled graphs call the kernels through plain
# operators: a custom_op's Python layers cost ~36 us a call, these ~6, and a plan makes ~100 calls.
# With them a compiled plan takes what an eager one does; with inductor's own code for these ops it
# took 1.07x (model size 5, on the 2-core AVX-512 Xeon), and compiling took 3-6x longer.
_INFERENCE = torch.library.Library("cgthwm", "FRAGMENT")
_INFERENCE.define("layer_norm_mish_inference(Tensor x, Tensor lbias, Tensor gain, Tensor bias, Tensor? keep) -> Tensor",
                  tags=_DENSE)
_INFERENCE.define("layer_norm_simnorm_inference(Tensor x, Tensor lbias, Tensor gain, Tensor bias, int group) -> Tensor",
                  tags=_DENSE)
_INFERENCE.define("two_hot_decode_inference(Tensor logits, float vmin, float step) -> Tensor", tags=_DENSE)
_INFERENCE.impl("layer_norm_mish_inference",
                lambda x, lbias, gain, bias, keep: _forward(x, lbias, keep, gain, bias, stats=False)[0], "CPU")
_INFERENCE.impl("layer_norm_simnorm_inference",
                lambda x, lbias, gain, bias, group: _simnorm_forward(x, lbias, gain, bias, group, torch.empty_like(x)),
                "CPU")
_INFERENCE.impl("two_hot_decode_inference", _decode, "CPU")
for _name in ("layer_norm_mish_inference", "layer_norm_simnorm_inference"):
    torch.library.register_fake(f"cgthwm::{_name}", lambda x, *_: torch.empty_like(x))
torch.library.register_fake("cgthwm::two_hot_decode_inference",
                            lambda logits, vmin, step: logits.new_empty(*logits.shape[:-1], 1))
