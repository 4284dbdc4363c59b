"""The arithmetic floor of a piece of work: the time of its matrix products alone.

``record(fn)`` runs ``fn`` once under a dispatch mode that notes every matrix product the CPU is
asked for (mm, addmm, bmm, baddbmm, forward and backward alike, and linear, which inference mode
does not decompose first), with its operand shapes;
``replayer(products)`` gives a callable that runs just those products on random operands of the
same shapes (made once), back to back, in the same process and thread settings, to be timed.
What a plan or an update costs beyond that is everything else: elementwise work, reductions,
sampling, copies and Python. ``product_seconds(fn)`` times the same products where they run, inside
one call of ``fn``: their operands' real layouts and caches, against the replay's fresh ones.
"""
from __future__ import annotations

import time

import torch
from torch.utils._python_dispatch import TorchDispatchMode

MATMULS = {torch.ops.aten.mm.default: "mm", torch.ops.aten.addmm.default: "addmm",
           torch.ops.aten.bmm.default: "bmm", torch.ops.aten.baddbmm.default: "baddbmm"}


class _Products(TorchDispatchMode):
    """Notes each matrix product dispatched under it, with its operand shapes and its time."""

    def __init__(self):
        super().__init__()
        self.products: list[tuple[str, tuple]] = []
        self.seconds = 0.0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func is torch.ops.aten.linear.default:  # inference mode dispatches linear before it decomposes
            x, weight, bias = (*args, None)[:3]
            operands = (tuple(x.reshape(-1, x.shape[-1]).shape), tuple(weight.t().shape))
            self.products.append(("mm", operands) if bias is None else ("addmm", (tuple(bias.shape), *operands)))
        elif func in MATMULS:
            self.products.append((MATMULS[func], tuple(tuple(a.shape) for a in args if isinstance(a, torch.Tensor))))
        else:
            return func(*args, **(kwargs or {}))
        start = time.perf_counter()  # the CPU's products are synchronous
        out = func(*args, **(kwargs or {}))
        self.seconds += time.perf_counter() - start
        return out


def record(fn) -> list[tuple[str, tuple]]:
    """The matrix products (kind, operand shapes) that one call of ``fn`` performs."""
    with _Products() as products:
        fn()
    return products.products


def product_seconds(fn) -> float:
    """The time of the matrix products of one call of ``fn``, each timed where it runs (CPU)."""
    with _Products() as products:
        fn()
    return products.seconds


def flops(products) -> float:
    """Multiply-adds x 2 of the products."""
    total = 0.0
    for kind, shapes in products:
        a, b = shapes[-2], shapes[-1]  # (.., n, k) @ (.., k, m)
        batch = a[0] if kind in ("bmm", "baddbmm") else 1
        total += 2.0 * batch * a[-2] * a[-1] * b[-1]
    return total


def replayer(products):
    """A callable that runs exactly ``products`` on random operands (made once, here), warmed up."""
    ops = {"mm": torch.mm, "addmm": torch.addmm, "bmm": torch.bmm, "baddbmm": torch.baddbmm}
    calls = [(ops[kind], [torch.randn(s) for s in shapes]) for kind, shapes in products]

    def replay():
        for op, operands in calls:
            op(*operands)

    replay()  # warm caches and the allocator
    return replay
