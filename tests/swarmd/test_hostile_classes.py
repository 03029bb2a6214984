"""Hostile inputs against real daemons on real Zenoh (loopback, plain TCP), from outside.

Poison events (a variance of 1e-40, weights of 1e308, times and revisions past their
windows, garbage), the clear of a valid pair at the bounds (once fatal), a hostile queryable
answering every resync with poison, and a restart on what was fetched; impostor c_k under
another agent's id, on the receiver's own key and from 300 new ids, and a fake liveliness
token. Each: daemons alive, the loop ticking, counted rejections, and the stores holding
exactly what a correct swarm holds. `swarmctl bench hostile` prints the same numbers.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.bench.hostile_classes import run_impostor, run_poison
from tools.bench.hostile_fleet import RATE_HZ, HostileFleet

pytestmark = pytest.mark.slow


def test_poison_events_a_fatal_clear_and_a_poisoned_resync_change_nothing(
    tmp_path: Path,
) -> None:
    fleet = HostileFleet(tmp_path / "poison", count=2)
    report = run_poison(fleet, print)
    assert all(report["alive"].values()), report
    assert all(hz >= 0.3 * RATE_HZ for hz in report["tick_hz"].values()), report
    # Every poison input refused and counted, on every daemon (pushed, and again in each
    # resync answer).
    assert all(n >= 8 for n in report["rejected"].values()), report
    assert report["lost"] == {a: 0 for a in fleet.daemons}, report
    assert report["stored_wrongly"] == {a: [] for a in fleet.daemons}, report
    assert all(d.exits and d.exits[-1] == 0 for d in fleet.daemons.values())


def test_impostor_ck_and_a_fake_token_neither_poison_nor_count(tmp_path: Path) -> None:
    fleet = HostileFleet(tmp_path / "impostor", count=2)
    report = run_impostor(fleet, print)
    assert all(report["alive"].values()), report
    assert all(hz >= 0.3 * RATE_HZ for hz in report["tick_hz"].values()), report
    assert report["real_agent_counted"], report
    assert not report["fake_peer_counted"], report
    # The impostor's c_k were refused and counted by the receiver they were aimed at.
    assert report["rejected"]["r00"] >= 4, report
    assert all(m < 1e3 for m in report["metric"].values()), report
