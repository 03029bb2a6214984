"""Smoke test of `swarmctl bench bus`: 2 real daemons, 5 events, a short load window.

Not a timed test: it checks that the JSON document has every field and sane values.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from tools.bench.bus import app

pytestmark = pytest.mark.slow

EVENTS = 5


def _ordered(stats: dict[str, Any], count: int) -> None:
    assert stats["count"] == count
    assert stats["p50"] <= stats["p99"] <= stats["max"]


@pytest.fixture(scope="module")
def report() -> dict[str, Any]:
    result = CliRunner().invoke(
        app,
        [
            "bus",
            "--json",
            "--daemons",
            "2",
            "--events",
            str(EVENTS),
            "--seconds",
            "3",
            "--load-daemons",
            "2",
            "--fast-rate-hz",
            "0",
            "--blackhole-events",
            "3",
        ],
    )
    assert result.exit_code == 0, result.output
    document: dict[str, Any] = json.loads(result.stdout)
    return document


def test_event_propagation(report: dict[str, Any]) -> None:
    (phase,) = report["event_propagation"]
    assert (phase["daemons"], phase["rate_hz"], phase["events"]) == (2, 10.0, EVENTS)
    assert phase["missing"] == 0
    period = phase["tick_period_ms"]
    for kind in ("store_write", "store_on_disk", "phi_state"):
        every, each = phase["all_daemons_ms"][kind], phase["per_daemon_ms"][kind]
        _ordered(every, EVENTS)
        _ordered(each, 2 * EVENTS)
        # Same clock on one machine: never much before the publish (how long after is the
        # benchmark's number, not this test's: it depends on the machine's load).
        assert each["p50"] > -5.0 and every["max"] > 0
        assert len(phase["all_daemons_samples_ms"][kind]) == EVENTS
    samples = phase["all_daemons_samples_ms"]
    # Written and on disk are one group commit, found by the same poll of the journal. How
    # the poll's moment compares with the state's arrival is a timing (the bench's poll runs
    # late on a busy machine: `written <= phi + period` failed at load 30); that phi leaves
    # only once the event is durable is test_daemon_events' claim.
    assert samples["store_write"] == samples["store_on_disk"]
    assert phase["state_hz_measured_min"] > 0
    parts = phase["breakdown_ms"]  # from the daemons' log lines
    assert parts is not None
    assert set(parts) == {"tick_wait_and_wire", "persist", "recompose_and_control", "state_publish"}
    assert all(parts[k]["count"] > 0 for k in parts)
    assert parts["tick_wait_and_wire"]["p50"] > 0 and period == pytest.approx(100.0)
    # Events are taken between ticks, so five of them can pass before a c_k is published:
    # c_k latency is checked in the load phase.
    assert phase["host"]["fleet_cpu_pct"] > 0


def test_events_reach_the_live_daemons_while_one_is_a_black_hole(
    report: dict[str, Any],
) -> None:
    phase = report["blackhole"]
    assert phase["daemons"] == 3 and phase["events"] == 3
    assert phase["black_hole"] == "r02"
    assert phase["missing"] == 0
    _ordered(phase["live_daemons_ms"]["store_write"], 3)
    _ordered(phase["live_daemons_ms"]["phi_state"], 3)
    # Thawed, the frozen daemon fetches what it missed (anti-entropy after its return).
    assert phase["caught_up_after_thaw_s"] is not None


def test_load(report: dict[str, Any]) -> None:
    load = report["load"]
    assert load["daemons"] == 2 and load["seconds"] >= 3.0
    lat = load["ck_latency_ms"]
    assert lat["count"] >= 1 and lat["p50"] > -5.0
    assert set(load["per_agent"]) == {"r00", "r01"}
    for entry in load["per_agent"].values():
        assert 0.0 < entry["cpu_pct"] < 200.0
        assert 10.0 < entry["rss_mb"] <= entry["peak_rss_mb"] < 1000.0
        assert entry["ticks"] >= 1 and 0 <= entry["overruns"] <= entry["ticks"]
        assert entry["ticks_since_start"] >= entry["ticks"]
        # K = 10: 100 float32 coefficients plus the envelope.
        assert entry["ck_payload_bytes"] > 400 and entry["ck_hz"] > 0
        assert entry["state_payload_bytes"] > 100 and entry["state_hz"] > 0
        assert entry["ck_bytes_per_s"] > 0 and entry["state_bytes_per_s"] > 0
    assert load["host"]["fleet_cpu_pct"] > 0


def test_targets(report: dict[str, Any]) -> None:
    names = [t["name"] for t in report["targets"]]
    assert len(names) == 2 + 3  # store and phi at 10 Hz; overruns, RSS, c_k bytes
    for item in report["targets"]:
        assert {"name", "value", "limit", "unit", "pass"} <= set(item)
        assert isinstance(item["pass"], bool) and item["value"] is not None
    assert report["pass"] == all(t["pass"] for t in report["targets"])
    assert report["machine"]["cpus"] >= 1 and report["notes"]


def test_a_saved_report_renders_alone(report: dict[str, Any], tmp_path: Path) -> None:
    from tools.bench.bus_report import render

    saved = tmp_path / "bus.json"
    saved.write_text(json.dumps(report))
    runner = CliRunner()
    result = runner.invoke(app, ["bus", "--from-json", str(saved)])
    assert result.exit_code == 0, result.output
    assert result.stdout.strip() == render(report).strip()
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    result = runner.invoke(app, ["bus", "--from-json", str(broken)])
    assert result.exit_code != 0
