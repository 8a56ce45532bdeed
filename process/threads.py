"""One BLAS thread: the numerical work of `process` is many small matrices.

OpenBLAS starts a thread per core for every call, and on a loaded 2-core machine
its threads wait on each other: measured with 7 other jobs running, an 8205 x 13
SVD (the plane stage's trust-region step) took 0.27 s with OpenBLAS's 2 threads
and 0.014 s with one, a 400 x 400 ``eigh`` 2.5 s against 0.06 s. SIFT, matching and
mapping use their own threads (pycolmap), which this does not touch.
"""

from __future__ import annotations


def limit_blas_threads(threads: int = 1) -> None:
    """Every BLAS library loaded in this process (numpy's and scipy's OpenBLAS) at
    ``threads`` threads from now on."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=threads, user_api="blas")


class Background:
    """``fn(*args, **kwargs)`` in a daemon thread from now on; :meth:`result` waits for it
    and returns its value or raises its exception in the caller's thread.

    For work that releases the GIL (numpy, OpenCV) beside a library call that does too
    (pycolmap's SIFT, matching and mapping). Its caller must wait for it on every way out
    (:meth:`wait` on an error): a thread still inside a C++ extension when the interpreter
    exits aborts the process (measured: pycolmap's SIGABRT with a stack trace).
    ``fn`` can be asked to stop through an event it checks (see its caller)."""

    def __init__(self, fn, *args, name: str = "background", **kwargs) -> None:
        import threading

        self._value = None
        self._error: BaseException | None = None

        def run() -> None:
            try:
                self._value = fn(*args, **kwargs)
            except BaseException as exc:  # noqa: BLE001 - handed to the caller by result()
                self._error = exc

        self._thread = threading.Thread(target=run, name=name, daemon=True)
        self._thread.start()

    def wait(self) -> None:
        """Until it has ended (its value or exception kept for :meth:`result`)."""
        self._thread.join()

    def result(self):
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._value
