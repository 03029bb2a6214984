"""A flood of valid distinct events against real daemons on real Zenoh (loopback, plain TCP).

The flooding origin puts distinct valid DD events much faster than its rate limit allows and
serves what it sent, as a robot does. Every daemon must stay alive, keep ticking and
publishing its state, eventually hold every event in its store on disk (what the limiter
refused comes through anti-entropy), and exit cleanly on SIGTERM under a second flood.
`swarmctl bench hostile` measures the same with the issue's 26,000 events in 5 s and times
the exit; this test waits with generous deadlines instead of asserting timings.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.bench.hostile_fleet import RATE_HZ, STATE_HZ, HostileFleet
from tools.bench.hostile_flood import run_flood

pytestmark = pytest.mark.slow

EVENTS = 3000


def test_a_valid_flood_is_all_stored_everywhere_and_the_loop_keeps_its_rate(
    tmp_path: Path,
) -> None:
    fleet = HostileFleet(tmp_path / "flood", count=2)
    report = run_flood(fleet, EVENTS, 3.0, converge_timeout=400.0)
    logs = "\n".join(d.log_text()[-2000:] for d in fleet.daemons.values())
    assert all(report.alive_after_flood.values()), logs
    # Still publishing and ticking during the flood (a wide margin for a busy machine: the
    # flood used to stop state for more than 15 s).
    for agent in fleet.daemons:
        assert report.during.state_hz()[agent] >= 0.3 * STATE_HZ, report.as_dict()
        assert report.during.tick_hz()[agent] >= 0.3 * RATE_HZ, report.as_dict()
        assert report.during.max_gap_s[agent] < 5.0, report.as_dict()
    # The limiter refused most pushes, counted...
    assert all(n > 0 for n in report.during.rejected.values()), report.as_dict()
    # ... and nothing was lost: every event is in every store on disk.
    assert report.converge_s is not None, logs
    assert report.lost == {agent: 0 for agent in fleet.daemons}, report.as_dict()
    # SIGTERM under a second flood: every daemon exited, cleanly (the bench times it).
    assert all(t is not None for t in report.sigterm_s.values()), report.as_dict()
    assert all(d.exits and d.exits[-1] == 0 for d in fleet.daemons.values()), logs
