"""Shared helpers of the benchmark scripts."""

import time

import numpy as np


def median_time(fn, repeat: int):
    """Median wall-clock seconds of ``repeat`` calls of fn(), and the last call's result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out
