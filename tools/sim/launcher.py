"""`swarmctl sim SCENARIO --daemons`: the scenario with one real `swarmd` process per agent.

Each daemon gets its own TOML config (loopback ports, a full connect list, its own data
directory, a sim or MAVLink vehicle). The launcher joins the swarm with its own Zenoh
session, waits until every daemon publishes its state, then plays the timeline exactly as an
operator would: events and commands are published over Zenoh; `drop` kills the daemon
(SIGKILL, like a power cut) and `join` starts it again from its store. Positions come from
the daemons' own state messages, placed on the run's ticks by the time each daemon
stamped them (`tools.sim.tracks`). Outputs are those of the in-process run.
"""

from __future__ import annotations

import contextlib
import logging
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import zenoh

from protocol import codec, keys
from protocol.models import AgentState
from swarmd.bus import close_session
from swarmd.workspace import Workspace
from tools.errors import UserError
from tools.logs.record import RunRecord
from tools.sim.fleet import DaemonProcess, dump_toml, free_ports, mesh_zenoh
from tools.sim.inprocess import ResolvedAgent, resolve_agents
from tools.sim.progress import RunProgress, Snapshot
from tools.sim.scenario import Scenario
from tools.sim.timeline import OperatorLog
from tools.sim.tracks import Tracks
from tools.zenoh_session import open_zenoh

log = logging.getLogger("swarmctl.launcher")
SWARM_ID = "sim"
READY_TIMEOUT_S = 60.0
# After the run, how long the launcher may still wait for its last ticks' states (a starved
# daemon's last seconds of states arrive late; the tracks hold what never came).
TAIL_S = 10.0
# When the sim vehicles start moving (the run's t = 0), after the launch: long enough for
# every daemon to come up and find its peers on a loaded machine (6 took 24 s at a load of
# 12-40 on 2 cores).
START_MARGIN_S = 20.0
START_PER_AGENT_S = 2.0
# Every task message (event, command) is put again this often during the run: a put is
# best effort, and on a starved machine the launcher's links to the daemons drop for a
# moment (at a load of 32 on 2 cores, both ee-dd events at t = 0 reached none of the six
# daemons, which covered the uniform target for the whole run).
RESEND_S = 1.0


# MAVLink rovers are physical: the scenario's field is stretched so that its fastest agent
# drives at this speed, and the simulated autopilots sit at this origin.
ROVER_SPEED_MPS = 2.0
MAVSIM_ORIGIN = (-35.363261, 149.165230)
# ... and no smaller than this (the unit field at 2 m/s would be 2 m, which a rover cannot
# drive: its braking distance is most of the field and every rover trips its fence). A field
# stretched further than the speed asks for keeps the rovers at ROVER_SPEED_MPS (slower, in
# the scenario's units, than its agents: `rover_speed_factor`).
ROVER_FIELD_MIN_M = 25.0


def field_scale(scenario: Scenario, vehicle: str) -> float:
    """Metres of the daemons' field per metre of the scenario's workspace."""
    if vehicle != "mavlink":
        return 1.0
    agents = resolve_agents(scenario)
    workspace = Workspace(scenario.workspace.width, scenario.workspace.height)
    fastest_mps = max(a.dynamics.speed for a in agents) / workspace.scale
    shortest = min(scenario.workspace.width, scenario.workspace.height)
    return max(ROVER_SPEED_MPS / fastest_mps, ROVER_FIELD_MIN_M / shortest)


def rover_speed_factor(scenario: Scenario, vehicle: str) -> float:
    """What the rovers' speeds (and accelerations) are multiplied by, beyond the stretch, so
    that none is faster than ROVER_SPEED_MPS (1 unless ROVER_FIELD_MIN_M set the stretch)."""
    if vehicle != "mavlink":
        return 1.0
    agents = resolve_agents(scenario)
    workspace = Workspace(scenario.workspace.width, scenario.workspace.height)
    fastest_mps = max(a.dynamics.speed for a in agents) / workspace.scale
    return min(1.0, ROVER_SPEED_MPS / (fastest_mps * field_scale(scenario, vehicle)))


