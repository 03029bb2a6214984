"""Zenoh's receive threads: enough of them that a split cannot stall the links that stay up.

What was measured (`swarmctl partition probe`, pure Zenoh, no daemon: four sessions in four
network namespaces, heartbeats at 10 Hz, split {a1,a2}|{a3,a4} by dropping packets):

- With Zenoh's own runtime, in every run one or both links that stayed up went silent for
  9.5-9.8 s, starting as the leases of the lost peers expired. Nothing was lost: the
  heartbeats arrived late, in order.
- Zenoh's TCP links set ``SO_LINGER`` to 10 s (``TCP_LINGER_TIMEOUT`` in zenoh-link-tcp, a
  build-time constant), so closing a socket whose unsent bytes the lost peer will never
  acknowledge blocks the closing thread for up to 10 s. The close runs on a worker of
  Zenoh's receive runtime; when every worker is closing a lost link, no link is read.
- More receive workers than lost links removed the stall: 4 workers with 2 lost links per
  session, and 6 workers with 4 lost links (eight sessions split 4|4), gave silences of one
  heartbeat. 4 workers with 4 lost links stalled again for 9.7 s. More transmit or network
  workers did not help.

So a session needs one receive worker per peer it can lose at once, plus one. Idle workers
sleep; the default covers a swarm of up to `DEFAULT_RX_THREADS` - 1 peers losing all of them
at once, and a larger swarm sets ``[zenoh] rx_threads``.

Handing Zenoh's other runtimes over to this one (zenoh-runtime's ``handover``: one pool,
one I/O driver, one timer wheel) cut Zenoh's threads' CPU by about 30 % (1.73 -> 1.17 % of
a core per daemon at 16) but brought the stall back: `tests/tools/test_zenoh_probe.py`'s
same-side links went silent for 5.6-10.1 s in 3 runs of 3. Handing them to ``tx`` instead
kept the links talking and saved nothing (notes/h-zen.md). So each runtime keeps its own.

Zenoh reads its runtime configuration from the environment variable ``ZENOH_RUNTIME`` once,
when the first session opens, so `prepare` must run before that; an operator's own
``ZENOH_RUNTIME`` wins.

`prepare` also caps glibc's malloc arenas at `MALLOC_ARENAS`. glibc gives a thread that
finds the arenas busy an arena of its own (up to 8 per core), and Zenoh's ~20 runtime
threads plus the subscribers' Python threads each touched one: 15 arena mappings, 3.4 MB of
RSS per daemon at 16 daemons, growing with the peers (`swarmctl bench bus --sweep`,
notes/h-mem-round4.md). The daemon's allocations are small and its threads mostly sleep, so
two arenas cost no measurable CPU. An operator's own ``MALLOC_ARENA_MAX`` (read by glibc at
start; the systemd unit sets it too) wins.

`trim_heap` hands the free pages of glibc's heap back to the kernel once the daemon has
started (`swarmd.cli.run`). A daemon that compiles modules without a ``.pyc`` (under
``-OO``, a venv that was not compiled under ``-OO``, or ``PYTHONDONTWRITEBYTECODE``) leaves
about 2 MB of freed compiler memory in its heap between objects that stay, and glibc only
gives back the free top of its heap by itself: the trim returned 0.2-2.0 MB of RSS per
daemon of a 4-daemon bench fleet, nothing where every module had its ``.pyc``
(notes/h-rss-round8.md).
"""

from __future__ import annotations

import ctypes
import logging
import os

log = logging.getLogger("swarmd.bus")

ENV = "ZENOH_RUNTIME"
DEFAULT_RX_THREADS = 16
"""Receive workers per session: a swarm of 16 can lose 15 peers at once without a stall."""
MAX_RX_THREADS = 256
ARENA_ENV = "MALLOC_ARENA_MAX"
MALLOC_ARENAS = 2
"""glibc malloc arenas per process: the main one and one that every other thread shares."""
_M_ARENA_MAX = -8  # glibc's mallopt parameter (malloc.h)


def runtime_spec(rx_threads: int) -> str:
    """The ``ZENOH_RUNTIME`` value that gives Zenoh's receive runtime ``rx_threads`` workers.

    Raises:
        ValueError: ``rx_threads`` is not in [2, `MAX_RX_THREADS`].
    """
    if not 2 <= rx_threads <= MAX_RX_THREADS:
        raise ValueError(f"rx_threads must be in [2, {MAX_RX_THREADS}], got {rx_threads}")
    return f"(rx: (worker_threads: {rx_threads}))"


def limit_malloc_arenas(arenas: int = MALLOC_ARENAS) -> int | None:
    """Cap this process's glibc malloc arenas at `arenas` unless ``MALLOC_ARENA_MAX`` is set
    (glibc read it at start); return the cap that holds, None where malloc is not glibc's.

    Arenas that threads already hold stay; call before the threads start.

    Raises:
        ValueError: ``arenas`` < 1.
    """
    if arenas < 1:
        raise ValueError(f"arenas must be >= 1, got {arenas}")
    current = os.environ.get(ARENA_ENV)
    if current is not None:
        return int(current) if current.isdigit() else None
    try:
        # The process's own symbols, libc's among them (no ldconfig, no subprocess).
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return None  # musl and others: no mallopt, no arenas to cap
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return arenas if mallopt(_M_ARENA_MAX, arenas) == 1 else None


def trim_heap() -> bool:
    """Return the free memory of glibc's heap to the kernel (``malloc_trim(0)``: whole free
    pages anywhere in the heap, not only at its top); whether any was returned. False where
    malloc is not glibc's."""
    try:
        malloc_trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):
        return False  # musl and others
    malloc_trim.argtypes = [ctypes.c_size_t]
    malloc_trim.restype = ctypes.c_int
    return malloc_trim(0) == 1


def prepare(rx_threads: int = DEFAULT_RX_THREADS) -> str:
    """Set ``ZENOH_RUNTIME`` for this process unless it is set already, cap the malloc
    arenas (`limit_malloc_arenas`); return the runtime setting that holds.

    Call before the process opens its first Zenoh session: a later call changes nothing
    Zenoh sees (its runtime exists by then).
    """
    limit_malloc_arenas()
    current = os.environ.get(ENV)
    if current is not None:
        return current
    spec = runtime_spec(rx_threads)
    os.environ[ENV] = spec
    return spec
