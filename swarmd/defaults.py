"""The one set of run-time defaults: a robot's `swarmd run`, `swarmctl sim --daemons` and the
in-process simulator all start from these numbers.

- `RATE_HZ`: control ticks per second.
- `CK_PUBLISH_HZ`: c_k (with the agent's intended path) messages per second. An update with
  K = 10 and a 12-point path encodes to about 560 bytes, so 1.67 Hz (every 6th tick) keeps
  the traffic per agent under 1 kB/s (`swarmctl bench controller` prints the figure).
- `MEMORY_S`: the time constant (seconds) of the statistics' exponential forgetting. Long
  against a task: coverage is scored from the task's start, and a memory as short as the
  task makes the swarm re-cover what it already covered (60 s cost a factor 1.4 in
  E / E_oracle over 60 s runs against 300 s; `swarmctl bench coverage`); five minutes
  still lets the coverage adapt to a changed target within minutes.
- `PEER_TIMEOUT_S`: a peer whose c_k is older than this stops counting.
- `PLAN_POINTS`: points of the intended path sent with each c_k, one per tick (0 = none).
- `K`: cosine modes per axis.

The simulated network (`tools.scenario.NetworkSpec`) is the deployed one as measured on a
loaded Wi-Fi mesh (see the README): `NETWORK_DELAY_S` one-way, `NETWORK_LOSS` independent
per message and receiver.
"""

from __future__ import annotations

__all__ = [
    "CK_PUBLISH_HZ",
    "MEMORY_S",
    "NETWORK_DELAY_S",
    "NETWORK_LOSS",
    "PEER_TIMEOUT_S",
    "PLAN_POINTS",
    "RATE_HZ",
    "K",
]

RATE_HZ = 10.0
CK_PUBLISH_HZ = 1.0 / 0.6
PLAN_POINTS = 12
MEMORY_S = 300.0
PEER_TIMEOUT_S = 3.0
K = 10
NETWORK_DELAY_S = 0.05
NETWORK_LOSS = 0.05
