"""The stall count: the longest recent span a robot stayed near where the span began."""

from __future__ import annotations

import pytest

from agents.stall_clock import StallClock


def test_creeping_within_the_radius_of_the_span_start_keeps_counting() -> None:
    clock = StallClock(radius=0.25)
    # 0.2 m from the start in 0.1 m steps: every position within 0.25 m of the first.
    counts = [clock.update((0.1 * min(k, 2), 0.0), 0.5 * k) for k in range(8)]
    assert counts == pytest.approx([0.5 * k for k in range(8)])
    # 0.3 m from the start: the span now begins at the first position within 0.25 m.
    assert clock.update((0.3, 0.0), 4.0) == pytest.approx(3.5)
    assert clock.update((1.0, 0.0), 4.5) == 0.0  # driven off


def test_the_count_tops_out_at_the_memory_and_restarts_when_time_goes_back() -> None:
    clock = StallClock(radius=0.25, memory=2.0)
    counts = [clock.update((0.0, 0.0), 0.1 * k) for k in range(50)]
    assert max(counts) == pytest.approx(2.0)
    assert clock.update((0.0, 0.0), 1.0) == 0.0


@pytest.mark.parametrize("radius, memory", [(0.0, 1.0), (float("nan"), 1.0), (0.25, -1.0)])
def test_a_radius_or_memory_that_is_not_positive_is_refused(radius: float, memory: float) -> None:
    with pytest.raises(ValueError, match="stall"):
        StallClock(radius, memory)
