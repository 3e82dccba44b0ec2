"""The process-wide thread budget the service runs with."""

from __future__ import annotations

from threadpoolctl import threadpool_limits


def hold_blas_to_one_thread() -> None:
    """Run BLAS (numpy's and scipy's OpenBLAS) on the calling thread only, from now on.

    The service's matrices are small (3 x 3 poses, one feature row against the classifier);
    none gains from a second BLAS thread. OpenBLAS's idle worker spins for about 100 ms after
    each call that woke it, and on 2 cores that took one from the segmentation threads and from
    open3d's integration (fusion 23 ms slower a 36-view capture, measured). The results do not
    change: each of these products is computed by one thread either way (tests: the same bits
    at every thread count). Call it on the main thread, after the pipeline's imports (so that
    every BLAS library is loaded): OpenBLAS applies a limit set on the main thread to every
    thread, one set on another thread to that thread alone (measured with its 0.3 builds that
    numpy and scipy ship).
    """
    threadpool_limits(limits=1, user_api="blas")
