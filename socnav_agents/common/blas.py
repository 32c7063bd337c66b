"""One BLAS thread for NumPy's small inference matrix products.

The lookahead's matrices are a few hundred rows wide: one core multiplies them about as fast as
two, and a multithreaded OpenBLAS whose threads spin-wait for a busy core made one SARL
``predict`` take 137 ms instead of 1.5–1.9 ms on a loaded 2-core machine (two processes
predicting next to two busy loops; ``docs/agents.md``). The NumPy inference paths therefore
run inside :func:`one_blas_thread`, which sets the BLAS libraries loaded in the process to one
thread for the duration of the block only.
"""

from __future__ import annotations

from typing import Any

_BLAS: list[Any] | None = None


def _blas_libraries() -> list[Any]:
    """threadpoolctl's controllers of the BLAS libraries loaded now (found once)."""
    global _BLAS
    if _BLAS is None:
        from threadpoolctl import ThreadpoolController

        _BLAS = list(ThreadpoolController().select(user_api="blas").lib_controllers)
    return _BLAS


class one_blas_thread:  # noqa: N801  (used like a function: ``with one_blas_thread():``)
    """Context manager: BLAS (OpenBLAS, MKL, …) limited to one thread inside the block.

    Calls the libraries' own thread setters directly (about 2 µs per block, a quarter of
    ``threadpoolctl.threadpool_limits``), and only where a library uses more than one thread.
    """

    __slots__ = ("_restore",)

    def __enter__(self) -> one_blas_thread:
        self._restore = []
        for lib in _blas_libraries():
            threads = lib.get_num_threads()
            if threads != 1:
                lib.set_num_threads(1)
                self._restore.append((lib, threads))
        return self

    def __exit__(self, *exc: object) -> None:
        for lib, threads in self._restore:
            lib.set_num_threads(threads)


def rescan_blas_libraries() -> None:
    """Forget the BLAS libraries found so far: the next :func:`one_blas_thread` block looks
    again. For code that loads another BLAS into the process (numba's first compiled call
    loads SciPy's OpenBLAS), so that it runs with one thread too."""
    global _BLAS
    _BLAS = None
