"""The running sum of peers' statistics and the shared intended path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.basis import CosineBasis
from agents.intent import dequantize_path, intended_path, quantize_path
from agents.stats import TimeAverage, combine
from agents.swarm_sum import SwarmSum

BASIS = CosineBasis(6)
DT = 0.1


def _walk(seed: int, ticks: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 0.05, size=(ticks, 2))
    return np.clip(0.5 + np.cumsum(steps, axis=0), 0.0, 1.0)


@pytest.mark.parametrize("memory", [None, 5.0])
def test_running_sum_equals_batch_combine_without_plans(memory: float | None) -> None:
    # Peers report at different ticks; the sum (decayed since receipt) plus the own part
    # must equal combining what each peer last reported, decayed alike.
    total = SwarmSum(BASIS, DT, memory)
    paths = {name: _walk(seed, 40) for seed, name in enumerate(("b", "c", "d"))}
    stats = {name: TimeAverage(BASIS, memory) for name in paths}
    offsets = {"b": 0, "c": 1, "d": 3}
    last: dict[str, tuple[np.ndarray, float, int]] = {}
    decay = 1.0 if memory is None else math.exp(-DT / memory)
    for tick in range(40):
        total.advance(tick)
        for name, path in paths.items():
            stat = stats[name]
            if tick == 0:
                stat.start(path[0])
            else:
                stat.add(path[tick], DT)
            if (tick + offsets[name]) % 4 == 0:
                total.receive(name, stat.coefficients(), stat.weight)
                last[name] = (stat.coefficients(), stat.weight, tick)
        if tick == 25:
            total.drop("c")
            last.pop("c", None)
        parts = [(c, w * decay ** (tick - at)) for c, w, at in last.values()]
        if parts and sum(w for _, w in parts) > 0:
            expected, weight = combine(parts)
            assert total.weight == pytest.approx(weight, rel=1e-9)
            np.testing.assert_allclose(total.integral / total.weight, expected, atol=1e-9)


def test_a_plan_is_credited_tick_by_tick_and_replaced_by_the_truth() -> None:
    total = SwarmSum(BASIS, DT, None)
    plan = np.array([[0.2, 0.2], [0.3, 0.2], [0.4, 0.2], [0.5, 0.2]])
    base = BASIS.values(plan[:1])[0]
    total.advance(0)
    total.receive("b", base, 1.0, plan)
    assert total.weight == pytest.approx(1.0)
    expected = base.copy()
    for tick in range(1, 4):
        total.advance(tick)
        values = BASIS.values(plan[tick - 1 : tick + 1])
        expected += 0.5 * DT * (values[0] + values[1])
        assert total.weight == pytest.approx(1.0 + tick * DT)
        np.testing.assert_allclose(total.integral, expected, atol=1e-12)
    # The next message replaces the prediction, credited or not.
    truth = BASIS.values(np.array([[0.9, 0.9]]))[0]
    total.receive("b", truth, 2.0)
    np.testing.assert_allclose(total.integral, 2.0 * truth, atol=1e-12)
    assert total.weight == pytest.approx(2.0)
    total.advance(10)
    np.testing.assert_allclose(total.integral, 2.0 * truth, atol=1e-12)


def test_dropping_the_last_peer_leaves_an_empty_sum() -> None:
    total = SwarmSum(BASIS, DT, 10.0)
    plan = np.array([[0.1, 0.1], [0.2, 0.1], [0.3, 0.1]])
    total.receive("b", BASIS.values(plan[:1])[0], 3.0, plan)
    total.advance(1)
    total.drop("b")
    total.advance(5)
    assert total.weight == 0.0
    assert not np.any(total.integral)
    assert total.peers == ()


def test_bad_shapes_are_refused() -> None:
    total = SwarmSum(BASIS, DT, None)
    with pytest.raises(ValueError, match="coefficients"):
        total.receive("b", np.zeros((3, 3)), 1.0)
    with pytest.raises(ValueError, match="weight"):
        total.receive("b", np.zeros(BASIS.shape), -1.0)
    with pytest.raises(ValueError, match="plan"):
        total.receive("b", np.zeros(BASIS.shape), 1.0, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        total.receive("b", np.full(BASIS.shape, 3e38), 1e300)
    assert total.finite and total.weight == 0.0


@pytest.mark.parametrize(
    "bad",
    [
        {(0, 0): np.nan},
        {(0, 0): np.inf},
        {(1, 2): -np.inf},
        {(0, 0): np.inf, (3, 3): -np.inf},  # would cancel if a sum could
        {(0, 1): 1.7e308, (0, 2): -1.7e308},  # finite, and so is their sum
    ],
)
def test_a_part_that_is_not_finite_is_refused_and_changes_nothing(
    bad: dict[tuple[int, int], float],
) -> None:
    total = SwarmSum(BASIS, DT, None)
    c = np.full(BASIS.shape, 0.5)
    for index, value in bad.items():
        c[index] = value
    if all(np.isfinite(v) for v in bad.values()):
        total.receive("b", c, 1.0)  # finite values are taken, whatever their size
        assert "b" in total
        return
    with np.errstate(invalid="ignore", over="ignore"):
        with pytest.raises(ValueError, match="finite"):
            total.receive("b", c, 1.0)
        with pytest.raises(ValueError, match="finite"):
            total.receive("b", np.full(BASIS.shape, 1e308), 10.0)  # overflows to inf
    assert "b" not in total and total.finite and total.weight == 0.0


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("scale", [1.0, 1e290, 1e305, 1e308])
def test_a_part_is_its_coefficients_times_weight_without_a_warning(scale: float) -> None:
    # Small and huge alike (the check that skips np.errstate for the common case, and the
    # full one past it): the part is exactly c * weight, or refused, and nothing warns.
    rng = np.random.default_rng(5)
    c = rng.uniform(-1.0, 1.0, BASIS.shape) * scale
    total = SwarmSum(BASIS, DT, None)
    product = c * 10.0 if scale < 1e306 else None  # 1e308 * 10 overflows
    if product is None:
        quiet = np.errstate(invalid="ignore", over="ignore")  # the sum of infinities warns
        with quiet, pytest.raises(ValueError, match="finite"):
            total.receive("b", c, 10.0)
        assert "b" not in total
        return
    total.receive("b", c, 10.0)
    assert np.array_equal(total.integral, product)


def test_the_intended_path_continues_the_plan_inside_the_walls() -> None:
    path = intended_path(np.array([0.9, 0.5]), np.array([[0.95, 0.5], [1.0, 0.5]]), 6, (1.0, 1.0))
    assert path.shape == (6, 2)
    assert np.all((path >= 0.0) & (path <= 1.0))
    # Mirrored at x = 1: the last planned step (+0.05) continues as -0.05 beyond the wall.
    np.testing.assert_allclose(path[3:, 0], [0.95, 0.9, 0.85], atol=1e-12)


def test_the_path_round_trips_through_the_wire_codec_within_its_bound() -> None:
    from protocol import codec
    from protocol.models import CkUpdate

    lengths = (1.0, 0.6)
    rng = np.random.default_rng(3)
    points = rng.uniform((0.0, 0.0), lengths, size=(12, 2))
    message = CkUpdate.model_validate(
        {
            **CkUpdate.from_array("a1", 1, 0.0, 1.0, np.zeros((6, 6))).model_dump(),
            "plan": quantize_path(points, lengths),
            "plan_dt": 0.1,
        }
    )
    decoded = codec.decode(codec.encode(message), CkUpdate)
    back = dequantize_path(decoded.plan, lengths)
    bound = np.asarray(lengths) / (2 * 65535) + 1e-12
    assert np.all(np.abs(back - points) <= bound)


def test_a_plan_out_of_range_is_refused_by_the_model() -> None:
    from pydantic import ValidationError

    from protocol.models import CkUpdate

    fields = CkUpdate.from_array("a1", 1, 0.0, 1.0, np.zeros((2, 2))).model_dump()
    for plan in ((1, 2, 3), (0, 70000), (0, -1), tuple(range(66))):
        with pytest.raises(ValidationError):
            CkUpdate.model_validate({**fields, "plan": plan})


class _RecomputingSum(SwarmSum):
    """The sum as it was before the segments were kept (round 2): `drop` recomputes each
    part's increments from its points and takes them out with `np.tensordot` over a mask;
    `receive` puts them in the ring through `ring[ticks % lookahead]` (round 4), where the
    sum now adds them through slices of the ring."""

    def receive(
        self,
        peer: str,
        coefficients: np.ndarray,
        weight: float,
        plan: np.ndarray | None = None,
    ) -> None:
        from agents.swarm_sum import SumPart

        c = np.asarray(coefficients, dtype=np.float64)
        integral = c * weight
        points = None if plan is None else np.asarray(plan, dtype=np.float64)
        self.drop(peer)
        part = SumPart(integral, float(weight), self._tick)
        self.integral += part.integral
        self.weight += part.weight
        if points is not None and points.shape[0] >= 2:
            part.points = points[: self.lookahead + 1].copy()
            part.segments = ticks, increments = self._segments(part)
            slots = ticks % self.lookahead
            self._ring[slots] += increments
            self._ring_weight[slots] += self.dt
        self._parts[peer] = part

    def drop(self, peer: str) -> None:
        part = self._parts.pop(peer, None)
        if part is None:
            return
        factor = self._factor(part.tick)
        self.integral -= factor * part.integral
        self.weight -= factor * part.weight
        if part.points.shape[0] >= 2:
            ticks, increments = self._segments(part)
            credited = ticks <= self._tick
            if credited.any():
                factors = self.decay ** (self._tick - ticks[credited]).astype(np.float64)
                self.integral -= np.tensordot(factors, increments[credited], axes=1)
                self.weight -= self.dt * float(factors.sum())
            if not credited.all():
                slots = ticks[~credited] % self.lookahead
                self._ring[slots] -= increments[~credited]
                self._ring_weight[slots] -= self.dt
        if not self._parts:
            self.integral.fill(0.0)
            self.weight = 0.0
            self._ring.fill(0.0)
            self._ring_weight.fill(0.0)


@pytest.mark.parametrize("memory", [None, 5.0])
def test_kept_segments_give_the_same_bits_as_recomputing_them(memory: float | None) -> None:
    # Coverage figures (#14) rest on the sum: keeping each part's increments (and a part
    # restored from a snapshot, which has none kept) must not change a single bit.
    basis = CosineBasis(10, (1.0, 0.6667))
    rng = np.random.default_rng(7)
    kept, old = SwarmSum(basis, DT, memory, 30), _RecomputingSum(basis, DT, memory, 30)
    names = [f"p{i}" for i in range(6)]
    for tick in range(300):
        kept.advance(tick)
        old.advance(tick)
        for name in names:
            if rng.random() < 0.3:
                c = rng.normal(size=basis.shape)
                weight = float(rng.uniform(0.0, 20.0))
                length = int(rng.integers(0, 40))
                plan = rng.uniform(0.0, 0.66, (length, 2)) if length else None
                kept.receive(name, c, weight, plan)
                old.receive(name, c, weight, plan)
        if tick % 17 == 0:
            gone = names[int(rng.integers(len(names)))]
            kept.drop(gone)
            old.drop(gone)
        if tick % 23 == 0:
            for part in kept._parts.values():
                part.segments = None  # as a part restored from a snapshot
        assert kept.weight == old.weight
        assert np.array_equal(kept.integral, old.integral)
        assert np.array_equal(kept._ring, old._ring)
        assert np.array_equal(kept._ring_weight, old._ring_weight)
        increments, seconds = kept.ahead(5)
        expected, expected_seconds = old.ahead(5)
        assert np.array_equal(increments, expected) and seconds == expected_seconds
