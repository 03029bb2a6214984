"""The daemon's tick schedule: absolute slots origin + n * period, a late tick caught up on
them (once, not in a burst), so a starved loop keeps the rate it can and its phase."""

from __future__ import annotations

from swarmd.loop_schedule import next_slot

PERIOD = 0.1


def test_a_tick_on_time_is_followed_by_the_next_slot() -> None:
    assert next_slot(5.0, PERIOD, 0, 5.03) == (1, False)
    assert next_slot(5.0, PERIOD, 7, 5.0 + 7.9 * PERIOD) == (8, False)


def test_a_late_tick_skips_to_the_latest_slot_due_and_runs_at_once() -> None:
    # The tick of slot 0 ended at 3.5 periods: slots 1 and 2 are skipped, 3 runs now.
    assert next_slot(5.0, PERIOD, 0, 5.0 + 3.5 * PERIOD) == (3, True)
    # Just past the next slot: that slot, late.
    assert next_slot(5.0, PERIOD, 4, 5.0 + 5.01 * PERIOD) == (5, True)


def test_slots_stay_on_the_grid_over_many_late_ticks() -> None:
    """Whatever the work per tick, every slot run is a multiple of the period from the
    origin, and the slots run at most one per tick (no catch-up burst)."""
    origin, slot, now = 100.0, 0, 100.0
    seen = []
    for work in [0.02, 0.25, 0.01, 0.13, 0.05, 0.31, 0.02] * 5:
        start = max(now, origin + slot * PERIOD)
        end = start + work
        new, late = next_slot(origin, PERIOD, slot, end)
        assert new > slot
        assert late == (end > origin + (slot + 1) * PERIOD)
        seen.append(new)
        slot, now = new, end
    # 35 ticks over the time of their slots: the slots run cover the elapsed time.
    assert abs((origin + slot * PERIOD) - now) <= PERIOD
    assert seen == sorted(set(seen))
