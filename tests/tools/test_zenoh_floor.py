"""`tools.bench.zenoh_floor`: the transport's floor measured with real member processes.

Wide margins only: on a shared machine nothing here times anything beyond "it ran"."""

from __future__ import annotations

import math
import os

import pytest

from tools.bench.zenoh_floor import (
    GROUPS,
    Options,
    expected_rate,
    layout,
    measure,
    parse_options,
    render,
    thread_group,
)


def test_thread_groups_follow_zenohs_names() -> None:
    assert thread_group("rx-3", main=False) == "rx"
    assert thread_group("net-0", main=False) == "net"
    assert thread_group("python", main=True) == "main"
    assert thread_group("python", main=False) == "python"
    assert thread_group("rxjs", main=False) == "python"


def test_the_layout_pairs_near_peers_and_keeps_the_others_apart() -> None:
    cells = layout(16, 4)
    assert cells[0] == cells[1] and cells[6] == cells[7] and cells[7] != cells[8]
    alone = set(cells[8:]) | {cells[0], cells[2], cells[4], cells[6]}
    assert len(alone) == 12  # one cell per member outside the pairs, one per pair
    for a in alone:
        for b in alone - {a}:
            assert max(abs(a[0] - b[0]), abs(a[1] - b[1])) >= 2  # outside each 3x3
    # 15 peers' c_k (1.67 Hz) and sync states (1 Hz), and one near peer at 10 Hz.
    assert expected_rate(16, 1, traffic=True) == pytest.approx(15 * (1 / 0.6 + 1) + 10)
    assert expected_rate(16, 0, traffic=False) == 0.0


def test_the_defaults_are_the_daemons() -> None:
    options, as_json = parse_options([])
    assert (options.daemons, options.transport, options.lease_ms) == (16, "lowlatency", 1000)
    assert options.keep_alive == 4 and options.traffic and options.near_pairs == 4
    assert not as_json


@pytest.mark.slow
def test_three_members_link_carry_traffic_and_go() -> None:
    options = Options(
        daemons=3,
        seconds=2.0,
        keep_alive=4,
        transport="lowlatency",
        lease_ms=1000,
        traffic=True,
        near_pairs=1,
    )
    result = measure(options)
    print(render(result))
    expected = result["expected_received_per_s"]
    assert expected == pytest.approx((2 * (1 / 0.6 + 1) * 3 + 2 * 10) / 3)
    received = result["received_per_s"]
    assert expected / 2 < received["mean"] < 2 * expected, render(result)
    assert received["min"] > 0
    cpu, exact = result["cpu_pct"], result["cpu_pct_schedstat"]
    # utime + stime counts 10-ms ticks: over 2 s a process may show none; the scheduler's
    # run time (0 where the kernel keeps none) does not round.
    assert 0 < max(cpu["mean"], exact["mean"]) < 100
    assert 0 <= result["cpu_pct_process_stat"]["mean"] < 100
    assert math.isfinite(cpu["max"]) and math.isfinite(exact["max"])
    assert set(result["cpu_pct_by_group"]) == set(GROUPS)
    assert all(math.isfinite(v["mean"]) for v in result["cpu_pct_by_group"].values())
    assert result["rss_mb"]["mean"] > 10
    for pid in result["pids"]:
        assert not os.path.exists(f"/proc/{pid}"), f"member {pid} still runs"


@pytest.mark.parametrize(
    "argv",
    [
        ["--daemons", str(2**63)],
        ["--daemons", "1"],
        ["--seconds", "1e308"],
        ["--seconds", "1e-300"],
        ["--seconds", "nan"],
        ["--keep-alive", str(2**63)],
        ["--lease-ms", "-1"],
        ["--near-pairs", "9", "--daemons", "16"],
    ],
)
def test_values_past_their_bounds_are_usage_errors(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        parse_options(argv)
    assert exit_info.value.code == 2
