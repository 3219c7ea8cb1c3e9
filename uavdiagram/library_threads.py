"""Thread counts of the libraries the closed loop calls: Mesa's llvmpipe (the CPU
renderer behind RenderEngineVtk), OpenCV (odometry pyramids and warps, video) and the
BLAS under numpy (the odometry's normal equations).

Each of them starts a pool of one thread per core by default. In the closed loop their
calls are short (a 240 x 320 frame, a 6 x 6 system) and interleaved with the
simulator's own single-threaded work, so on the 2-core machine the pools cost more
than they give (spinning and waking workers, contention with the background video
encoder): measured on the first 10 s of the arena's full loop, wall seconds per
simulated second 1.50-1.84 with the defaults against 1.33-1.61 with one thread each
(README, Performance). The rendered images are bit-identical either way.
"""

import logging
import os
from contextlib import contextmanager

import cv2
from threadpoolctl import threadpool_limits

LOG = logging.getLogger(__name__)

#: Mesa's llvmpipe reads this when it creates its first context (the first render).
MESA_THREADS_VARIABLE = "LP_NUM_THREADS"


def limit_renderer_threads(threads: int | None) -> None:
    """Asks llvmpipe to rasterise on ``threads`` worker threads (1: in the calling
    thread; None: Mesa's default). A value already in the environment wins (the user's,
    or the one an earlier run of this process set): Mesa reads it once, when the
    process's first renderer starts, so a later run could not change it anyway."""
    if threads is None:
        return
    if MESA_THREADS_VARIABLE in os.environ:
        LOG.debug("%s=%s left as set", MESA_THREADS_VARIABLE, os.environ[MESA_THREADS_VARIABLE])
        return
    # llvmpipe counts *extra* threads: 0 renders in the calling thread.
    os.environ[MESA_THREADS_VARIABLE] = str(threads - 1)


@contextmanager
def library_threads(threads: int | None):
    """OpenCV and BLAS limited to ``threads`` threads inside the block, restored after
    it (None: leave both as they are)."""
    if threads is None:
        yield
        return
    if threads < 1:
        raise ValueError(f"library_threads must be >= 1 (or null), got {threads}")
    previous = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        with threadpool_limits(limits=threads):
            yield
    finally:
        cv2.setNumThreads(previous)
