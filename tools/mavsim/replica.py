"""An in-process replica of a daemon driving a `tools.mavsim` rover over MAVLink.

The same parts as the real path, minus the sockets, threads and wall clock: the daemon's own
tracker (`swarmd.vehicle.tracker`, as `swarmd.vehicle.rover_targets` calls it), the
simulator's body (`tools.mavsim.physics.step` at `physics_hz`, ArduRover's limits and skid
steering) and the telemetry the driver sees (a position sampled at `telemetry_hz`, reported
with its age). So a MAVLink coverage run can be replayed deterministically and fast
(`python -m tools.bench.ground_mavlink --vehicle replica`), many seeds at a time, to tell a
change in the vehicle model, tracker or telemetry rate from a run's chaos.

What it leaves out, by design: the link's own delays (1-5 ms on loopback), GUIDED's 3 s
target timeout (targets go out every tick here), the fence, arming and the boot timeline.

Frames: the caller's workspace (the core's metres) may be a scaled copy of the rover's field
(`stretch` metres of the rover per metre of the core, as `tools.sim.launcher.field_scale`);
the tracker and the body work in the rover's metres. Headings: ours CCW from East, the
body's compass (clockwise from North), psi = pi/2 - theta on the local plane.
"""

from __future__ import annotations

import math

from agents.basis import FloatArray
from agents.dynamics import Dynamics
from swarmd.geodesy import wrap_pi
from swarmd.vehicle.base import VehicleCommand, VehicleState
from swarmd.vehicle.model import VehicleModel
from swarmd.vehicle.tracker import Tracker
from swarmd.workspace import Workspace
from tools.mavsim import physics
from tools.mavsim.config import SimConfig


class RoverReplica:
    """One rover: `send` tracks the command as the MAVLink driver does, `read` reports the
    last telemetry sample. `dynamics` and `state` (units, the dynamics' own state) are there
    for callers that look at the truth (the in-process simulator's stalled samples).

    Raises ValueError for a start outside the workspace, a non-positive stretch or rate.
    """

    def __init__(
        self,
        dynamics: Dynamics,
        workspace: Workspace,
        start: tuple[float, float],
        heading: float = 0.0,
        *,
        model: VehicleModel | None = None,
        sim: SimConfig | None = None,
        stretch: float = 1.0,
        telemetry_hz: float = 5.0,
        telemetry_phase_s: float = 0.07,
    ) -> None:
        if not workspace.contains(start):
            raise ValueError(f"start {start} lies outside the workspace {workspace.lengths}")
        for name, value in (("stretch", stretch), ("telemetry_hz", telemetry_hz)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        self.dynamics = dynamics
        self.workspace = workspace
        self.stretch = float(stretch)
        self.rover_field = Workspace(workspace.width * stretch, workspace.height * stretch)
        self.model = model or VehicleModel()
        self.tracker = Tracker(self.model, self.rover_field)
        c = sim or SimConfig()
        self.sim = c
        self.limits = c.limits()
        east, north = workspace.to_metres(start)
        self.body = physics.Body(
            east * stretch, north * stretch, wrap_pi(math.pi / 2 - heading) % (2 * math.pi)
        )
        self.period = 1.0 / telemetry_hz
        self.phase = telemetry_phase_s % self.period
        self.step_s = 1.0 / c.physics_hz
        self._time: float | None = None
        self._wanted = (0.0, 0.0)  # forward m/s, clockwise rate rad/s
        self._heading_target: tuple[float, float] | None = None  # (speed, compass rad)
        self._sample: tuple[float, physics.Body] | None = None
        # (t, x, y) units: where the rover truly was at each read (the control loop's ticks),
        # what the MAVLink bench scores (the daemons' states, placed by their fix times).
        self.truth: list[tuple[float, float, float]] = []

    @property
    def state(self) -> FloatArray:
        e, n = self.body.east / self.stretch, self.body.north / self.stretch
        x, y = self.workspace.to_units((e, n))
        return self.dynamics.state_from((x, y), (0.0, 0.0), math.pi / 2 - self.body.psi)

    def start(self, now: float) -> None:
        self._time = now
        self._sample = (now, physics.Body(**vars(self.body)))

    def _advance(self, now: float) -> None:
        if self._time is None:
            self._time = now
            self._sample = (now, physics.Body(**vars(self.body)))
            return
        while self._time + self.step_s <= now + 1e-9:
            t = self._time + self.step_s
            # A telemetry sample falls due inside this step: take it before the step.
            due = self.phase + math.floor((t - self.phase) / self.period) * self.period
            if self._sample is None or due > self._sample[0] + 1e-9:
                self._sample = (due, physics.Body(**vars(self.body)))
            speed, rate = self._wanted
            if self._heading_target is not None:
                speed, compass = self._heading_target
                rate = self.sim.heading_p * wrap_pi(compass - self.body.psi)
            physics.step(self.body, speed, rate, self.step_s, self.limits)
            self._time = t

    def read(self, now: float) -> VehicleState:
        self._advance(now)
        assert self._sample is not None
        if not self.truth or now > self.truth[-1][0]:
            x, y = self.workspace.to_units(
                (self.body.east / self.stretch, self.body.north / self.stretch)
            )
            self.truth.append((now, x, y))
        at, body = self._sample
        s = self.stretch
        heading = wrap_pi(math.pi / 2 - body.psi)
        velocity = (
            body.speed * math.sin(body.psi) / s,
            body.speed * math.cos(body.psi) / s,
        )
        return VehicleState(
            stamp=at,
            position_en=(body.east / s, body.north / s),
            velocity_en=velocity,
            heading=heading,
            armed=True,
            mode="GUIDED",
            commanding=True,
            fresh=True,
            phase="active",
        )

    def send(self, command: VehicleCommand, now: float) -> None:
        state = self.read(now)
        if command.stop:
            self._wanted, self._heading_target = (0.0, 0.0), None
            return
        s = self.stretch
        scaled = VehicleCommand(
            velocity_en=(command.velocity_en[0] * s, command.velocity_en[1] * s),
            path_en=tuple((x * s, y * s) for x, y in command.path_en),
            control=command.control,
            yaw_rate=command.yaw_rate,
        )
        pos = (state.position_en[0] * s, state.position_en[1] * s)
        vel = (state.velocity_en[0] * s, state.velocity_en[1] * s)
        tracked = self.tracker.track(scaled, pos, state.heading, now, vel, now - state.stamp)
        wp = self.sim.wp_speed
        if tracked.velocity_en is None:
            # rover_targets: vx forward in the body frame, the yaw rate clockwise (NED).
            self._wanted = (max(-wp, min(wp, tracked.forward)), -tracked.yaw_rate)
            self._heading_target = None
            return
        ve, vn = tracked.velocity_en
        speed = min(math.hypot(ve, vn), wp)
        if speed < 0.05:
            self._wanted, self._heading_target = (0.0, 0.0), None
            return
        self._heading_target = (speed, math.atan2(ve, vn))

    def stop(self, now: float) -> None:
        self._advance(now)
        self._wanted, self._heading_target = (0.0, 0.0), None

    def close(self) -> None:
        pass

    def request_resume(self, now: float) -> None:
        pass