def daemon_config(
    scenario: Scenario,
    agent: ResolvedAgent,
    port: int,
    peers: list[int],
    data_dir: Path,
    swarm: str,
    vehicle: str,
    mavlink_port: int | None,
    stretch: float = 1.0,
    hold_until_wall: float | None = None,
    telemetry_hz: float | None = None,
    controller_options: dict[str, float] | None = None,
) -> dict[str, Any]:
    """The daemon config (as a TOML tree) that runs `agent` of `scenario` on loopback.

    `hold_until_wall`: a sim vehicle stays put with no fix until then (the run's t = 0).
    """
    workspace = Workspace(scenario.workspace.width * stretch, scenario.workspace.height * stretch)
    to_m = 1.0 / workspace.scale
    dyn = agent.dynamics
    # Distances scale with the field; speeds also by rover_speed_factor (at most 2 m/s).
    to_m_s = to_m * rover_speed_factor(scenario, vehicle)
    dynamics: dict[str, Any] = {"model": dyn.model, "max_speed_mps": dyn.speed * to_m_s}
    if dyn.turn_rate is not None:
        dynamics["max_turn_rate"] = dyn.turn_rate
    if dyn.accel is not None:
        dynamics["max_accel_mps2"] = dyn.accel * to_m_s
    if dyn.min_speed is not None:
        dynamics["min_speed_mps"] = dyn.min_speed * to_m_s
    config: dict[str, Any] = {
        "swarm": swarm,
        "agent": agent.id,
        "role": agent.role,
        "data_dir": str(data_dir),
        "controller": scenario.controller,
        "k": scenario.k,
        "loop": {
            "rate_hz": 1.0 / scenario.dt,
            "ck_publish_hz": min(scenario.network.ck_rate, 1.0 / scenario.dt),
            "state_publish_hz": 1.0 / scenario.dt,
            "peer_timeout_s": scenario.network.timeout,
        },
        "dynamics": dynamics,
        "workspace": {"width_m": workspace.width, "height_m": workspace.height},
        "planner": {
            "enabled": scenario.planner.enabled,
            "min_separation_m": scenario.planner.min_separation_m,
            "robot_radius_m": scenario.planner.robot_radius_m,
        },
        "zenoh": mesh_zenoh(port, peers),
        "vehicle": {
            "backend": vehicle,
            "sim": {"start_m": list(workspace.to_metres(agent.start)), "heading": agent.heading},
        },
    }
    if hold_until_wall is not None and vehicle == "sim":
        config["vehicle"]["sim"]["hold_until_wall"] = hold_until_wall
    if scenario.memory is not None:
        config["memory_s"] = scenario.memory
    if controller_options:
        config["controller_options"] = dict(controller_options)
    if vehicle == "mavlink":
        assert mavlink_port is not None
        config["workspace"].update(origin_lat=MAVSIM_ORIGIN[0], origin_lon=MAVSIM_ORIGIN[1])
        config["vehicle"]["mavlink"] = {
            "connection": f"udpout:127.0.0.1:{mavlink_port}",
            "allow_arm": True,
            # Nobody is there to resume a rover the fence held: setup runs again by itself.
            "fence_breach_policy": "resume",
        }
        if telemetry_hz is not None:
            config["vehicle"]["mavlink"]["telemetry_hz"] = telemetry_hz
    return config


def start_mavsims(
    agents: list[ResolvedAgent], scenario: Scenario, run_dir: Path, stretch: float
) -> tuple[list[subprocess.Popen[bytes]], dict[str, int]]:
    """One simulated ArduRover per agent, each on its own UDP port, at the agent's start."""
    workspace = Workspace(scenario.workspace.width * stretch, scenario.workspace.height * stretch)
    ports = free_ports(len(agents))
    sims = []
    for agent, port in zip(agents, ports, strict=True):
        east, north = workspace.to_metres(agent.start)
        compass = (90.0 - math.degrees(agent.heading)) % 360.0
        command = [
            sys.executable,
            "-m",
            "tools.mavsim",
            "run",
            "--udp-listen",
            f"127.0.0.1:{port}",
            "--origin-lat",
            str(MAVSIM_ORIGIN[0]),
            "--origin-lon",
            str(MAVSIM_ORIGIN[1]),
            "--start-east",
            str(east),
            "--start-north",
            str(north),
            "--start-heading",
            str(compass),
            "--wp-speed",
            str(ROVER_SPEED_MPS + 1.0),
        ]
        with (run_dir / f"{agent.id}-mavsim.log").open("ab") as out:
            sims.append(subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT))
    return sims, {a.id: p for a, p in zip(agents, ports, strict=True)}


