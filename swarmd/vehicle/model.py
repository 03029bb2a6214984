"""The vehicle model: what the rover can do, from ArduRover's own parameters where they exist.

`[vehicle.model]` in the daemon's config. The tracker (`swarmd.vehicle.tracker`) keeps every
command within it; the values should be read off the autopilot (the parameter named on each).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class VehicleModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    # ATC_STR_RAT_MAX (deg/s on the autopilot; rad/s here). A skid-steer SITL rover turns at
    # about 0.8 rad/s flat out, whatever is asked.
    turn_rate_max: float = Field(default=0.8, gt=0.0)
    # ATC_ACCEL_MAX and ATC_DECEL_MAX (m/s/s); 0 on the autopilot means "no limit": use the
    # measured one (SITL: 2 m/s in ~2 s; 3 m/s -> 0 in ~2.5 s).
    accel_max: float = Field(default=1.0, gt=0.0)
    decel_max: float = Field(default=1.2, gt=0.0)
    # WP_SPEED (m/s): velocity targets are capped at it; CRUISE_SPEED is the manoeuvring speed.
    speed_max: float = Field(default=3.0, gt=0.0)
    cruise_speed: float = Field(default=1.0, gt=0.0)
    # Skid steering turns in place, and at the full turn rate has nothing left for speed.
    skid_steer: bool = True
    # Kept from the workspace's edges beyond the braking distance at the current speed.
    edge_margin_m: float = Field(default=0.5, ge=0.0)
    # Progress watchdog: commanded but moved less than progress_m for watchdog_s means a
    # recovery manoeuvre (back into the field, then hand back), never a deadlock.
    watchdog_s: float = Field(default=2.0, gt=0.0)
    # The same at an edge (within edge_margin_m + progress_m of it) when the command asks
    # only for a turn in place: the edge deadlock of issue 16 (turns flipping before done).
    edge_watchdog_s: float = Field(default=1.0, gt=0.0, le=30.0)
    # Braking is planned from where the rover will be when the next target can land: the
    # position's age plus this (a loaded machine's tick and link delays; GUIDED keeps the
    # last velocity target meanwhile).
    command_lead_s: float = Field(default=0.3, ge=0.0, le=2.0)
    progress_m: float = Field(default=0.3, gt=0.0)
    recovery_m: float = Field(default=2.0, gt=0.0)
    recovery_timeout_s: float = Field(default=6.0, gt=0.0)
