"""mavsim: a MAVLink rover speaking ArduRover's GUIDED subset, for tests and demos.

In-process (tests)::

    with RoverSimulator(SimConfig(origin_lat=..., start_east_m=40.0)) as sim:
        driver = MavlinkVehicle(MavlinkConfig(connection=sim.connection), frame, workspace)
        sim.set_mode_from_rc("MANUAL")   # the RC mode switch
        sim.drop_link(3.0)               # radio out of range for 3 s

As a process (`python -m tools.mavsim run --help`, or `swarmctl mavsim run`)::

    python -m tools.mavsim run --udp-out 127.0.0.1:14550 --control 127.0.0.1:14600

streams to a driver configured with `udpin:127.0.0.1:14550`. `--udp-listen HOST:PORT` makes it
wait for a driver using `udpout:HOST:PORT`, `--tcp-listen HOST:PORT` one using `tcp:HOST:PORT`
(SITL's 5760 style). With no endpoint given it streams to UDP 127.0.0.1:14550.

Control port (`--control HOST:PORT`, UDP, one text command per datagram, one reply each):
`mode NAME|NUMBER` (the RC mode switch: MANUAL, HOLD, RTL, GUIDED), `arm`, `disarm` (the RC
arming switch), `drop SECONDS` (cut the radio link both ways), `state` (a JSON snapshot),
`texts` (STATUSTEXTs sent so far, JSON). Replies are JSON, or `error ...`. For example::

    echo "mode MANUAL" | nc -u -w1 127.0.0.1 14600

SIGINT/SIGTERM stop it.
"""

from tools.mavsim.cli import app
from tools.mavsim.config import GUIDED, HOLD, MANUAL, MODE_NAMES, RTL, SimConfig, SimSnapshot
from tools.mavsim.sim import RoverSimulator

__all__ = [
    "GUIDED",
    "HOLD",
    "MANUAL",
    "MODE_NAMES",
    "RTL",
    "RoverSimulator",
    "SimConfig",
    "SimSnapshot",
    "app",
]
