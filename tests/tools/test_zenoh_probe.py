"""The pure-Zenoh probe: with the daemons' receive workers, a split leaves the links that
stay up as they were (with Zenoh's own runtime they went silent for ~10 s, see
`swarmd.zenoh_runtime`). Needs root and network namespaces, like the partition tests."""

from __future__ import annotations

import os

import pytest

from swarmd.zenoh_runtime import DEFAULT_RX_THREADS
from tools.partition.netns import missing_requirements
from tools.partition.zenoh_probe import format_probe, longest_silences, probe_once


def test_longest_silence_counts_the_window_edges_and_absent_sources() -> None:
    heard = [(1.0, "a", 0), (1.5, "a", 1), (4.0, "a", 2), (2.0, "b", 0)]
    gaps = longest_silences(heard, 1.0, 5.0)
    assert gaps == {"a": 2.5, "b": 3.0}
    assert longest_silences(heard, 10.0, 11.0) == {}


@pytest.mark.slow
@pytest.mark.netns
def test_a_split_leaves_the_same_side_links_talking() -> None:
    problem = missing_requirements()
    if problem is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI must run the partition tests: {problem}")
        pytest.skip(problem)
    result = probe_once(4, DEFAULT_RX_THREADS, split_at=2.0, split_for=7.0, after=4.0)
    print(format_probe(result))
    silences = result["same_side_silence_s"]
    assert len(silences) == 4
    # Heartbeats every 0.1 s; a stall of the kind fixed here lasts the whole window (5.5 s).
    assert max(silences.values()) < 2.0, format_probe(result)
    healed = list(result["heal_first_heard_s"].values())
    assert all(v is not None for v in healed), format_probe(result)
