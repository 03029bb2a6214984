"""Captures (capture*.py) pickled before `PeerMotion` became a named tuple, made loadable:
the old dataclass instances are read through a stand-in and written as named tuples.

Usage: python notes/h-tick/convert_capture.py OLD.pkl NEW.pkl
"""

import dataclasses
import pickle
import sys

from agents.local_planner import World
from agents.peer_motion import PeerMotion


@dataclasses.dataclass
class _Old:
    agent: str = ""
    position: tuple = (0.0, 0.0)
    velocity: tuple = (0.0, 0.0)
    age: float = 0.0
    path: object = None
    path_dt: float = 0.1
    path_age: float = 0.0


class _Reader(pickle.Unpickler):
    def find_class(self, module, name):  # type: ignore[no-untyped-def]
        if name == "PeerMotion":
            return _Old
        return super().find_class(module, name)


def _new(world: World) -> World:
    peers = tuple(PeerMotion(**dataclasses.asdict(p)) for p in world.peers)
    return World(world.lengths, world.zones, peers)


with open(sys.argv[1], "rb") as file:
    calls = _Reader(file).load()
out = [((*a[:5], _new(a[5]), *a[6:]), r) for a, r in calls]
with open(sys.argv[2], "wb") as file:
    pickle.dump(out, file)
print(len(out), "calls")
