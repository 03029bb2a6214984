"""The daemons' states placed on a run's ticks: one row per agent per tick.

A daemon's loop ticks at the scenario's rate with its own phase, and its states reach the
launcher with the bus's jitter: binning them by arrival time drops some rows and doubles
others (714-754 of 801 rows per agent in the 80 s main job). Each state carries the wall time
of the tick that made it (one clock on one machine), so the launcher places every state on
its own timeline and, at the end, reads each agent's position at every tick of the run in
which that daemon ran: interpolated between the two states around the tick.

A daemon is down only between the launcher's kill and its restart (`add_break`): a loop
that stalls on a loaded machine (seconds without a state, its vehicle still moving) is
interpolated across, so that every agent has a row at every tick it was running (a 2-s
stall at a load of 40 on 2 cores cost 20 rows when any gap over 1 s counted as down).
Before a running daemon's first state and after its last, its position is held: at a load
of 100 the last 4.6 s of states of every daemon were still on their way when the launcher
stopped listening, and 46 ticks had no row.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.basis import FloatArray
from protocol.models import AgentState
from tools.logs.record import RunRecord

GAP_S = 1.0
"""Without a recorded break: states of one daemon further apart than this count as down
(a `Tracks` used without `add_break`); with breaks, only a break between two states does."""


@dataclass
class Tracks:
    """Every state each daemon published during a run, by the time of its tick."""

    t0_wall: float
    """Wall time (`time.time()`) of the run's t = 0."""
    states: dict[str, dict[int, AgentState]] = field(default_factory=lambda: defaultdict(dict))
    """agent -> (tick time in ms since t = 0 -> state); duplicates of a tick collapse."""
    breaks: dict[str, list[float]] | None = None
    """agent -> run times (s) the launcher killed or (re)started its daemon; None: unknown,
    then any gap over GAP_S counts as down."""

    def add(self, state: AgentState) -> None:
        self.states[state.agent][round((state.time - self.t0_wall) * 1e3)] = state

    def add_break(self, agent: str, t: float) -> None:
        """The launcher killed or started `agent`'s daemon at run time `t` (seconds)."""
        if self.breaks is None:
            self.breaks = {}
        self.breaks.setdefault(agent, []).append(t)

    def rows(self, dt: float, duration: float) -> list[tuple[int, str, float, float, AgentState]]:
        """(tick, agent, x, y, the state standing for that tick), by tick then agent.

        One row per agent for each tick `n` (t = n * dt, 0 <= t <= duration) at which the
        agent's daemon ran: between two of its states with no break of that daemon between
        them (or, without recorded breaks, at most GAP_S apart), or within half a tick of
        its first or last state, or (with recorded breaks) before its first or after its
        last state with no break between. Positions are linear between the two states.
        """
        if dt <= 0 or duration < 0:
            raise ValueError(f"dt must be > 0 and duration >= 0, got {dt} and {duration}")
        grid = np.arange(round(duration / dt) + 1) * dt
        out = []
        for agent, by_time in sorted(self.states.items()):
            ordered = [by_time[k] for k in sorted(by_time)]
            times: FloatArray = np.array([s.time - self.t0_wall for s in ordered])
            xy: FloatArray = np.array([s.position for s in ordered], dtype=np.float64)
            breaks = None if self.breaks is None else self.breaks.get(agent, [])
            for tick, t in enumerate(grid):
                at = _sample_at(times, float(t), dt, breaks)
                if at is None:
                    continue
                before, after = at
                if after is None:
                    x, y = xy[before]
                else:
                    w = (t - times[before]) / (times[after] - times[before])
                    x, y = (1.0 - w) * xy[before] + w * xy[after]
                out.append((tick, agent, float(x), float(y), ordered[before]))
        return sorted(out, key=lambda r: (r[0], r[1]))

    def write_states(self, path: Path) -> None:
        """Every state as the daemon made it: t (s since t = 0, the tick's own time), agent,
        x, y, the daemon's tick count, its heading (rad) and speed (units/s), the peers it
        counted, its own view of the metric and how long its previous tick took (ms). The
        daemons' own samples, for scoring the path they drove rather than its resampling on
        the run's ticks (a sampled path scores differently at other phases). Between two
        states whose ticks differ by 1 the daemon stalled; by more, states were lost."""
        with path.open("w", encoding="utf-8") as out:
            out.write("t,agent,x,y,ticks,heading,speed,peers,metric,last_tick_ms\n")
            for agent, by_time in sorted(self.states.items()):
                for key in sorted(by_time):
                    state = by_time[key]
                    x, y = state.position
                    out.write(
                        f"{state.time - self.t0_wall:.4f},{agent},{x:.6f},{y:.6f},"
                        f"{state.loop.ticks},{state.heading:.5f},{state.speed:.5f},"
                        f"{len(state.peers)},{state.metric:.6g},{state.loop.last_tick_ms:.1f}\n"
                    )

    def fill(self, record: RunRecord, dt: float, duration: float) -> None:
        """Append `rows(dt, duration)` to `record` as its trajectory and own-view metric."""
        for tick, agent, x, y, state in self.rows(dt, duration):
            record.sample(tick * dt, agent, (x, y), state.peers, state.metric, state.phi_revision)


def _sample_at(
    times: FloatArray, t: float, dt: float, breaks: list[float] | None = None
) -> tuple[int, int | None] | None:
    """Indices (before, after) of the states bracketing `t` in one daemon's life, (i, None)
    when `t` is within half a tick of a lone end state, None when the daemon was not running.
    `breaks`: run times of the daemon's kills and starts (None: unknown, use GAP_S).
    """
    after = int(np.searchsorted(times, t, side="left"))
    if after < len(times) and times[after] == t:
        return after, None
    before = after - 1
    if before >= 0 and after < len(times):
        if breaks is None:
            running = times[after] - times[before] <= GAP_S
        else:
            running = not any(times[before] < b <= times[after] for b in breaks)
        if running:
            return before, after
    if before >= 0 and t - times[before] <= dt / 2:
        return before, None
    if after < len(times) and times[after] - t <= dt / 2:
        return after, None
    if breaks is not None and len(times):
        # Running, with no state yet or no more states: before its first state with no
        # start between (the run's t = 0 came before its first tick's state did) or after
        # its last with no kill between (its last states were still on their way when the
        # launcher stopped listening). The position stands at that state's.
        if after == len(times) and not any(times[-1] < b <= t for b in breaks):
            return len(times) - 1, None
        if after == 0 and not any(t < b <= times[0] for b in breaks):
            return 0, None
    return None
