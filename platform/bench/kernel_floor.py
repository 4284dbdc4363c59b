"""What the fused C kernels alone cost in a piece of work: every kernel call is run a second time at
once, on its own inputs while they are still in cache, and those second runs are timed and summed
(``hot``); or the calls themselves are timed, where they run.

``kernel_seconds(fn)`` calls ``fn`` once that way (its results are those of a plain call: a kernel
that writes over its input is repeated on a copy taken before it) and returns the sum. Beside
``matmul_floor``'s products this bounds ours / floor from below: (products + kernels) / products is
what a plan or an update would take if every other operator and all of Python cost nothing.
"""
from __future__ import annotations

import time

from agents.common import fused


def kernel_seconds(fn, hot: bool = True) -> float:
    """The C kernels' time in one call of ``fn``, each kernel call timed when repeated hot, or (not
    ``hot``) as it runs."""
    total = 0.0
    originals = {name: getattr(fused, name) for name in fused.KERNEL_CALLS}

    def timing(call):
        def wrapper(*args, **kwargs):
            nonlocal total
            if not hot:
                start = time.perf_counter()
                out = call(*args, **kwargs)
                total += time.perf_counter() - start
                return out
            first = args[0]
            if any(value is first for value in (*args[1:], *kwargs.values())):  # it writes over its input:
                copy = first.clone()  # the repeat runs on what the first call read
                args_again = [copy if value is first else value for value in args]
                kwargs_again = {key: copy if value is first else value for key, value in kwargs.items()}
            else:
                args_again, kwargs_again = args, kwargs
            out = call(*args, **kwargs)
            start = time.perf_counter()
            call(*args_again, **kwargs_again)
            total += time.perf_counter() - start
            return out
        return wrapper

    try:
        for name, call in originals.items():
            setattr(fused, name, timing(call))
        fn()
    finally:
        for name, call in originals.items():
            setattr(fused, name, call)
    return total
