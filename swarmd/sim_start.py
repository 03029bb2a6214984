"""Where a simulated robot starts when its config names no place: a deterministic spot per
agent id, the two numbers ``numpy.random.default_rng(seed).uniform(0.1, 0.9)`` draws, to the bit.

The daemon used to draw them with numpy's generator itself. `numpy.random` is 27 modules and
nine extension libraries, 6.6 MB of RSS in every simulated daemon for two numbers
(notes/h-mem-round4.md); these 60 lines of integer arithmetic give the same bits
(`tests/swarmd/test_sim_start.py` checks them against numpy for thousands of seeds).

What is reproduced, from numpy's `SeedSequence` (``bit_generator.pyx``) and `PCG64`
(``pcg64.h``, the XSL-RR 128/64 generator ``default_rng`` builds):
- the seed's 32-bit words are hashed into a pool of four words, then four 64-bit words are
  drawn from the pool: the 128-bit start state and the 128-bit stream;
- PCG64 steps ``state = state * M + inc`` (mod 2**128) and outputs
  ``rotr64(hi ^ lo, state >> 122)``;
- a double is ``(next64 >> 11) * 2**-53``, and ``uniform(a, b) = a + (b - a) * double``.
"""

from __future__ import annotations

from itertools import cycle

_MASK32 = 0xFFFFFFFF
_MASK64 = 0xFFFFFFFFFFFFFFFF
_MASK128 = (1 << 128) - 1
_POOL_SIZE = 4
_INIT_A = 0x43B0D7E5
_MULT_A = 0x931E8875
_INIT_B = 0x8B51F9DD
_MULT_B = 0x58F38DED
_MIX_MULT_L = 0xCA01F9DD
_MIX_MULT_R = 0x4973F715
_XSHIFT = 16
_PCG_MULTIPLIER = (2549297995355413924 << 64) + 4865540595714422341

START_LOW = 0.1
START_HIGH = 0.9
"""A default start lies in [0.1, 0.9) of the workspace's width and height."""


def _words(seed: int) -> list[int]:
    """A non-negative int as little-endian 32-bit words (0 is one word)."""
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    words = []
    while True:
        words.append(seed & _MASK32)
        seed >>= 32
        if not seed:
            return words


class _Hash:
    def __init__(self, const: int, mult: int) -> None:
        self.const = const
        self.mult = mult

    def __call__(self, value: int) -> int:
        value ^= self.const
        self.const = (self.const * self.mult) & _MASK32
        value = (value * self.const) & _MASK32
        return value ^ (value >> _XSHIFT)


def _mix(x: int, y: int) -> int:
    result = (_MIX_MULT_L * x - _MIX_MULT_R * y) & _MASK32
    return result ^ (result >> _XSHIFT)


def _seed_state(seed: int) -> list[int]:
    """`SeedSequence(seed).generate_state(4, uint64)`."""
    entropy = _words(seed)
    hashmix = _Hash(_INIT_A, _MULT_A)
    pool = [hashmix(entropy[i] if i < len(entropy) else 0) for i in range(_POOL_SIZE)]
    for src in range(_POOL_SIZE):
        for dst in range(_POOL_SIZE):
            if src != dst:
                pool[dst] = _mix(pool[dst], hashmix(pool[src]))
    for src in range(_POOL_SIZE, len(entropy)):
        for dst in range(_POOL_SIZE):
            pool[dst] = _mix(pool[dst], hashmix(entropy[src]))
    draw = _Hash(_INIT_B, _MULT_B)
    source = cycle(pool)
    words32 = [draw(next(source)) for _ in range(8)]
    return [words32[i] | (words32[i + 1] << 32) for i in range(0, 8, 2)]


class Pcg64:
    """numpy's ``PCG64(seed)``: the doubles ``default_rng(seed).random()`` returns.

    Raises:
        ValueError: ``seed`` is negative.
    """

    def __init__(self, seed: int) -> None:
        s0, s1, i0, i1 = _seed_state(seed)
        self.inc = (((i0 << 64) | i1) << 1 | 1) & _MASK128
        self.state = 0
        self._step()
        self.state = (self.state + ((s0 << 64) | s1)) & _MASK128
        self._step()

    def _step(self) -> None:
        self.state = (self.state * _PCG_MULTIPLIER + self.inc) & _MASK128

    def next64(self) -> int:
        self._step()
        state = self.state
        value = ((state >> 64) ^ state) & _MASK64
        rot = state >> 122
        return ((value >> rot) | (value << ((-rot) & 63))) & _MASK64

    def random(self) -> float:
        """A double in [0, 1)."""
        return (self.next64() >> 11) * (1.0 / 9007199254740992.0)

    def uniform(self, low: float, high: float) -> float:
        """``Generator.uniform(low, high)``: one double in [low, high)."""
        return low + (high - low) * self.random()


def default_start(agent: str, width: float, height: float) -> tuple[float, float]:
    """The start (x, y) of a simulated `agent` without one in its config, in the units of
    `width` and `height` (the workspace's): the same for the same id, spread over a fleet."""
    draws = Pcg64(sum(agent.encode()))
    x = draws.uniform(START_LOW, START_HIGH) * width
    return x, draws.uniform(START_LOW, START_HIGH) * height
