"""The core's local planning: how long a robot counts as stalled, and the peers' book."""

from __future__ import annotations

import numpy as np

from swarmd.local_planning import PeerMotionBook


def test_the_book_drops_old_peers_and_reports_their_age() -> None:
    book = PeerMotionBook("a1", timeout=3.0)
    book.note_state("a2", (0.2, 0.3), 0.0, 0.05, now=1.0)
    book.note_path("a2", np.array([[0.2, 0.3], [0.21, 0.3]]), 0.1, now=1.0)
    (peer,) = book.peers(1.5)
    assert peer.agent == "a2" and peer.age == 0.5 and peer.path_age == 0.5
    assert peer.path is not None and peer.path.shape == (2, 2)
    assert book.peers(4.5) == ()
