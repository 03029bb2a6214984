"""numpy's default (linear) percentile of a small window, to the bit, without numpy's
quantile machinery.

`np.percentile` goes through `np.unique`, which imports `numpy.ma` on its first call: 1.3 MB
of RSS and a 60 ms stall in the daemon's loop the first time it reports its jitter
(notes/h-mem-round4.md). The window is at most a few hundred floats, sorted in C by
`sorted`; the interpolation is numpy's `_lerp`, the same operations in the same order.
"""

from __future__ import annotations

import math
from collections.abc import Iterable


def percentile(values: Iterable[float], q: float) -> float:
    """The `q`-th percentile (0..100) of `values`, as ``float(np.percentile(values, q))``.

    Raises:
        ValueError: `values` is empty, `q` is outside [0, 100], or a value is NaN.
    """
    data = sorted(values)
    if not data:
        raise ValueError("percentile of no values")
    if not 0.0 <= q <= 100.0:
        raise ValueError(f"q must be in [0, 100], got {q}")
    if any(math.isnan(v) for v in data):
        raise ValueError("percentile of values with NaN")
    virtual = (len(data) - 1) * (q / 100.0)
    if virtual >= len(data) - 1:
        return float(data[-1])
    below_index = math.floor(virtual)
    below, above = data[below_index], data[below_index + 1]
    gamma = virtual - below_index
    diff = above - below
    if gamma >= 0.5:
        return float(above - diff * (1.0 - gamma))
    return float(below + diff * gamma)
