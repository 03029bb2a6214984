"""`swarmd.bus.Outbox`: the loop's puts leave in order on their own thread, a full queue
drops the oldest (counted), a batch is sent when it ends, and close never hangs."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator

import pytest
import zenoh

from swarmd.bus import Outbox

KEY = "swarm/outbox-test/agent/r1/state"


@pytest.fixture
def session() -> Iterator[zenoh.Session]:
    # A session on its own (no listen, no peers): its subscribers hear its own puts.
    config = {
        "mode": "peer",
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    opened = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
    yield opened
    opened.close()


def _wait(condition: Callable[[], bool], timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def _heard(session: zenoh.Session) -> tuple[list[bytes], object]:
    heard: list[bytes] = []
    lock = threading.Lock()

    def take(sample: zenoh.Sample) -> None:
        with lock:
            heard.append(sample.payload.to_bytes())

    return heard, session.declare_subscriber(KEY, take)


def test_puts_leave_in_order(session: zenoh.Session) -> None:
    heard, subscriber = _heard(session)
    outbox = Outbox(session)
    publisher = session.declare_publisher(KEY)
    for i in range(50):
        outbox.put(KEY, b"%d" % i, publisher if i % 2 else None)
    _wait(lambda: len(heard) == 50)
    assert heard == [b"%d" % i for i in range(50)]
    assert (outbox.sent, outbox.dropped, outbox.failed) == (50, 0, 0)
    outbox.close()
    del subscriber


def test_a_batch_leaves_when_it_ends_and_a_full_queue_drops_the_oldest(
    session: zenoh.Session,
) -> None:
    heard, subscriber = _heard(session)
    outbox = Outbox(session, limit=4)
    with outbox.batch():
        for i in range(10):
            outbox.put(KEY, b"%d" % i)
        # Nothing wakes the sending thread inside a batch: the queue holds the newest 4.
        assert outbox.pending() == 4 and outbox.dropped == 6
    _wait(lambda: len(heard) == 4)
    assert heard == [b"6", b"7", b"8", b"9"]
    assert outbox.pending() == 0 and outbox.sent == 4
    outbox.close()
    del subscriber


class Blocking:
    """A publisher whose put waits for `release`: the sending thread is busy meanwhile."""

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.entered = threading.Event()
        self.release = threading.Event()

    def put(self, payload: bytes) -> None:
        self.entered.set()
        assert self.release.wait(20.0)
        self.inner.put(payload)  # type: ignore[attr-defined]


def test_a_batch_leaves_at_its_end_even_while_the_thread_sends_earlier_puts(
    session: zenoh.Session,
) -> None:
    heard, subscriber = _heard(session)
    outbox = Outbox(session)
    blocking = Blocking(session.declare_publisher(KEY))
    outbox.put(KEY, b"before", blocking)
    assert blocking.entered.wait(20.0)  # the thread is inside the put, between pops
    with outbox.batch():
        outbox.put(KEY, b"held")
        assert outbox.pending() == 1
        blocking.release.set()
        _wait(lambda: heard == [b"before"])
        time.sleep(0.2)  # time for a busy thread to pop what it should not
        assert heard == [b"before"] and outbox.pending() == 1
    _wait(lambda: heard == [b"before", b"held"])
    assert outbox.sent == 2 and outbox.pending() == 0
    outbox.close()
    del subscriber


def test_close_sends_what_is_queued_and_later_puts_are_ignored(session: zenoh.Session) -> None:
    heard, subscriber = _heard(session)
    outbox = Outbox(session)
    with outbox.batch():
        for i in range(20):
            outbox.put(KEY, b"%d" % i)
    outbox.close(timeout=10.0)
    assert outbox.sent == 20 and outbox.pending() == 0
    outbox.put(KEY, b"late")
    assert outbox.pending() == 0
    _wait(lambda: len(heard) == 20)
    del subscriber


def test_a_put_zenoh_refuses_is_counted_and_the_rest_still_go(session: zenoh.Session) -> None:
    heard, subscriber = _heard(session)
    outbox = Outbox(session)
    outbox.put("not//a/valid/key", b"x")  # an empty chunk: Zenoh refuses the key
    outbox.put(KEY, b"after")
    _wait(lambda: heard == [b"after"])
    assert outbox.failed == 1 and outbox.sent == 1
    outbox.close()
    del subscriber


def test_an_inline_batch_is_sent_by_the_callers_thread_unless_the_thread_has_puts(
    session: zenoh.Session,
) -> None:
    heard, subscriber = _heard(session)
    outbox = Outbox(session)
    with outbox.batch(inline=True):
        outbox.put(KEY, b"a")
        outbox.put(KEY, b"b")
    # Sent before the batch returned, by this thread: nothing for the sending thread.
    assert (outbox.sent_inline, outbox.sent, outbox.pending()) == (2, 0, 0)
    _wait(lambda: len(heard) == 2)
    # With puts still queued for the thread, an inline batch queues behind them (order).
    release = threading.Event()

    class Slow:
        def put(self, payload: bytes) -> None:
            release.wait(20.0)
            session.put(KEY, payload)

    outbox.put(KEY, b"c", Slow())
    outbox.put(KEY, b"d")
    _wait(lambda: outbox._sending)
    with outbox.batch(inline=True):
        outbox.put(KEY, b"e")
    assert outbox.sent_inline == 2
    release.set()
    _wait(lambda: len(heard) == 5)
    assert heard == [b"a", b"b", b"c", b"d", b"e"]
    outbox.close()
    del subscriber


def test_a_gate_keeps_a_batch_until_it_is_released(session: zenoh.Session) -> None:
    heard, subscriber = _heard(session)
    outbox = Outbox(session)
    kept: list[list[tuple[str, bytes, object]]] = []

    def gate(puts: list[tuple[str, bytes, object]]) -> bool:
        kept.append(puts)
        return True

    outbox.gate = gate
    with outbox.batch():
        outbox.put(KEY, b"x")
    assert outbox.pending() == 0 and len(kept) == 1
    time.sleep(0.1)
    assert heard == []
    outbox.release(kept[0])
    _wait(lambda: heard == [b"x"])
    outbox.close()
    del subscriber
