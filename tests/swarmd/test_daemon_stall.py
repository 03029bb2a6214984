"""A daemon starved of CPU (SIGSTOP for seconds, then SIGCONT), as a robot's computer is
when perception takes it: its vehicle drove on under the held command, and the daemon's
statistics must say so; its peers must count it again once it is back."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from fleet_support import Fleet, meshed, observed

from protocol import codec, keys
from protocol.models import CkUpdate

SWARM = "stall"
STALL_S = 4.0


def test_a_stopped_daemon_credits_the_path_its_vehicle_held_and_is_counted_again(
    tmp_path: Path,
) -> None:
    fleet = Fleet(tmp_path, SWARM, ["a1", "a2"])
    with observed(fleet) as observer:
        heard: list[CkUpdate] = []
        subscriber = observer.session.declare_subscriber(
            keys.ck_key(SWARM, "a1"),
            lambda sample: heard.append(codec.decode(sample.payload.to_bytes(), CkUpdate)),
        )
        process = fleet.daemons["a1"].process
        assert process is not None
        try:
            deadline = time.monotonic() + 60.0
            while not (heard and heard[-1].weight >= 3.0) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert heard and heard[-1].weight >= 3.0, fleet.logs()
            os.kill(process.pid, signal.SIGSTOP)
            stopped = time.time()
            time.sleep(STALL_S)
        finally:
            os.kill(process.pid, signal.SIGCONT)
        resumed = time.time()
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not any(m.time > resumed for m in heard):
            time.sleep(0.05)
        before = max((m for m in heard if m.time < stopped), key=lambda m: m.time)
        after = min((m for m in heard if m.time > resumed), key=lambda m: m.time)
        subscriber.undeclare()
        # The seconds between the two c_k were driven (the sim vehicle held its command),
        # so they count in a1's statistics; a stall credited as nothing grew the weight by
        # the ticks run since the stall alone (one or two tenths of a second).
        elapsed = after.time - before.time
        assert elapsed >= STALL_S
        assert after.weight - before.weight >= 0.5 * elapsed, (before, after, fleet.logs())
        observer.wait_for(meshed(2), 30.0, "a1 and a2 counting each other again", fleet)
