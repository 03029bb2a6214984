"""The incremental composer computes compose_target's phi_k, at a cost independent of events."""

from __future__ import annotations

import time

import numpy as np
import pytest

from agents.basis import CosineBasis
from agents.composition import TargetComposer
from agents.roles import DEFAULT_ROLES, EventSpec, RegionSpec, compose_target
from protocol import limits

BASIS = CosineBasis(10, (1.0, 0.6))


def _random_event(rng: np.random.Generator, index: int) -> EventSpec:
    sd = np.exp(rng.uniform(np.log(limits.MIN_SD), np.log(limits.MAX_SD), size=2))
    return EventSpec(
        id=f"e{index:05d}",
        kind=str(rng.choice(["ee", "dd"])),  # type: ignore[arg-type]
        position=(float(rng.uniform(0, 1.0)), float(rng.uniform(0, 0.6))),
        sigma=(float(sd[0] ** 2), float(sd[1] ** 2)),
        weight=float(np.exp(rng.uniform(np.log(limits.MIN_WEIGHT), np.log(limits.MAX_WEIGHT)))),
    )


def _region(seed: int, weight: float) -> RegionSpec:
    return RegionSpec(points=((0.2, 0.3), (0.5, 0.1)), seed=seed, weight=weight)


def _assert_close(actual: np.ndarray, expected: np.ndarray) -> None:
    scale = max(1.0, float(np.max(np.abs(expected))))
    assert np.all(np.isfinite(actual))
    np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("role_name", sorted(DEFAULT_ROLES))
def test_composer_equals_compose_target_through_adds_updates_and_clears(role_name: str) -> None:
    role = DEFAULT_ROLES[role_name]
    rng = np.random.default_rng(12)
    composer = TargetComposer(BASIS, role)
    active: dict[str, EventSpec] = {}
    regions: dict[str, list[RegionSpec]] = {}
    _assert_close(composer.coefficients(), compose_target(role, []).coefficients(BASIS))
    for step in range(240):
        roll = rng.uniform()
        if roll < 0.55 or not active:
            spec = _random_event(rng, step)
            active[spec.id] = spec
            composer.set_event(spec.id, spec)
        elif roll < 0.7:
            victim = str(rng.choice(sorted(active)))
            updated = _random_event(rng, step)
            spec = EventSpec(victim, updated.kind, updated.position, updated.sigma, updated.weight)
            active[victim] = spec
            composer.set_event(victim, spec)
        elif roll < 0.92:
            victim = str(rng.choice(sorted(active)))  # the operator clears it
            del active[victim]
            composer.set_event(victim, None)
        else:
            owner = f"op{int(rng.integers(0, 2))}"
            chosen = [] if rng.uniform() < 0.3 else [_region(step, float(rng.uniform(0.1, 3)))]
            regions[owner] = chosen
            composer.set_regions(owner, chosen)
        if step % 12 == 0 or step > 230:
            everything = [r for rs in regions.values() for r in rs]
            expected = compose_target(role, list(active.values()), everything)
            _assert_close(composer.coefficients(), expected.coefficients(BASIS))
    # Clearing every event leaves exactly the composition with none (no rounding left over).
    for event_id in list(active):
        composer.set_event(event_id, None)
    for owner in list(regions):
        composer.set_regions(owner, [])
    assert len(composer) == 0
    np.testing.assert_array_equal(
        composer.coefficients(), compose_target(role, []).coefficients(BASIS)
    )


def test_arrival_order_does_not_change_a_bit() -> None:
    rng = np.random.default_rng(5)
    specs = [_random_event(rng, i) for i in range(60)]
    forward = TargetComposer(BASIS, DEFAULT_ROLES["explorer"])
    backward = TargetComposer(BASIS, DEFAULT_ROLES["explorer"])
    for spec in specs:
        forward.set_event(spec.id, spec)
    for spec in reversed(specs):
        backward.set_event(spec.id, spec)
    for spec in specs[::3]:  # and some come and go again
        backward.set_event(spec.id, None)
        backward.set_event(spec.id, spec)
    np.testing.assert_array_equal(forward.coefficients(), backward.coefficients())


def test_extreme_admitted_terms_compose_finite() -> None:
    composer = TargetComposer(BASIS, DEFAULT_ROLES["explorer"])
    tiny = (limits.MIN_VARIANCE, limits.MIN_VARIANCE)
    huge = (limits.MAX_VARIANCE, limits.MAX_VARIANCE)
    composer.set_event("a", EventSpec("a", "ee", (0.0, 0.0), tiny, limits.MAX_WEIGHT))
    composer.set_event("b", EventSpec("b", "ee", (1.0, 0.6), tiny, limits.MIN_WEIGHT))
    composer.set_event("c", EventSpec("c", "dd", (0.5, 0.3), huge, limits.MAX_WEIGHT))
    composer.set_event("d", EventSpec("d", "dd", (0.5, 0.3), tiny, 1e308))  # beyond any bound
    phik = composer.coefficients()
    assert np.all(np.isfinite(phik))
    composer.set_event("a", None)
    composer.set_event("b", None)  # the fatal clear of #12: still finite
    assert np.all(np.isfinite(composer.coefficients()))


def test_recompose_cost_does_not_grow_with_events() -> None:
    """Behaviour: composing with 3000 events costs about what it costs with 30 (a wide margin
    for a busy machine), where compose_target's cost grows with every event."""
    rng = np.random.default_rng(7)
    composer = TargetComposer(BASIS, DEFAULT_ROLES["explorer"])

    def compose_time() -> float:
        best = float("inf")
        for _ in range(20):
            start = time.perf_counter()
            composer.coefficients()
            best = min(best, time.perf_counter() - start)
        return best

    for i in range(30):
        spec = _random_event(rng, i)
        composer.set_event(spec.id, spec)
    few = compose_time()
    for i in range(3000):
        spec = _random_event(rng, 100 + i)
        composer.set_event(spec.id, spec)
    many = compose_time()
    print(f"compose with 30 events {few * 1e3:.2f} ms, with 3030 events {many * 1e3:.2f} ms")
    assert many < 20 * few + 0.005
