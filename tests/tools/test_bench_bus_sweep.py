"""`swarmctl bench bus --sweep`: the parts that need no running fleet (parsing, slopes,
rendering, the fleet's configs)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from tools.bench.bus import app
from tools.bench.bus_fleet import BenchFleet
from tools.bench.bus_sweep import parse_counts, render_sweep, slopes
from tools.cli import main
from tools.errors import UserError

HOST = {"loadavg_1m_end": 1.0, "host_cpu_pct": 50.0, "other_cpu_pct": 5.0}


def row(n: int, cpu: float) -> dict[str, Any]:
    return {
        "daemons": n,
        "cpu_pct": cpu,
        "rss_mb": 70.0,
        "uss_mb": 40.0,
        "overrun_pct": 0.0,
        "received_hz": 3.0 * (n - 1),
        "received_bytes_per_s": 1000.0 * n,
        "tcp_sent_bytes_per_s": None,
        "host": HOST,
    }


def test_parse_counts() -> None:
    assert parse_counts("16, 4,8,32,8") == [4, 8, 16, 32]
    for bad in ("4", "4,x", "1,8", "4,65", "4,,8"):
        with pytest.raises(ValueError):
            parse_counts(bad)


def test_slopes_are_per_added_daemon() -> None:
    rows = [row(4, 2.0), row(8, 3.0), row(16, 5.0)]
    fitted = slopes(rows)
    assert fitted["cpu_pct"] == pytest.approx(0.25)
    assert fitted["received_hz"] == pytest.approx(3.0)
    assert fitted["rss_mb"] == pytest.approx(0.0, abs=1e-9)
    assert fitted["tcp_sent_bytes_per_s"] is None  # no kernel counters: no slope


def test_render_keeps_a_failed_size() -> None:
    rows = [row(4, 2.0), {"daemons": 32, "error": "did not start"}, row(8, 3.0)]
    text = render_sweep({"seconds": 5.0, "rows": rows, "slope_per_daemon": slopes(rows)})
    assert "32 failed: did not start" in text
    assert "slope" in text and "0.250" in text


def test_render_shows_a_missing_column_as_a_dash() -> None:
    old = {k: v for k, v in row(4, 2.0).items() if k != "uss_mb"}  # a report saved earlier
    rows = [old, row(8, 3.0)]
    text = render_sweep({"seconds": 5.0, "rows": rows, "slope_per_daemon": slopes(rows)})
    assert "unique MB" in text
    assert "40.00" in text.splitlines()[3] and "-" in text.splitlines()[2]


@pytest.mark.parametrize(("count", "rx_threads"), [(16, None), (17, 17), (32, 32)])
def test_a_fleet_beyond_sixteen_gets_a_receive_worker_per_daemon(
    tmp_path: Path, count: int, rx_threads: int | None
) -> None:
    fleet = BenchFleet(tmp_path, count, rate_hz=10.0, state_publish_hz=10.0)
    for daemon in fleet.daemons.values():
        zenoh = tomllib.loads(daemon.config.read_text())["zenoh"]
        assert zenoh.get("rx_threads") == rx_threads


def test_a_saved_sweep_renders_alone_and_a_stranger_file_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = [row(4, 2.0), row(8, 3.0)]
    report = {"seconds": 5.0, "rows": rows, "slope_per_daemon": slopes(rows), "bench": "bus-sweep"}
    saved = tmp_path / "sweep.json"
    saved.write_text(json.dumps(report))
    result = CliRunner().invoke(app, ["bus", "--from-json", str(saved)])
    assert result.exit_code == 0, result.output
    assert result.stdout.strip() == render_sweep(report).strip()
    for stranger in ("[1, 2]", '{"bench": "bus"}', '{"event_propagation": 3}', '"text"'):
        saved.write_text(stranger)
        with pytest.raises(SystemExit) as ended:
            main(["bench", "bus", "--from-json", str(saved)])
        assert ended.value.code == UserError.exit_code, stranger
        err = capsys.readouterr().err
        assert "is not a bench bus report" in err and len(err.strip().splitlines()) == 1
