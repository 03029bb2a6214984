"""The tracker: the core's `VehicleCommand` as commands the vehicle can follow.

Sans I/O and pure but for its own small memory (the watchdog's anchor, a recovery under way).
Frames: EN metres in the workspace, heading and yaw rate CCW from East (rad, rad/s).

- Turn rates are cut to the vehicle's (never command a turn it cannot make); on skid steer
  speed and turn share the motors, so both are scaled down together onto the same arc.
- Speed towards an edge is cut to what still stops `edge_margin_m` short of it at the braking
  limit: v <= sqrt(2 * decel_max * (distance - margin - drift)), drift what the rover covers
  before the target lands (the position's age plus `command_lead_s`, at its measured speed).
- A planned path (`path_en`, the local planner's safe rollout) is followed by pure pursuit:
  the turn rate that puts the vehicle on the arc through the path's point `_LOOKAHEAD_M`
  ahead (so a slow turn does not leave the planned path), far off it a turn in place first.
- Progress watchdog: commanded to move (speed or turn) but moved less than `progress_m` for
  `watchdog_s` (`edge_watchdog_s` when only turning at an edge), or outside the workspace: a
  recovery manoeuvre drives (forwards or in reverse, whichever needs less turning) to a
  point `recovery_m` inside the field, then hands back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarmd.geodesy import wrap_pi
from swarmd.vehicle.base import VehicleCommand
from swarmd.vehicle.model import VehicleModel
from swarmd.workspace import Workspace

_MOVING = 0.1  # m/s or rad/s: a command below this asks for no motion
_ARRIVED_M = 0.3
_STEER_GAIN = 2.0  # rad/s per rad of heading error
_TURN_PROGRESS = 0.3  # rad of heading error gone: progress when turning in place
_LOOKAHEAD_M = 1.0  # pure pursuit aims at the first path point at least this far
_PIVOT_RAD = math.pi / 3  # a path point further off the heading: turn in place towards it
# Turning towards a new direction is progress, but only for so long without moving: a rover
# whose targets keep swinging round (turns that never end in a drive) recovers after this
# many watchdog periods in one place.
_TURN_GRACE = 3.0


@dataclass(frozen=True)
class Tracked:
    """velocity_en (m/s) for a velocity target, or forward (m/s) + yaw_rate (rad/s)."""

    velocity_en: tuple[float, float] | None = None
    forward: float = 0.0
    yaw_rate: float = 0.0
    recovering: bool = False


class Tracker:
    def __init__(self, model: VehicleModel, workspace: Workspace) -> None:
        self.model = model
        self.workspace = workspace
        self.recoveries = 0
        self._anchor: tuple[float, float] | None = None
        self._anchor_at = 0.0
        self._goal: tuple[float, float] | None = None
        self._goal_until = 0.0
        self._goal_from = (0.0, 0.0)
        self._anchor_err = math.inf
        self._anchor_bearing: float | None = None
        self._still_since = 0.0

    def reset(self) -> None:
        self._anchor = None
        self._goal = None

    def brake_cut(
        self,
        v: tuple[float, float],
        pos: tuple[float, float],
        moving: tuple[float, float] = (0.0, 0.0),
        lead_s: float = 0.0,
    ) -> tuple[float, float]:
        """Each EN component towards an edge, cut to stop `edge_margin_m` short of it (m/s).

        `moving` (EN m/s) is the measured velocity: for `lead_s` (s) the rover goes on at it
        (and may speed up at accel_max) before this target lands, so the room shrinks by that.
        """
        m = self.model
        out = []
        for value, x, size, now_v in (
            (v[0], pos[0], self.workspace.width, moving[0]),
            (v[1], pos[1], self.workspace.height, moving[1]),
        ):
            towards = max(0.0, now_v if value > 0.0 else -now_v)
            drift = towards * lead_s + 0.5 * m.accel_max * lead_s * lead_s
            room = (size - x if value > 0.0 else x) - m.edge_margin_m - drift
            allowed = math.sqrt(2.0 * m.decel_max * max(0.0, room))
            out.append(math.copysign(min(abs(value), allowed), value))
        return out[0], out[1]

    def track(
        self,
        command: VehicleCommand,
        pos: tuple[float, float],
        heading: float,
        now: float,
        velocity: tuple[float, float] = (0.0, 0.0),
        age_s: float = 0.0,
    ) -> Tracked:
        """`velocity` (EN m/s) is the measured one and `age_s` (s) how old `pos` is: the
        edge braking allows for both (`brake_cut`)."""
        m = self.model
        lead = max(0.0, age_s) + m.command_lead_s
        if self._needs_recovery(command, pos, heading, now):
            self.recoveries += 1
            self._goal = self._recovery_goal(pos, heading)
            self._goal_from = pos
            self._goal_until = now + m.recovery_timeout_s
        if self._goal is not None:
            g, f = self._goal, self._goal_from
            passed = (g[0] - pos[0]) * (g[0] - f[0]) + (g[1] - pos[1]) * (g[1] - f[1]) <= 0.0
            if math.dist(pos, g) < _ARRIVED_M or passed or now > self._goal_until:
                self._goal = None
                self._anchor = None
            else:
                return self._drive_to(self._goal, pos, heading)
        if command.yaw_rate is not None and math.isfinite(command.yaw_rate):
            forward = command.velocity_en[0] * math.cos(heading) + command.velocity_en[
                1
            ] * math.sin(heading)
            forward = max(-m.speed_max, min(m.speed_max, forward))
            rate = command.yaw_rate
            followed = self._pursue(command.path_en, pos, heading, forward)
            if followed is not None:
                forward, rate = followed
            rate = max(-m.turn_rate_max, min(m.turn_rate_max, rate))
            forward, rate = self._share_motors(forward, rate)
            ve, vn = self.brake_cut(
                (forward * math.cos(heading), forward * math.sin(heading)), pos, velocity, lead
            )
            forward = ve * math.cos(heading) + vn * math.sin(heading)
            return Tracked(forward=forward, yaw_rate=rate)
        ve, vn = command.velocity_en
        speed = math.hypot(ve, vn)
        if speed > m.speed_max:
            ve, vn = ve * m.speed_max / speed, vn * m.speed_max / speed
        ve, vn = self._turn_inwards((ve, vn), pos, heading, velocity)
        return Tracked(velocity_en=self.brake_cut((ve, vn), pos, velocity, lead))

    def _turn_inwards(
        self,
        v: tuple[float, float],
        pos: tuple[float, float],
        heading: float,
        moving: tuple[float, float],
    ) -> tuple[float, float]:
        """A velocity target whose turn (the autopilot takes the shorter way round) would
        sweep the heading through an edge's outward normal while the rover is within its
        stopping distance of that edge: first towards the inward normal instead.

        The U-turn along an edge: a rover driving east at 2 m/s, 0.46 m from the south
        edge, sent west, turned through south while braking and left the field (the fence
        held it; `swarmctl sim uniform --daemons --vehicle mavlink`). Aimed north first it
        turns through north, inside; the next ticks carry on to the command.
        """
        m = self.model
        speed = math.hypot(*v)
        if speed <= _MOVING:
            return v
        turn = wrap_pi(math.atan2(v[1], v[0]) - heading)
        band = m.edge_margin_m + m.progress_m + math.hypot(*moving) ** 2 / (2.0 * m.decel_max)
        w, h = self.workspace.width, self.workspace.height
        # (distance to the edge, its outward normal's angle)
        for distance, outward in (
            (pos[0], math.pi),
            (w - pos[0], 0.0),
            (pos[1], -math.pi / 2),
            (h - pos[1], math.pi / 2),
        ):
            if distance >= band:
                continue
            to_normal = wrap_pi(outward - heading)
            # The sweep from the heading to the target passes the outward normal.
            sweeps = to_normal * turn > 0.0 and abs(to_normal) < abs(turn)
            if sweeps and abs(turn) > math.pi / 2:
                inward = outward + math.pi
                return speed * math.cos(inward), speed * math.sin(inward)
        return v

    def _share_motors(self, forward: float, rate: float) -> tuple[float, float]:
        """(forward m/s, yaw rate rad/s) the vehicle can do, on the same arc.

        Skid steering shares the motors, steering first: at yaw rate r there is only
        speed_max (1 - |r| / turn_rate_max) left for speed, so 2 m/s with a full-rate turn
        pivots in place (the MAVLink coverage run: the controller planned 2.5 m arcs, the
        rover turned on the spot and the watchdog backed it off every 2 s). Both are scaled
        down together until they fit, which keeps the curvature r / v the plan asked for.
        """
        m = self.model
        if not m.skid_steer:
            return forward, rate
        need = abs(forward) + m.speed_max * abs(rate) / m.turn_rate_max
        if need <= m.speed_max:
            return forward, rate
        share = m.speed_max / need
        return forward * share, rate * share

    def _pursue(
        self,
        path: tuple[tuple[float, float], ...],
        pos: tuple[float, float],
        heading: float,
        forward: float,
    ) -> tuple[float, float] | None:
        """(forward m/s, yaw rate rad/s) onto the planned path, or None to drive the command
        as it is (no path, reversing, or the path ends here)."""
        if forward <= 0.0:
            return None
        aimed = self._aim(path, pos, heading)
        if aimed is None:
            return None
        distance, alpha = aimed
        if abs(alpha) > _PIVOT_RAD:
            return 0.0, math.copysign(self.model.turn_rate_max, alpha)
        # The arc through the aim point: curvature 2 sin(alpha) / distance.
        return forward * math.cos(alpha), 2.0 * forward * math.sin(alpha) / distance

    def _aim(
        self, path: tuple[tuple[float, float], ...], pos: tuple[float, float], heading: float
    ) -> tuple[float, float] | None:
        """(distance m, bearing off the heading rad) of the path's first point at least
        `_LOOKAHEAD_M` away (else its last), or None with no usable path."""
        finite = [p for p in path if math.isfinite(p[0]) and math.isfinite(p[1])]
        if not finite:
            return None
        aim = next((p for p in finite if math.dist(p, pos) >= _LOOKAHEAD_M), finite[-1])
        distance = math.dist(aim, pos)
        if distance < 0.5 * self.model.progress_m:
            return None
        return distance, wrap_pi(math.atan2(aim[1] - pos[1], aim[0] - pos[0]) - heading)

    def _needs_recovery(
        self, command: VehicleCommand, pos: tuple[float, float], heading: float, now: float
    ) -> bool:
        if self._goal is not None:
            return False
        w, h = self.workspace.width, self.workspace.height
        if not (0.0 <= pos[0] <= w and 0.0 <= pos[1] <= h):
            return True
        asked = math.hypot(*command.velocity_en) > _MOVING or (
            command.yaw_rate is not None and abs(command.yaw_rate) > _MOVING
        )
        if command.stop or not asked:
            self._anchor = None
            return False
        # Progress is moving, or (for a velocity target) turning towards it in place; a turn
        # rate alone says nothing about where it wants to go, so there only moving counts.
        err = math.inf
        bearing: float | None = None  # where it is asked to go (rad, absolute)
        if command.yaw_rate is None:
            # The direction the vehicle is sent in: after the edge cut, not the raw command.
            ve, vn = self.brake_cut(command.velocity_en, pos)
            if math.hypot(ve, vn) > _MOVING:
                bearing = math.atan2(vn, ve)
                err = abs(wrap_pi(bearing - heading))
        elif command.path_en:
            # Pivoting towards the planned path (`_pursue`) is progress too: a skid-steer
            # rover turning round at 0.8 rad/s needs 4 s, twice the watchdog.
            aimed = self._aim(command.path_en, pos, heading)
            if aimed is not None:
                bearing = heading + aimed[1]
                err = abs(aimed[1])
        if self._anchor is None or math.dist(pos, self._anchor) > self.model.progress_m:
            self._anchor, self._anchor_at, self._anchor_err = pos, now, err
            self._anchor_bearing, self._still_since = bearing, now
            return False
        if (
            bearing is not None
            and self._anchor_bearing is not None
            and abs(wrap_pi(bearing - self._anchor_bearing)) > _TURN_PROGRESS
            and err > self._anchor_err
        ):
            # A new direction (a new command, not the rover turning away): its turn is
            # measured from here, or a rover held at an edge that is then sent along it
            # would be "backed off" during the pivot the new command needs.
            self._anchor_err, self._anchor_bearing = err, bearing
        if err < self._anchor_err - _TURN_PROGRESS:
            self._anchor_at, self._anchor_err, self._anchor_bearing = now, err, bearing
            return False
        waited = now - self._anchor_at
        return (
            waited >= self.model.watchdog_s
            or (waited >= self.model.edge_watchdog_s and self._pinned(command, pos))
            or now - self._still_since >= _TURN_GRACE * self.model.watchdog_s
        )

    def _pinned(self, command: VehicleCommand, pos: tuple[float, float]) -> bool:
        """At an edge (within edge_margin_m + progress_m) and asked only to turn in place
        (issue 16's deadlock: no speed, turns that flip before they complete). A command
        that drives into the edge or along it keeps the full watchdog."""
        m = self.model
        band = m.edge_margin_m + m.progress_m
        w, h = self.workspace.width, self.workspace.height
        if min(pos[0], pos[1], w - pos[0], h - pos[1]) >= band:
            return False
        return math.hypot(*command.velocity_en) <= _MOVING

    def _recovery_goal(self, pos: tuple[float, float], heading: float) -> tuple[float, float]:
        inset = self.model.edge_margin_m + self.model.recovery_m
        w, h = self.workspace.width, self.workspace.height
        goal = (
            min(max(pos[0], min(inset, w / 2)), max(w - inset, w / 2)),
            min(max(pos[1], min(inset, h / 2)), max(h - inset, h / 2)),
        )
        if math.dist(goal, pos) < self.model.recovery_m / 2:
            # Stuck in the open (an obstacle, a wheel in a ditch): back off the way it came,
            # but never towards an edge: the back-off point too stays `inset` inside.
            r = self.model.recovery_m
            back = (pos[0] - r * math.cos(heading), pos[1] - r * math.sin(heading))
            back = (
                min(max(back[0], min(inset, w / 2)), max(w - inset, w / 2)),
                min(max(back[1], min(inset, h / 2)), max(h - inset, h / 2)),
            )
            if math.dist(back, pos) >= self.model.recovery_m / 2:
                goal = back
            else:
                # Backing off would only press it into an edge: towards the field's middle.
                d = math.dist((w / 2, h / 2), pos)
                if d > 1e-9:
                    goal = (
                        pos[0] + r * (w / 2 - pos[0]) / d,
                        pos[1] + r * (h / 2 - pos[1]) / d,
                    )
        return goal

    def _drive_to(
        self, goal: tuple[float, float], pos: tuple[float, float], heading: float
    ) -> Tracked:
        m = self.model
        bearing = math.atan2(goal[1] - pos[1], goal[0] - pos[0])
        err = wrap_pi(bearing - heading)
        direction = 1.0
        if abs(err) > math.pi / 2:
            # Behind: reversing needs less turning than turning round.
            direction, err = -1.0, wrap_pi(err - math.pi)
        # Far off the bearing: turn at the full rate first (skid steer pivots in place);
        # close to it, steer gently so the motors keep most of their output for speed.
        rate = max(-m.turn_rate_max, min(m.turn_rate_max, _STEER_GAIN * err))
        # Slow down so as to stop at the goal, not beyond it.
        room = math.sqrt(2.0 * m.decel_max * math.dist(goal, pos))
        speed = min(m.cruise_speed, m.speed_max, room) * max(0.0, math.cos(err))
        return Tracked(forward=direction * speed, yaw_rate=rate, recovering=True)
