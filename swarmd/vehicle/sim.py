"""The in-process kinematic vehicle: the embedded default, so the stack runs with no hardware.

It integrates the agent's own dynamics model (in workspace units) under the commanded control,
held between commands, in fixed sub-steps, and reports metres like any other driver. Time is
whatever `now` the caller passes: wall time in the daemon, simulated time in `tools.sim.inprocess`.
"""

from __future__ import annotations

import math

import numpy as np

from agents.basis import FloatArray
from agents.dynamics import Dynamics
from swarmd.vehicle.base import VehicleCommand, VehicleState
from swarmd.workspace import Workspace

# Units a sub-step may end past a wall by rounding before a held command is mirrored there.
WALL_SLACK = 1e-9


class SimVehicle:
    def __init__(
        self,
        dynamics: Dynamics,
        workspace: Workspace,
        start: tuple[float, float],
        heading: float = 0.0,
        step: float = 0.02,
        hold_until: float | None = None,
    ) -> None:
        if not workspace.contains(start):
            raise ValueError(f"start {start} lies outside the workspace {workspace.lengths}")
        self.dynamics = dynamics
        self.workspace = workspace
        self.step_s = step
        self.state: FloatArray = dynamics.state_from(start, (0.0, 0.0), heading)
        self.control: FloatArray = np.zeros(dynamics.control_dim)
        self._time: float | None = None
        # Until this time (the caller's clock) the vehicle stays put and reports no fix, so
        # its agent neither moves nor gathers statistics: a simulated fleet whose processes
        # come up one by one starts together, as the in-process simulator's does.
        self.hold_until = hold_until

    def start(self, now: float) -> None:
        self._time = now

    def _advance(self, now: float) -> None:
        if self._time is None:
            self._time = now
            return
        remaining = now - self._time
        mirror = self.dynamics.name == "single_integrator"
        l1, l2 = self.workspace.lengths
        while remaining > 1e-12:
            h = min(self.step_s, remaining)
            if mirror:
                # A command held past its tick (a starved controller) is mirrored at the wall
                # it would cross, as the controller mirrors a held velocity at every tick
                # (`agents.walls.bounce`) and as the path it shared with its peers assumes,
                # instead of parking the robot on the wall for the rest of the stall.
                x, y = self.state[0] + h * self.control[0], self.state[1] + h * self.control[1]
                if not -WALL_SLACK <= x <= l1 + WALL_SLACK:
                    self.control[0] = -self.control[0]
                if not -WALL_SLACK <= y <= l2 + WALL_SLACK:
                    self.control[1] = -self.control[1]
            self.state = self.dynamics.step(self.state, self.control, h)
            remaining -= h
        # The physical workspace has edges the vehicle cannot pass (a fenced field).
        self.state[0] = min(max(self.state[0], 0.0), l1)
        self.state[1] = min(max(self.state[1], 0.0), l2)
        self._time = now

    def read(self, now: float) -> VehicleState:
        held = self.hold_until is not None and now < self.hold_until
        if held:
            self._time = now
        self._advance(now)
        position = self.dynamics.position(self.state)[0]
        vx, vy = self.dynamics.velocity(self.state, self.control)
        heading = (
            float(self.state[2])
            if self.dynamics.name == "unicycle"
            else (math.atan2(vy, vx) if (vx or vy) else 0.0)
        )
        return VehicleState(
            stamp=now,
            position_en=self.workspace.to_metres((float(position[0]), float(position[1]))),
            velocity_en=(self.workspace.speed_to_metres(vx), self.workspace.speed_to_metres(vy)),
            heading=heading,
            armed=True,
            mode="SIM",
            commanding=True,
            fresh=not held,
        )

    def send(self, command: VehicleCommand, now: float) -> None:
        self._advance(now)
        held = self.hold_until is not None and now < self.hold_until
        if held or command.stop or not command.control:
            self.control = np.zeros(self.dynamics.control_dim)
            return
        self.control = self.dynamics.saturate(np.array(command.control, dtype=np.float64))

    def stop(self, now: float) -> None:
        self._advance(now)
        self.control = np.zeros(self.dynamics.control_dim)
        if self.dynamics.name == "double_integrator":
            self.state[2:4] = 0.0

    def close(self) -> None:
        pass

    def request_resume(self, now: float) -> None:
        pass
