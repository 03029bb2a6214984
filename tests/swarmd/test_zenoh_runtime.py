"""The Zenoh runtime setting that keeps a split from stalling the links that stay up."""

from __future__ import annotations

import os
import sys

import pytest

from swarmd import zenoh_runtime
from swarmd.config import ZenohConfig


def test_the_spec_gives_the_receive_runtime_its_workers() -> None:
    assert zenoh_runtime.runtime_spec(16) == "(rx: (worker_threads: 16))"


@pytest.mark.parametrize("threads", [0, 1, zenoh_runtime.MAX_RX_THREADS + 1])
def test_a_worker_count_out_of_range_is_refused(threads: int) -> None:
    with pytest.raises(ValueError, match="rx_threads must be in"):
        zenoh_runtime.runtime_spec(threads)


def test_prepare_sets_the_environment_once_and_an_operators_own_setting_wins(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv(zenoh_runtime.ENV, raising=False)
    assert zenoh_runtime.prepare(8) == "(rx: (worker_threads: 8))"
    assert zenoh_runtime.prepare(32) == "(rx: (worker_threads: 8))"
    monkeypatch.setenv(zenoh_runtime.ENV, "(rx: (worker_threads: 3))")
    assert zenoh_runtime.prepare() == "(rx: (worker_threads: 3))"


def test_the_config_defaults_to_enough_workers_for_a_swarm_of_sixteen() -> None:
    assert ZenohConfig().rx_threads == zenoh_runtime.DEFAULT_RX_THREADS == 16
    with pytest.raises(ValueError, match="rx_threads"):
        ZenohConfig(rx_threads=1)


def resident_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_the_trim_gives_the_heaps_free_pages_back() -> None:
    # 4 KiB blocks come from glibc's heap (over pymalloc's 512 B, under the mmap threshold);
    # keeping one in 16 leaves whole free pages between them, which free() does not return.
    blocks = [bytes(4096) for _ in range(10_000)]
    kept = blocks[::16]
    del blocks
    before = resident_mb()
    if not zenoh_runtime.trim_heap():
        pytest.skip("malloc is not glibc's")
    assert before - resident_mb() > 20.0
    assert len(kept) == 625
