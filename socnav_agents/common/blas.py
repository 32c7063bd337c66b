"""One BLAS thread for NumPy's small inference matrix products.

The lookahead's matrices are a few hundred rows wide: one core multiplies them about as fast as
two, and a multithreaded OpenBLAS whose threads spin-wait for a busy core made one SARL
``predict`` take 137 ms instead of 1.5–1.9 ms on a loaded 2-core machine (two processes
predicting next to two busy loops; ``docs/agents.md``). The NumPy inference paths therefore
run inside :func:`one_blas_thread`, which limits the BLAS libraries loaded in the process for
the duration of the block only.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

_CONTROLLER = None


def one_blas_thread() -> AbstractContextManager:
    """Context manager: BLAS (OpenBLAS, MKL, …) limited to one thread inside the block."""
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()  # scans the loaded libraries once
    return _CONTROLLER.limit(limits=1, user_api="blas")
