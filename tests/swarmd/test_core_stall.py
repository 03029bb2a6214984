"""A core whose shell stalled (no tick for seconds, as a starved process): what it credits
to itself and to its peers for the time it did not run. No I/O: every input has its time."""

from __future__ import annotations

import numpy as np
import pytest
from core_inputs import LOOP, ck, put_ck, settings, tick

from agents.dynamics import make_dynamics
from agents.held_path import held_path, nearest_image
from agents.intent import quantize_path
from agents.stats import batch_time_average
from protocol.models import CkUpdate
from swarmd.core import AgentCore
from swarmd.effects import Drive
from swarmd.inputs import Tick
from swarmd.vehicle.sim import SimVehicle
from swarmd.workspace import Workspace

DT = 0.1
FIELD = Workspace(20.0, 20.0)


def _drive(stall: tuple[float, float], vehicle_stops: bool) -> tuple[AgentCore, np.ndarray]:
    """A fast core on a sim vehicle for 6 s, not ticking during `stall` (start, end); the
    vehicle holds its command through it (or stops). Returns the core and the vehicle's
    true positions (units) every tick."""
    dynamics = make_dynamics("single_integrator", speed=0.5)
    core = AgentCore(settings(dynamics=dynamics))
    vehicle = SimVehicle(dynamics, FIELD, (0.8, 0.3), heading=0.4)
    truth = []
    for n in range(61):
        now = n * DT
        state = vehicle.read(now)
        truth.append(FIELD.to_units(state.position_en))
        if stall[0] <= now < stall[1]:
            if vehicle_stops:
                vehicle.stop(now)
            continue
        effects = core.feed(Tick(now, 1_000_000.0 + now, state, LOOP))
        drive = effects[0]
        assert isinstance(drive, Drive)
        vehicle.send(drive.command, now)
    return core, np.array(truth)


def test_a_stall_counts_the_path_the_held_command_drove() -> None:
    core, truth = _drive((1.05, 4.05), vehicle_stops=False)
    # Every second driven counts, the 3 s of the stall too.
    assert core.stats.weight == pytest.approx(6.0, abs=0.15)
    expected = batch_time_average(core.basis, truth, DT)
    assert np.max(np.abs(core.stats.coefficients() - expected)) < 0.05


def test_a_stall_the_vehicle_did_not_drive_through_is_not_credited() -> None:
    core, _ = _drive((1.05, 4.05), vehicle_stops=True)
    # Where it stood is unknown: the 3 s are left out, as before the stall path existed.
    assert core.stats.weight == pytest.approx(3.0, abs=0.15)


def test_a_peers_path_is_credited_from_when_its_message_came_not_for_the_stall() -> None:
    core = AgentCore(settings())
    for n in range(11):
        core.feed(tick(n * DT))
    # The shell stalled from 1.0 s to 5.0 s; the peer's c_k (1 s of statistics and a
    # 1.2-s path) was read when it came back, before its next tick.
    path = np.column_stack([np.linspace(0.2, 0.5, 12), np.full(12, 0.5)])
    fields = ck("a2", weight=1.0).model_dump()
    fields.update(plan=quantize_path(path, (1.0, 1.0)), plan_dt=DT)
    core.feed(put_ck(CkUpdate.model_validate(fields), now=5.0))
    core.feed(tick(5.0))
    assert core.state is not None and core.state.peers == ("a2",)
    # One tick of its path so far, not the 1.1 s of it that lay in slots the stall skipped.
    assert core.swarm_sum.weight == pytest.approx(1.0 + DT, abs=0.02)


def test_a_peer_silent_during_our_own_stall_still_counts_after_it() -> None:
    core = AgentCore(settings())
    core.feed(put_ck(ck("a2", seq=0), now=0.0))
    for n in range(11):
        core.feed(tick(n * DT))
    core.feed(tick(5.0))  # we stalled 4 s; a2's c_k is 5 s old, but only 1 s of our time
    assert core.state is not None and core.state.peers == ("a2",)
    for n in range(51, 90):
        core.feed(tick(n * DT))
    assert core.state is not None and core.state.peers == ()  # 3 s of our time later


def test_held_path_mirrors_at_the_walls_and_refuses_an_end_off_the_line() -> None:
    start, velocity = np.array([0.9, 0.5]), np.array([1.0, 0.3])
    true_end = np.array([0.9, 0.9])  # (2.9, 1.1) unfolded: x twice mirrored, y once
    path = held_path(start, velocity, true_end, 2.0, DT, (1.0, 1.0), 1e-6)
    assert path is not None and path.shape == (21, 2)
    assert np.all((path >= 0.0) & (path <= 1.0))
    assert path[1] == pytest.approx([1.0, 0.53])
    assert path[2] == pytest.approx([0.9, 0.56])
    assert path[-1] == pytest.approx(true_end)
    assert held_path(start, velocity, np.array([0.5, 0.5]), 2.0, DT, (1.0, 1.0), 0.1) is None
    image = nearest_image(np.array([0.9, 0.9]), np.array([2.9, 1.1]), np.array([1.0, 1.0]))
    assert image == pytest.approx([2.9, 1.1])
    with pytest.raises(ValueError, match="duration"):
        held_path(start, velocity, true_end, 0.0, DT, (1.0, 1.0), 0.1)


def test_held_path_finds_when_a_late_command_reached_the_vehicle() -> None:
    # Starved inside its tick: the old velocity held 0.5 s past the fix, then the new one.
    start, old, new = np.array([0.5, 0.5]), np.array([0.0, 0.3]), np.array([0.3, 0.0])
    end = start + 0.5 * old + 1.5 * new
    assert held_path(start, new, end, 2.0, DT, (1.0, 1.0), 0.02) is None
    path = held_path(start, new, end, 2.0, DT, (1.0, 1.0), 0.005, before=old, switch_by=1.0)
    assert held_path(start, new, end, 2.0, DT, (1.0, 1.0), 0.02, before=old, switch_by=0.2) is None
    assert path is not None
    assert path[5] == pytest.approx([0.5, 0.65], abs=0.01)
    assert path[-1] == pytest.approx(end)
