"""swarmd.vehicle.sim: a held sim vehicle stays put with no fix, then drives as commanded."""

from __future__ import annotations

import pytest

from agents.dynamics import SingleIntegrator
from swarmd.vehicle.base import VehicleCommand
from swarmd.vehicle.sim import SimVehicle
from swarmd.workspace import Workspace


def test_held_vehicle_stays_put_without_a_fix_then_drives() -> None:
    workspace = Workspace(1.0, 1.0)
    vehicle = SimVehicle(SingleIntegrator(), workspace, (0.2, 0.3), hold_until=10.0)
    command = VehicleCommand(velocity_en=(1.0, 0.0), control=(1.0, 0.0))
    for now in (0.0, 4.0, 9.9):
        state = vehicle.read(now)
        assert not state.fresh
        assert state.position_en == pytest.approx((0.2, 0.3))
        vehicle.send(command, now)
    state = vehicle.read(10.0)
    assert state.fresh
    assert state.position_en == pytest.approx((0.2, 0.3), abs=0.02)
    vehicle.send(command, 10.0)
    assert vehicle.read(10.5).position_en == pytest.approx((0.7, 0.3), abs=1e-9)


def test_vehicle_without_hold_has_a_fix_from_the_start() -> None:
    vehicle = SimVehicle(SingleIntegrator(), Workspace(1.0, 1.0), (0.5, 0.5))
    assert vehicle.read(0.0).fresh


def test_a_command_held_through_a_stall_is_mirrored_at_the_walls() -> None:
    """A controller that misses its ticks for 1.3 s: the single integrator drives on at full
    speed, mirrored at each wall it reaches (as the controller mirrors a held velocity),
    instead of parking on the wall; no position ever leaves the field."""
    vehicle = SimVehicle(SingleIntegrator(), Workspace(1.0, 1.0), (0.8, 0.5))
    vehicle.send(VehicleCommand(velocity_en=(0.6, 0.8), control=(0.6, 0.8)), 0.0)
    path = [vehicle.read(0.1 * n).position_en for n in range(1, 14)]
    for x, y in path:
        assert 0.0 <= x <= 1.0 and 0.0 <= y <= 1.0
    # Unfolded it would be (0.8 + 0.78, 0.5 + 1.04) = (1.58, 1.54): mirrored, (0.42, 0.46).
    assert path[-1] == pytest.approx((0.42, 0.46), abs=0.03)
    assert vehicle.read(1.3).velocity_en == pytest.approx((-0.6, -0.8))
