"""What a peer shared about its motion, and where the local planner guesses it will be.

A peer's last state (position, velocity, its age) and its intended path (a point every
`path_dt` s): `predict_peer` moves it along the path, and past the path's end on as its
last step went (the path is 1.1 s, often 0.6 s old, against a 2 s horizon: held at its
end, a peer "stopped" there while it drove on, and two rovers met, #16), or with its
velocity held once the path is all past; `braking` from where it is now to a stop. The
`*_all` forms take many peers at once, the same numbers element by element (the planner
calls them every tick). Pure numpy; lengths in any one unit, seconds.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "PeerMotion",
    "along_paths",
    "braking",
    "braking_all",
    "guesses_all",
    "held",
    "held_all",
    "predict_peer",
]


class PeerMotion(NamedTuple):
    """What one peer shared: position (2,), velocity (2,) (unit/s), `age` (s) of that state,
    and optionally its intended path (P, 2), one point every `path_dt` s, its first point
    `path_age` s old. A named tuple, not a dataclass: the core makes one per peer every
    tick, and a frozen dataclass costs 4.5 us to make against 0.5."""

    agent: str
    position: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)
    age: float = 0.0
    path: FloatArray | None = None
    path_dt: float = 0.1
    path_age: float = 0.0


def predict_peer(
    peer: PeerMotion, times: FloatArray, use_path: bool = True, decel: float | None = None
) -> FloatArray:
    """Where the peer will be at `times` (S,) seconds from now: (S, 2).

    Along its intended path (interpolated; past its end extrapolated along its last step)
    while its first point is not all past, else its velocity held from its last state;
    `use_path=False`: from where it is now (its last state moved on by its velocity for the
    state's `age`), braking along its velocity at `decel`
    (unit/s^2) to a stop, or held there with no `decel`. Braking is what every robot can
    fall back on: a robot that keeps clear of where its peers would come to rest keeps a
    way out that needs nobody's plan.
    """
    t = np.asarray(times, dtype=np.float64)
    if not use_path:
        return braking(peer, t, decel)
    path = peer.path
    if path is not None and len(path) >= 2:
        along = (t + peer.path_age) / peer.path_dt
        span = len(path) - 1
        if along[0] <= span:
            index = np.maximum(along, 0.0)
            low = np.minimum(np.floor(index).astype(np.int64), span - 1)
            frac = (index - low)[:, None]
            return np.asarray(path[low] * (1.0 - frac) + path[low + 1] * frac)
    return held(peer, t)


def held(peer: PeerMotion, t: FloatArray) -> FloatArray:
    """The peer's velocity held from its last state: (S, 2) at `t` (S,) s from now."""
    here = np.asarray(peer.position, dtype=np.float64)
    velocity = np.asarray(peer.velocity, dtype=np.float64)
    return np.asarray(here + (t[:, None] + peer.age) * velocity)


def braking(peer: PeerMotion, t: FloatArray, decel: float | None) -> FloatArray:
    """From where the peer is now, braking at `decel` along its velocity (held there with
    no `decel`): (S, 2) at `t` (S,) s from now."""
    here = np.asarray(peer.position, dtype=np.float64)
    velocity = np.asarray(peer.velocity, dtype=np.float64)
    now = here + peer.age * velocity
    speed = float(np.hypot(velocity[0], velocity[1]))
    if decel is None or speed <= 0.0:
        return np.broadcast_to(now, (t.size, 2)).copy()
    stop = speed / decel
    ts = np.minimum(t, stop)
    travelled = speed * ts - 0.5 * decel * ts * ts
    return np.asarray(now[None, :] + travelled[:, None] * (velocity / speed)[None, :])


def held_all(peers: list[PeerMotion], t: FloatArray) -> FloatArray:
    """`held` of every peer: (P, S, 2)."""
    here = np.array([p.position for p in peers], dtype=np.float64)
    velocity = np.array([p.velocity for p in peers], dtype=np.float64)
    ages = np.array([p.age for p in peers], dtype=np.float64)
    return np.asarray(
        here[:, None, :] + (t[None, :, None] + ages[:, None, None]) * velocity[:, None, :]
    )


def along_paths(peers: list[PeerMotion], t: FloatArray, held: FloatArray) -> list[FloatArray]:
    """`predict_peer` (along the path) of every peer, `held` (P, S, 2) their velocities held:
    one (S, 2) each, the same numbers element by element; the paths of one length and step
    at once."""
    out: list[FloatArray] = list(held)
    groups: dict[tuple[int, float], list[int]] = {}
    for index, peer in enumerate(peers):
        if peer.path is not None and len(peer.path) >= 2:
            groups.setdefault((len(peer.path), peer.path_dt), []).append(index)
    for (points, path_dt), members in groups.items():
        paths = np.stack([np.asarray(peers[i].path, dtype=np.float64) for i in members])
        ages = np.array([peers[i].path_age for i in members], dtype=np.float64)
        along = (t[None, :] + ages[:, None]) / path_dt
        span = points - 1
        clipped = np.maximum(along, 0.0)
        low = np.minimum(np.floor(clipped).astype(np.int64), span - 1)
        frac = (clipped - low)[:, :, None]
        rows = np.arange(len(members))[:, None]
        between = paths[rows, low] * (1.0 - frac) + paths[rows, low + 1] * frac
        for row, member in enumerate(members):
            if along[row, 0] <= span:
                out[member] = between[row]
    return out


def braking_all(peers: list[PeerMotion], t: FloatArray, decel: float) -> FloatArray:
    """`braking` of every peer: (P, S, 2), the same numbers element by element."""
    here = np.array([p.position for p in peers], dtype=np.float64)
    velocity = np.array([p.velocity for p in peers], dtype=np.float64)
    ages = np.array([p.age for p in peers], dtype=np.float64)
    now = here + ages[:, None] * velocity
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    moving = speed > 0.0
    safe = np.where(moving, speed, 1.0)
    stop = speed / decel
    ts = np.minimum(t[None, :], stop[:, None])
    travelled = speed[:, None] * ts - 0.5 * decel * ts * ts
    ahead = now[:, None, :] + travelled[:, :, None] * (velocity / safe[:, None])[:, None, :]
    return np.asarray(np.where(moving[:, None, None], ahead, now[:, None, :]))


def guesses_all(peers: list[PeerMotion], t: FloatArray, decel: float) -> FloatArray:
    """`braking_all`, `held_all` and `along_paths` of every peer, the same numbers element
    by element, as (2, 3 P, S): x then y; rows 0..P-1 braking, P..2P-1 the velocity held,
    2P..3P-1 along the path. From one table of the peers' numbers, both axes at once (the
    planner's every tick: fewer and faster numpy calls)."""
    rows = np.array(
        [(*p.position, *p.velocity, p.age, p.path_age) for p in peers], dtype=np.float64
    ).T  # (6, P)
    count, steps = len(peers), len(t)
    here, velocity = rows[0:2, :, None], rows[2:4, :, None]  # (2, P, 1)
    ages, path_ages = rows[4][:, None], rows[5]
    out = np.empty((2, 3 * count, steps))
    speed = np.hypot(rows[2], rows[3])
    moving = speed > 0.0
    safe = np.where(moving, speed, 1.0)[:, None]
    ts = np.minimum(t[None, :], (speed / decel)[:, None])
    travelled = speed[:, None] * ts - 0.5 * decel * ts * ts  # (P, S)
    now = here + ages * velocity
    out[:, :count] = np.where(moving[:, None], now + travelled * (velocity / safe), now)
    held = out[:, count : 2 * count]
    np.add(here, (t[None, :] + ages) * velocity, out=held)
    out[:, 2 * count :] = held
    groups: dict[tuple[int, float], list[int]] = {}
    for index, peer in enumerate(peers):
        if peer.path is not None and len(peer.path) >= 2:
            groups.setdefault((len(peer.path), peer.path_dt), []).append(index)
    for (points, path_dt), members in groups.items():
        everyone = len(members) == count  # the common case: no index arrays needed
        paths = np.array([peers[i].path for i in members], dtype=np.float64)
        paths = paths.transpose(2, 0, 1)  # (2, M, L)
        ages_of = path_ages if everyone else path_ages[members]
        along = (t[None, :] + ages_of[:, None]) / path_dt
        span = points - 1
        clipped = np.maximum(along, 0.0)
        low = np.minimum(np.floor(clipped).astype(np.int64), span - 1)
        frac = clipped - low
        rows_index = np.arange(len(members))[:, None]
        between = paths[:, rows_index, low] * (1.0 - frac) + paths[:, rows_index, low + 1] * frac
        covers = along[:, 0] <= span
        if everyone and bool(covers.all()):
            out[:, 2 * count :] = between
        else:
            out[:, 2 * count + np.asarray(members)[covers]] = between[:, covers]
    return out
