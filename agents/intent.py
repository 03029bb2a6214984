"""An agent's intended path as it is shared: extended from its plan, quantized for the wire.

The plan a controller returns covers its horizon only (a few ticks). Peers need the path up
to the next message and a little beyond (a lost message), so the plan is continued along its
last step, mirrored at the walls, to `count` points. On the wire each coordinate is an
integer 0..65535 over its side of the workspace (`protocol.models.CkUpdate.plan`).
"""

from __future__ import annotations

import functools

import numpy as np

from agents.basis import FloatArray
from agents.walls import fold

__all__ = ["QUANT_MAX", "dequantize_path", "intended_path", "quantize_path"]

QUANT_MAX = 65535


def intended_path(
    position: FloatArray, plan: FloatArray, count: int, lengths: tuple[float, float]
) -> FloatArray:
    """Points (count, 2), one per tick: `position` (2,), the plan's positions (H, 2), then
    the last planned step repeated, reflected into [0, L1] x [0, L2].

    Raises ValueError for a count < 1 or a plan that is not (H, 2).
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count!r}")
    planned = np.asarray(plan, dtype=np.float64).reshape(-1, 2)
    points = np.vstack([np.asarray(position, dtype=np.float64).reshape(1, 2), planned])
    if points.shape[0] >= count:
        return points[:count].copy()
    step = points[-1] - points[-2] if points.shape[0] >= 2 else np.zeros(2)
    extra = count - points.shape[0]
    ahead = points[-1] + np.arange(1, extra + 1)[:, None] * step
    folded, _ = fold(ahead, np.asarray(lengths))
    return np.vstack([points, folded])


def quantize_path(points: FloatArray, lengths: tuple[float, float]) -> tuple[int, ...]:
    """(L, 2) points inside the workspace -> x0, y0, x1, y1, ... in 0..65535 (clipped)."""
    scaled = np.asarray(points, dtype=np.float64) / np.asarray(lengths) * QUANT_MAX
    codes = np.clip(np.rint(scaled), 0, QUANT_MAX).astype(np.int64)
    return tuple(int(v) for v in codes.reshape(-1))


def dequantize_path(codes: tuple[int, ...], lengths: tuple[float, float]) -> FloatArray:
    """x0, y0, ... in 0..65535 -> (L, 2) points; within L / 131070 of what was quantized."""
    array = np.asarray(codes, dtype=np.float64).reshape(-1, 2)
    points: FloatArray = array / QUANT_MAX * _lengths_array(lengths)
    return points


@functools.lru_cache(maxsize=8)
def _lengths_array(lengths: tuple[float, float]) -> FloatArray:
    """`np.asarray(lengths)`, read-only, made once per workspace (a c_k dequantizes its plan)."""
    array = np.asarray(lengths, dtype=np.float64)
    array.flags.writeable = False
    return array
