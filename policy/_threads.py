"""BLAS/OpenMP thread pinning for policy computations.

On a loaded 2-core machine multi-threaded OpenBLAS on these small matrices was measured to be
catastrophically slower (a GMM fit 2.06 s instead of 0.055 s, docs/decisions.md §2), so every
public entry point that does heavy linear algebra runs inside :func:`single_blas_thread`.

``threadpool_limits(1)`` rescans the loaded libraries on every call (~1.3 ms here, a tenth of a
policy update), so one :class:`threadpoolctl.ThreadpoolController` is built on first use and
reused.  It covers the BLAS/OpenMP libraries loaded at that time (numpy's and scipy's OpenBLAS
and scikit-learn's OpenMP are all loaded by ``import policy``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache

from threadpoolctl import ThreadpoolController


@cache
def _controller() -> ThreadpoolController:
    return ThreadpoolController()


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """Limit BLAS and OpenMP thread pools to one thread for the duration of the block."""
    with _controller().limit(limits=1):
        yield
