"""The core's incremental phi equals the full composition of its books (events, clears,
commands), so the robots fly what figures, replay and the console compute."""

from __future__ import annotations

import numpy as np
from core_inputs import command, event, put_command, put_event, settings, tick

from swarmd.books import target_from_books
from swarmd.core import AgentCore


def _full_phik(core: AgentCore) -> np.ndarray:
    target = target_from_books(core.settings.role, core.events.all(), core.commands.latest())
    return target.coefficients(core.basis)


def test_core_phi_follows_books_through_adds_clears_and_commands() -> None:
    core = AgentCore(settings())
    rng = np.random.default_rng(3)
    now = 0.0
    revisions: dict[str, int] = {}
    for step in range(120):
        now += 0.05
        roll = rng.uniform()
        if roll < 0.6 or not revisions:
            event_id = f"ev{step}"
            kind = "ee" if rng.uniform() < 0.5 else "dd"
            position = (float(rng.uniform(0.05, 0.95)), float(rng.uniform(0.05, 0.95)))
            revisions[event_id] = 0
            core.feed(put_event(event(event_id, 0, kind, "active", position), now))
        elif roll < 0.9:
            event_id = str(rng.choice(sorted(revisions)))
            old = core.events.get(event_id)
            assert old is not None
            revisions[event_id] += 1
            cleared = event(event_id, revisions[event_id], old.kind, "cleared", old.position)
            core.feed(put_event(cleared, now))
        else:
            action = "set" if rng.uniform() < 0.6 else "clear"
            core.feed(put_command(command(step, action=action), now))
        core.feed(tick(now))
        scale = max(1.0, float(np.max(np.abs(core.phik))))
        np.testing.assert_allclose(core.phik, _full_phik(core), rtol=0, atol=1e-12 * scale)
    assert len(core.events) > 40
