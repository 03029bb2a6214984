"""The store's group commits on a thread of their own, and the puts that wait for them.

The loop queues records (`Store.put`) and asks for a sync (`request`); this thread writes
and fsyncs them, so the loop takes the next event or runs its tick while the disk syncs.
What reports those records (an outbox batch: a state with the new phi and books) is handed
to `hold` and leaves only after the sync that covers every record queued before it, in
the order it was held: a state never tells a peer of an event a crash here would lose.

A slow disk never stalls the loop: `hold` and `request` never wait for the disk. Held puts
are bounded (`limit`): past it the oldest held batch is dropped and counted (`dropped`), as
the outbox drops its oldest puts; a later state carries what it said. While the disk
refuses writes (`Store.failing`), puts are not held (they left after a failed flush
before, too) and the thread retries every `Store.retry_interval`.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Final

from swarmd.store import Store

log = logging.getLogger("swarmd.store")

HELD_LIMIT: Final = 512
"""Puts held for a sync at most (the outbox's own limit); past it the oldest batch goes."""


class StoreWriter:
    """Flushes `store` on a thread; `release` gets each held batch of puts after its sync."""

    def __init__(
        self,
        store: Store,
        release: Callable[[list[Any]], None],
        *,
        limit: int = HELD_LIMIT,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.store = store
        self.limit = limit
        self.dropped = 0
        """Held puts dropped because `limit` were already waiting for a slow disk."""
        self.flushes = 0
        """Flushes this thread made (each is one fsync when something was queued)."""
        self._release = release
        self._clock = clock
        self._cv = threading.Condition()
        self._held: collections.deque[tuple[int, list[Any]]] = collections.deque()
        self._held_puts = 0
        self._next_seq = 0
        self._wanted = False
        self._closing = False
        self._busy = False
        self._thread = threading.Thread(target=self._run, name="swarmd-store", daemon=True)
        self._thread.start()

    def request(self) -> None:
        """Sync what the store holds queued, on the thread (returns at once)."""
        with self._cv:
            self._wanted = True
            self._cv.notify()

    def hold(self, puts: list[Any]) -> bool:
        """Keep `puts` until every record queued now is durable, then `release` them.

        False (keep nothing) when nothing is waiting for the disk: they may leave now. Also
        False while the disk refuses writes, as before there was a writer thread.
        """
        with self._cv:
            if not self._held and (not self.store.pending or self.store.failing):
                return False
            self._held.append((self._next_seq, puts))
            self._next_seq += 1
            self._held_puts += len(puts)
            while self._held_puts > self.limit and len(self._held) > 1:
                _, oldest = self._held.popleft()
                self._held_puts -= len(oldest)
                self.dropped += len(oldest)
            self._wanted = True
            self._cv.notify()
            return True

    @property
    def held(self) -> int:
        """Puts waiting for a sync."""
        return self._held_puts

    def idle(self) -> bool:
        """Nothing queued, being synced or held (for tests and shutdown)."""
        with self._cv:
            return not (self._busy or self._wanted or self._held or self.store.pending)

    def busy(self) -> bool:
        """Syncing, asked to, or holding puts: a caller that flushes itself would wait
        behind this thread (and the puts it holds would wait for the next sync)."""
        with self._cv:
            return self._busy or self._wanted or bool(self._held)

    def wait_idle(self, timeout: float) -> bool:
        """Wait until `idle` or `timeout` seconds passed; True if idle."""
        deadline = self._clock() + timeout
        while not self.idle():
            if self._clock() >= deadline:
                return False
            with self._cv:
                self._cv.wait(0.005)
        return True

    def close(self, timeout: float = 2.0) -> None:
        """One last sync of what is queued (within `timeout` seconds), then stop."""
        with self._cv:
            self._closing = True
            self._wanted = True
            self._cv.notify()
        self._thread.join(timeout)

    def _run(self) -> None:
        cv = self._cv
        while True:
            with cv:
                while not self._wanted:
                    if self._closing:
                        return
                    # A failed flush is retried without being asked (the loop asks too).
                    retry = self.store.retry_interval if self.store.failing else None
                    if not cv.wait(retry) and retry is not None and self.store.pending:
                        self._wanted = True
                self._wanted = False
                self._busy = True
                covered = self._next_seq  # held before this point: their records are queued
            broken = False
            try:
                self.store.flush(self._clock())
                self.flushes += 1
            except Exception:  # a bug must not stop durability for good: logged, retried
                log.exception("store: flush failed on the writer thread")  # when next asked
                broken = True
            with cv:
                self._busy = False
                # Released in order, under the lock, so a later `hold` cannot pass them. All
                # of them if the disk refuses: nothing waits for a sync that cannot come
                # (puts left after a failed flush before, too).
                failing = self.store.failing or broken
                while self._held and (failing or self._held[0][0] < covered):
                    _, puts = self._held.popleft()
                    self._held_puts -= len(puts)
                    self._release(puts)
                # Records queued while this flush ran wait for their own batch's `request`
                # or `hold` (the loop asks after every take and tick): chasing them here
                # synced a take's batch piecemeal as it was admitted, many fsyncs a batch
                # instead of one (a 600-event flood: 134 fsyncs for 65 batches).
                cv.notify_all()
            if self._closing and not self._wanted:
                return
