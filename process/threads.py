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
