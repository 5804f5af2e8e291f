"""How many CPU threads inference uses: torch's, onnxruntime's (which reads torch's when a
session is made) and numpy's BLAS.

These networks and the steps after them work on small tensors, for which more threads
mostly add waiting: on a 2-core machine one thread was faster than two, and numpy's BLAS
left at its default (one thread per core) slowed the steps after the networks whenever
other work shared the cores (docs/results.md, Speed).
"""

from __future__ import annotations

from cass.errors import InputError

__all__ = ["set_threads"]


def set_threads(threads: int) -> None:
    """Use ``threads`` CPU threads in torch, onnxruntime sessions made after this call, and
    numpy's BLAS (OpenBLAS, MKL...; through threadpoolctl)."""
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise InputError(f"threads={threads!r}: expected a positive whole number")
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(threads)
    threadpool_limits(limits=threads, user_api="blas")
