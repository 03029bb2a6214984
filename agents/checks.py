"""Checks of a control step's inputs: each raises ValueError naming what was wrong."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from agents.basis import CosineBasis, FloatArray

__all__ = [
    "Inputs",
    "check_count",
    "check_inputs",
    "check_nonnegative",
    "check_positive",
    "finite_array",
]


def check_positive(name: str, value: object) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}") from None
    if not (math.isfinite(number) and number > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return number


def check_nonnegative(name: str, value: object) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}") from None
    if not (math.isfinite(number) and number >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return number


def check_count(name: str, value: object, minimum: int) -> int:
    # Config tables hand numbers over as floats; an integral float is an honest integer.
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    integral = isinstance(value, int | np.integer) or (
        isinstance(value, float | np.floating) and math.isfinite(value) and value == int(value)
    )
    if not integral:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    number = int(value)  # type: ignore[call-overload]
    if number < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return number


def finite_array(name: str, value: object, shape: tuple[int, ...]) -> FloatArray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    # One reduction instead of an isfinite pass: NaN and inf both survive a sum.
    if not math.isfinite(float(array.sum())) and not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got NaN or inf")
    return array


_F64 = np.dtype(np.float64)
_sum = np.add.reduce


class Inputs(NamedTuple):
    """One tick's checked inputs (a tuple: cheaper to build every tick than a dataclass)."""

    state: FloatArray
    own: FloatArray
    own_weight: float
    swarm: FloatArray
    weight: float
    agents: int
    phik: FloatArray


def check_inputs(
    basis: CosineBasis,
    n: int,
    state: object,
    own_ck: object,
    own_weight: object,
    swarm_ck: object,
    swarm_weight: object,
    agents: object,
    phik: object,
) -> Inputs:
    shape = basis.shape
    # The common case, checked in one pass: float64 arrays of the right shapes whose sums
    # are finite (NaN and inf both survive a sum). Anything else takes the naming checks.
    if (
        type(state) is np.ndarray
        and type(own_ck) is np.ndarray
        and type(swarm_ck) is np.ndarray
        and type(phik) is np.ndarray
        and state.dtype == _F64
        and own_ck.dtype == _F64
        and swarm_ck.dtype == _F64
        and phik.dtype == _F64
        and state.shape == (n,)
        and own_ck.shape == shape
        and swarm_ck.shape == shape
        and phik.shape == shape
        and type(own_weight) is float
        and type(swarm_weight) is float
        and type(agents) is int
        and 0.0 <= own_weight < math.inf
        and 0.0 <= swarm_weight < math.inf
        and agents >= 1
        and math.isfinite(
            _sum(state, None) + _sum(own_ck, None) + _sum(swarm_ck, None) + _sum(phik, None)
        )
    ):
        return Inputs(state, own_ck, own_weight, swarm_ck, swarm_weight, agents, phik)
    x = finite_array("state", state, (n,))
    own = finite_array("own_ck", own_ck, shape)
    own_w = check_nonnegative("own_weight", own_weight)
    swarm = finite_array("swarm_ck", swarm_ck, shape)
    weight = check_nonnegative("swarm_weight", swarm_weight)
    count = check_count("agents", agents, 1)
    target = finite_array("phik", phik, shape)
    return Inputs(x, own, own_w, swarm, weight, count, target)
