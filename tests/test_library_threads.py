"""The libraries' thread limits of a run (uavdiagram/library_threads.py)."""

import os

import cv2
import pytest
from threadpoolctl import threadpool_info

from uavdiagram.config import load_scenario
from uavdiagram.library_threads import MESA_THREADS_VARIABLE, library_threads, limit_renderer_threads


def _blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_opencv_and_blas_limited_inside_and_restored_after():
    before_cv = cv2.getNumThreads()
    cv2.setNumThreads(3)  # a known count to come back to
    try:
        before_blas = _blas_threads()
        assert before_blas, "numpy's BLAS thread pool not found"
        with library_threads(1):
            assert cv2.getNumThreads() == 1
            assert all(n == 1 for n in _blas_threads())
        assert cv2.getNumThreads() == 3
        assert _blas_threads() == before_blas
    finally:
        cv2.setNumThreads(before_cv)


def test_restored_when_the_block_raises():
    before = cv2.getNumThreads()
    cv2.setNumThreads(3)
    try:
        with pytest.raises(RuntimeError):
            with library_threads(1):
                raise RuntimeError("run failed")
        assert cv2.getNumThreads() == 3
    finally:
        cv2.setNumThreads(before)


def test_none_leaves_the_libraries_alone():
    before = cv2.getNumThreads()
    with library_threads(None):
        assert cv2.getNumThreads() == before


def test_zero_threads_is_an_error():
    with pytest.raises(ValueError, match="library_threads"):
        with library_threads(0):
            pass
    with pytest.raises(ValueError, match="library_threads"):
        load_scenario(None, ("library_threads=0",))


def test_renderer_threads_count_extra_threads_and_respect_the_user(monkeypatch):
    monkeypatch.setenv(MESA_THREADS_VARIABLE, "unset below")  # recorded: restored after the test
    monkeypatch.delenv(MESA_THREADS_VARIABLE)
    limit_renderer_threads(None)
    assert MESA_THREADS_VARIABLE not in os.environ
    limit_renderer_threads(1)  # llvmpipe: 0 extra threads, render in the calling thread
    assert os.environ[MESA_THREADS_VARIABLE] == "0"
    monkeypatch.setenv(MESA_THREADS_VARIABLE, "3")
    limit_renderer_threads(1)
    assert os.environ[MESA_THREADS_VARIABLE] == "3"