def run_with_daemons(
    scenario: Scenario,
    out_dir: Path,
    vehicle: str = "sim",
    progress: RunProgress | None = None,
    telemetry_hz: float | None = None,
    controller_options: dict[str, float] | None = None,
) -> tuple[RunRecord, dict[str, object]]:
    """Play `scenario` with one daemon per agent; `progress` shows the run while it plays.
    `telemetry_hz`: the MAVLink driver's telemetry rate (None: its default);
    `controller_options`: the daemons' `controller_options` (None: the controller's)."""
    progress = progress or RunProgress(scenario.name, scenario.duration)
    agents = resolve_agents(scenario)
    run_dir = out_dir / "daemons"
    run_dir.mkdir(parents=True, exist_ok=True)
    ports = dict(zip((a.id for a in agents), free_ports(len(agents)), strict=True))
    sims: list[subprocess.Popen[bytes]] = []
    mav_ports: dict[str, int] = {}
    stretch = field_scale(scenario, vehicle)
    if vehicle == "mavlink":
        sims, mav_ports = start_mavsims(agents, scenario, run_dir, stretch)
    daemons: dict[str, DaemonProcess] = {}
    # Sim vehicles hold still, with no fix, until the run's t = 0, so that no daemon moves
    # or gathers statistics before the others are up and the scenario's target is out
    # (3 s of that under the wrong target made E 15x the oracle's on ee-dd).
    start_wall = time.time() + START_MARGIN_S + START_PER_AGENT_S * len(agents)
    for agent in agents:
        config = run_dir / f"{agent.id}.toml"
        data_dir = run_dir / f"{agent.id}-data"
        if data_dir.exists():
            import shutil

            shutil.rmtree(data_dir)
        # One dialling side per pair (the agents after this one), as deploy/README.md
        # section 6b recommends: splits and restarts heal faster.
        order = list(ports)
        others = [ports[a] for a in order[order.index(agent.id) + 1 :]]
        config.write_text(
            dump_toml(
                daemon_config(
                    scenario,
                    agent,
                    ports[agent.id],
                    others,
                    data_dir,
                    SWARM_ID,
                    vehicle,
                    mav_ports.get(agent.id),
                    stretch,
                    start_wall,
                    telemetry_hz,
                    controller_options,
                )
            )
        )
        daemons[agent.id] = DaemonProcess(agent.id, config, run_dir / f"{agent.id}.log")
    record = RunRecord.for_scenario(scenario, {a.id: a.role for a in agents})
    zconfig = {
        "mode": "peer",
        "listen": {"endpoints": ["tcp/127.0.0.1:0"]},
        "connect": {"endpoints": [f"tcp/127.0.0.1:{p}" for p in ports.values()]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
        "transport": {"link": {"tx": {"lease": 1000, "keep_alive": 4}}},
    }
    endpoints = {a: f"tcp/127.0.0.1:{p}" for a, p in ports.items()}
    progress.say(
        f"{len(agents)} daemons of swarm {SWARM_ID!r} on "
        + ", ".join(f"{a} {e}" for a, e in endpoints.items())
        + f"; logs in {run_dir}/"
    )
    progress.say(
        f"while it runs: swarmctl watch --swarm {SWARM_ID} --connect {endpoints[agents[0].id]}"
    )
    try:
        for agent in agents:
            if agent.join_at <= 0:
                daemons[agent.id].start()
        session = open_zenoh(zconfig)
        progress.start()
        try:
            extra = _play(
                scenario,
                session,
                daemons,
                record,
                agents,
                progress,
                start_wall if vehicle == "sim" else None,
            )
        finally:
            progress.stop()
            close_session(session)
    finally:
        for daemon in daemons.values():
            daemon.terminate()
        for sim in sims:
            sim.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                sim.wait(5)
            if sim.poll() is None:
                sim.kill()
    tracks = extra.pop("tracks", None)
    if isinstance(tracks, Tracks):
        tracks.write_states(run_dir / "states.csv")
    extra["exit_codes"] = {a: d.exits for a, d in daemons.items()}
    extra["clean_exit"] = all(d.exits and d.exits[-1] == 0 for d in daemons.values())
    return record, extra


def _play(
    scenario: Scenario,
    session: zenoh.Session,
    daemons: dict[str, DaemonProcess],
    record: RunRecord,
    agents: list[ResolvedAgent],
    progress: RunProgress,
    start_wall: float | None = None,
) -> dict[str, object]:
    """Play the timeline; t = 0 is `start_wall` (when the sim vehicles start moving) if
    every daemon is up by then, else the moment they are (noted in the record)."""
    states = session.declare_subscriber(keys.all_state(SWARM_ID), zenoh.handlers.RingChannel(16384))
    initial = {a.id for a in agents if a.join_at <= 0}
    latest: dict[str, AgentState] = {}
    deadline = time.monotonic() + READY_TIMEOUT_S
    while set(latest) < initial:
        if time.monotonic() > deadline:
            missing = sorted(initial - set(latest))
            raise UserError(
                f"daemons {', '.join(missing)} did not come up within "
                f"{READY_TIMEOUT_S:.0f} s; see {daemons[missing[0]].log_path}"
            )
        for daemon in daemons.values():
            if daemon.process is not None and daemon.process.poll() is not None:
                raise UserError(
                    f"daemon {daemon.agent} exited with "
                    f"{daemon.process.returncode}; see {daemon.log_path}"
                )
        _drain_states(states, latest, None)
        time.sleep(0.05)
    # Everyone counts everyone before the clock starts, as in-process agents do at t = 0.
    settle = time.monotonic() + 10.0
    while time.monotonic() < settle and any(
        len(s.peers) < len(initial) - 1 for a, s in latest.items() if a in initial
    ):
        _drain_states(states, latest, None)
        time.sleep(0.05)
    if start_wall is None:
        _wait_until_commanding(states, latest, initial)
    operator = OperatorLog()
    pending = sorted(scenario.timeline, key=lambda s: s.at)
    joins = sorted((a.join_at, a.id) for a in agents if a.join_at > 0)
    resumes: list[tuple[float, str]] = []  # (run time, agent) of each stalled daemon's SIGCONT
    t0_wall = time.time()
    if start_wall is not None and t0_wall < start_wall:
        while time.time() < start_wall:
            _drain_states(states, latest, None)
            time.sleep(min(0.01, max(start_wall - time.time(), 0.0)))
        t0_wall = start_wall
    elif start_wall is not None:
        late = t0_wall - start_wall
        record.note(0.0, f"daemons up {late:.1f} s after their vehicles started: they moved first")
        progress.say(f"daemons up {late:.1f} s after their vehicles started moving")
    t0 = time.monotonic() - (time.time() - t0_wall)
    tracks = Tracks(t0_wall=t0_wall, breaks={})
    sent: dict[str, bytes] = {}  # key -> the latest task message put on it
    next_resend = math.inf
    for state in latest.values():
        tracks.add(state)
    while True:
        now = time.monotonic() - t0
        if now > scenario.duration + 1e-9:
            break
        while joins and joins[0][0] <= now:
            _, agent_id = joins.pop(0)
            daemons[agent_id].start()
            tracks.add_break(agent_id, now)
            record.note(now, f"{agent_id} joins")
            progress.say(f"t {now:5.1f} s: {agent_id} joins")
        resumes.sort()
        while resumes and resumes[0][0] <= now:
            _, agent_id = resumes.pop(0)
            if not any(a == agent_id for _, a in resumes):
                daemons[agent_id].resume()
        while pending and pending[0].at <= now:
            step = pending.pop(0)
            if step.do == "stall":
                assert step.for_s is not None
                stalled = [step.agent] if step.agent is not None else list(daemons)
                for agent_id in stalled:
                    daemons[agent_id].pause()
                    resumes.append((now + step.for_s, agent_id))
                record.note(now, f"{step.agent or 'every agent'} stalls for {step.for_s:g} s")
                progress.say(f"t {now:5.1f} s: {', '.join(stalled)} stopped (SIGSTOP)")
            elif step.do == "drop":
                assert step.agent is not None
                daemons[step.agent].kill()
                tracks.add_break(step.agent, now)
                record.note(now, f"{step.agent} drops (SIGKILL)")
                progress.say(f"t {now:5.1f} s: {step.agent} drops (SIGKILL)")
            elif step.do == "join":
                assert step.agent is not None
                daemons[step.agent].start()
                tracks.add_break(step.agent, now)
                record.note(now, f"{step.agent} joins (restart)")
                progress.say(f"t {now:5.1f} s: {step.agent} joins (restart)")
            else:
                message = operator.message_for(step, time.time())
                assert message is not None
                # The truth timeline is the scenario's: scoring and figures use step.at.
                record.apply(step.at, message)
                key = (
                    keys.event_key(SWARM_ID, message.id)
                    if step.do in ("event", "convert", "clear")
                    else keys.command_key(SWARM_ID, step.operator)
                )
                payload = codec.encode(message)
                session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
                sent[key] = payload
                next_resend = time.monotonic() + RESEND_S
        if sent and time.monotonic() >= next_resend:
            # Put again what was put: a daemon that missed it (its link to us was down)
            # takes it now; one that holds these bytes drops them unread.
            for key, payload in sent.items():
                session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
            next_resend = time.monotonic() + RESEND_S
        _drain_states(states, latest, tracks)
        progress.update(_snapshot(now, latest, len(agents), len(record.injected)))
        time.sleep(min(0.02, scenario.dt / 4))
    # The states of the last ticks may still be on their way: wait (a little) until every
    # running daemon's state is past the end.
    tail_end = time.monotonic() + TAIL_S
    end_wall = tracks.t0_wall + scenario.duration + scenario.dt
    while time.monotonic() < tail_end and any(
        d.running and (a not in latest or latest[a].time < end_wall) for a, d in daemons.items()
    ):
        _drain_states(states, latest, tracks)
        time.sleep(0.02)
    states.undeclare()
    progress.update(
        _snapshot(scenario.duration, latest, len(agents), len(record.injected)), force=True
    )
    tracks.fill(record, scenario.dt, scenario.duration)
    return {
        "tracks": tracks,
        "mode": "daemons",
        "final_states": {
            a: {
                "overruns": s.loop.overruns,
                "ticks": s.loop.ticks,
                "jitter_ms_p99": s.loop.jitter_ms_p99,
                "rejected": s.loop.rejected,
                "peers": list(s.peers),
                "phi_revision": s.phi_revision,
                "events_known": s.events_known,
            }
            for a, s in sorted(latest.items())
        },
    }


def _wait_until_commanding(
    subscriber: zenoh.Subscriber, latest: dict[str, AgentState], initial: set[str]
) -> None:
    """Until every daemon drives its vehicle (a MAVLink rover in GUIDED, armed, with a
    position): the run's t = 0. Before that a daemon's state holds no position (0, 0), which
    the tracks kept as the first rows of the run (1-4 ticks per rover in the round-3 runs).
    A vehicle that never gets there within READY_TIMEOUT_S starts the run anyway (logged)."""
    deadline = time.monotonic() + READY_TIMEOUT_S
    while any(not latest[a].vehicle.commanding for a in initial if a in latest):
        if time.monotonic() > deadline:
            idle = sorted(a for a in initial if a in latest and not latest[a].vehicle.commanding)
            log.warning("vehicles of %s not commanded within %.0f s", idle, READY_TIMEOUT_S)
            return
        _drain_states(subscriber, latest, None)
        time.sleep(0.02)


def _snapshot(t: float, latest: dict[str, AgentState], agents: int, injected: int) -> Snapshot:
    """The run at `t` for the progress line: agents heard from within the last second."""
    now = time.time()
    live = [s for s in latest.values() if now - s.time <= 1.0]
    metric = sum(s.metric for s in live) / len(live) if live else None
    return Snapshot(t=t, live=len(live), agents=agents, metric=metric, injected=injected)


def _drain_states(
    subscriber: zenoh.Subscriber,
    latest: dict[str, AgentState],
    tracks: Tracks | None,
) -> None:
    while True:
        sample = subscriber.try_recv()
        if sample is None:
            return
        try:
            state = codec.decode(sample.payload.to_bytes(), AgentState)
        except codec.DecodeError as err:
            log.warning("bad state on %s: %s", sample.key_expr, err)
            continue
        latest[state.agent] = state
        if tracks is not None:
            tracks.add(state)
