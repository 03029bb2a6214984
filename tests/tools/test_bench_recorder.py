"""`swarmctl bench recorder` measures a real recorder over a real core's inputs (#17)."""

from __future__ import annotations

from typer.testing import CliRunner

from tools import cli
from tools.bench.recorder import measure


def test_measure_records_every_tick_and_the_peers_states() -> None:
    cost = measure(agents=3, duration=1.0, repeats=1)
    assert cost.ticks == 11
    assert cost.inputs_per_tick >= 3  # the tick, and the two peers' states at least
    assert cost.bytes_per_tick > 100
    p50, p99, mean = cost.record_us
    assert 0 < p50 <= p99 and mean > 0 and cost.cpu_us > 0
    assert "per tick p50" in cost.describe()
    # The peers' states of a tick go in one message: a tick writes its input, its result,
    # its timing and one batch, not one message per peer.
    assert 3 <= cost.messages_per_tick <= 5, cost.describe()


def test_unknown_compression_is_one_line() -> None:
    result = CliRunner().invoke(cli.mounted_app(), ["bench", "recorder", "--compression", "rar"])
    assert result.exit_code != 0 and "rar" in str(result.exception)
