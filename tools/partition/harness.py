"""The partition harness: N real daemons, each in its own network namespace, and faults.

`Harness` sets up the namespaces (`tools.partition.netns`), starts one `swarmd` per agent
inside its namespace (listening on its own address, dialling every other agent, one lease
everywhere), starts the observer in the hub namespace, waits for the full mesh, then plays
the scenario's timeline. It records every state the observer hears and a `Mark` per step
carrying what should become true after it (`expect`), which `tools.partition.report` turns
into detection and convergence times. `close()` (also from `atexit`, and by the CLI on
SIGINT/SIGTERM) stops everything and deletes the namespaces.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import logging
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from protocol import codec, keys
from protocol.models import Event, OperatorCommand, Region
from swarmd.bus import merge_config
from swarmd.errors import SwarmdError
from tools.partition.marks import Mark, StoreCheck, connected, read_store
from tools.partition.netns import HUB_ADDRESS, NetnsError, Network, missing_requirements
from tools.partition.scenario import NETWORK_ACTIONS, Scenario, Step
from tools.sim.fleet import DaemonProcess, dump_toml

log = logging.getLogger("swarmd.partition")

PORT = 7447
STATE_FRESH_S = 0.6


class HarnessError(SwarmdError, RuntimeError):
    """The harness cannot run here or lost control of the run; one line."""


class Harness:
    def __init__(
        self,
        scenario: Scenario,
        workdir: Path,
        *,
        python: str = sys.executable,
        echo: Callable[[str], None] | None = None,
    ) -> None:
        self.scenario = scenario
        self.workdir = workdir
        self.python = python
        self.echo = echo or (lambda line: None)
        self.agents = scenario.agent_ids
        self.network: Network | None = None
        self.daemons: dict[str, DaemonProcess] = {}
        self.observer: subprocess.Popen[bytes] | None = None
        self.samples: list[dict[str, Any]] = []
        self.alive_log: list[dict[str, Any]] = []
        self.marks: list[Mark] = []
        self.crashes: dict[str, int] = {}
        self.t0: float | None = None
        self.end_t: float | None = None
        self.stores: list[StoreCheck] = []
        self.netem_backend: str | None = None
        self._lock = threading.Lock()
        self._reader: threading.Thread | None = None
        self._flaps: dict[str, tuple[threading.Event, threading.Thread]] = {}
        self._injections: list[threading.Thread] = []
        self._hears: dict[str, set[str]] = {a: set(self.agents) - {a} for a in self.agents}
        self._expected_events: dict[str, set[str]] = {a: set() for a in self.agents}
        self._events: dict[str, Event] = {}
        self._commands: dict[str, OperatorCommand] = {}
        self._latest_command: dict[str, str] = {}
        self._closed = False
        self._event_counter = 0

    # -- lifecycle --------------------------------------------------------------------------

    def start(self) -> None:
        problem = missing_requirements()
        if problem is not None:
            raise HarnessError(problem)
        self.workdir.mkdir(parents=True, exist_ok=True)
        atexit.register(self.close)
        self.network = Network(self.agents)
        try:
            self.network.setup()
        except NetnsError as err:
            raise HarnessError(str(err)) from None
        self.echo(
            f"run {self.network.run_id}: {len(self.agents)} agents in namespaces, "
            f"workdir {self.workdir}"
        )
        for agent in self.agents:
            self.daemons[agent] = self._daemon(agent)
            self.daemons[agent].start()
        self._start_observer()
        took = self.wait_until(self.full_mesh, self.scenario.settle_timeout_s)
        if took is None:
            raise HarnessError(
                f"the mesh did not form within {self.scenario.settle_timeout_s:g} s"
                f"; logs in {self.workdir}"
            )
        self.t0 = time.monotonic()
        self.echo(f"mesh formed after {took:.1f} s")

    def _daemon(self, agent: str) -> DaemonProcess:
        assert self.network is not None
        s = self.scenario
        address = self.network.addresses[agent]
        zenoh_table: dict[str, Any] = {
            # An explicit address: a listener on [::] inside a namespace advertises
            # addresses the peers cannot use.
            "listen": [f"tcp/{address}:{PORT}"],
            "connect": [f"tcp/{self.network.addresses[o]}:{PORT}" for o in self._dials(agent)],
            "lease_ms": s.lease_ms,
        }
        if s.zenoh:
            zenoh_table = {"config_file": str(self._zenoh_file(agent, zenoh_table))}
        config: dict[str, Any] = {
            "swarm": s.swarm,
            "agent": agent,
            "data_dir": str(self.workdir / f"{agent}-data"),
            "loop": {
                "rate_hz": s.rate_hz,
                "ck_publish_hz": s.ck_publish_hz,
                "state_publish_hz": s.state_publish_hz,
                "peer_timeout_s": s.peer_timeout_s,
                "sync_period_s": s.sync_period_s,
            },
            "dynamics": {"model": "single_integrator", "max_speed_mps": 2.0},
            "workspace": {"width_m": 20.0, "height_m": 20.0},
            "zenoh": zenoh_table,
        }
        path = self.workdir / f"{agent}.toml"
        path.write_text(dump_toml(config))
        daemon = DaemonProcess(
            agent,
            path,
            self.workdir / f"{agent}.log",
            command_prefix=self.network.exec_prefix(agent),
        )
        return daemon

    def _dials(self, agent: str) -> list[str]:
        others = [o for o in self.agents if o != agent]
        if self.scenario.dial == "ordered":
            return others[self.agents.index(agent) :]
        return others

    def _zenoh_file(self, agent: str, table: dict[str, Any]) -> Path:
        """The daemon's own Zenoh config with the scenario's overrides merged in."""
        from swarmd.bus import zenoh_config_dict
        from swarmd.config import ZenohConfig

        data = zenoh_config_dict(ZenohConfig.model_validate(table), self.scenario.swarm)
        merge_config(data, self.scenario.zenoh)
        path = self.workdir / f"{agent}.zenoh.json5"
        path.write_text(json.dumps(data, indent=1))
        return path

    def _session_args(self) -> list[str]:
        args = ["--lease-ms", str(self.scenario.lease_ms)]
        if self.scenario.zenoh:
            args += ["--zenoh", json.dumps(self.scenario.zenoh)]
        return args

    def _start_observer(self) -> None:
        assert self.network is not None
        args = [
            *self.network.exec_prefix(None),
            self.python,
            "-m",
            "tools.partition.observer",
            "--swarm",
            self.scenario.swarm,
            "--listen",
            f"tcp/{HUB_ADDRESS}:{PORT}",
            *self._session_args(),
        ]
        for agent in self.agents:
            args += ["--connect", f"tcp/{self.network.addresses[agent]}:{PORT}"]
        with (self.workdir / "observer.log").open("ab") as errors:
            self.observer = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=errors)
        ready = threading.Event()
        self._reader = threading.Thread(target=self._read_observer, args=(ready,), daemon=True)
        self._reader.start()
        if not ready.wait(60.0):
            raise HarnessError(f"the observer did not start; see {self.workdir}/observer.log")

    def _read_observer(self, ready: threading.Event) -> None:
        assert self.observer is not None and self.observer.stdout is not None
        with (self.workdir / "observer.jsonl").open("w") as record:
            for raw in self.observer.stdout:
                line = raw.decode(errors="replace").strip()
                if not line:
                    continue
                record.write(line + "\n")
                try:
                    item = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if item.get("ready"):
                    ready.set()
                elif item.get("kind") == "state":
                    with self._lock:
                        self.samples.append(item)
                elif item.get("kind") == "alive":
                    with self._lock:
                        self.alive_log.append(item)

    def close(self) -> None:
        """Stop every process and delete the namespaces; safe to call twice, from anywhere."""
        if self._closed:
            return
        self._closed = True
        for stop, thread in self._flaps.values():
            stop.set()
            thread.join(timeout=5)
        self._flaps.clear()
        for daemon in self.daemons.values():
            with contextlib.suppress(Exception):
                daemon.terminate(timeout=5.0)
        if self.observer is not None:
            with contextlib.suppress(Exception):
                self.observer.terminate()
                self.observer.wait(timeout=5)
            if self.observer.poll() is None:
                self.observer.kill()
                self.observer.wait()
        if self._reader is not None:
            self._reader.join(timeout=2)
        if self.network is not None:
            self.network.teardown()
        with contextlib.suppress(Exception):
            atexit.unregister(self.close)

    def __enter__(self) -> Harness:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- what the observer heard ------------------------------------------------------------

    def latest(self) -> dict[str, dict[str, Any]]:
        """The newest state of each agent heard within STATE_FRESH_S."""
        now = time.monotonic()
        out: dict[str, dict[str, Any]] = {}
        with self._lock:
            for sample in reversed(self.samples):
                if now - sample["t"] > STATE_FRESH_S:
                    break
                out.setdefault(sample["agent"], sample)
        return out

    def running(self) -> list[str]:
        return [a for a, d in self.daemons.items() if d.running]

    def full_mesh(self) -> bool:
        running = self.running()
        states = self.latest()
        return all(a in states and set(states[a]["peers"]) >= set(running) - {a} for a in running)

    def wait_until(self, condition: Callable[[], bool], timeout: float) -> float | None:
        start = time.monotonic()
        while time.monotonic() - start < timeout:
            if condition():
                return time.monotonic() - start
            time.sleep(0.05)
        return None

    def logs(self, tail: int = 2500) -> str:
        return "\n".join(f"--- {a}\n{d.log_text()[-tail:]}" for a, d in self.daemons.items())

    # -- the timeline -----------------------------------------------------------------------

    def run(self) -> None:
        """Play the timeline, then heal, wait for the swarm to settle and check the stores."""
        assert self.t0 is not None
        for step in sorted(self.scenario.timeline, key=lambda s: s.at):
            self._sleep_until(self.t0 + step.at)
            self._check_crashes()
            try:
                self.apply(step)
            except (NetnsError, HarnessError) as err:
                self.marks.append(
                    Mark(time.monotonic(), step.at, step.do, step.describe(), error=str(err))
                )
                self.echo(f"t={step.at:6.2f}  {step.describe()}: FAILED: {err}")
        self._sleep_until(self.t0 + self.scenario.duration)
        for thread in self._injections:
            thread.join(timeout=15)
        self._check_crashes()
        if self._flaps or any(self._hears[a] != set(self.agents) - {a} for a in self.agents):
            self.apply(Step(at=self.scenario.duration, do="heal"))
        self.wait_until(self._settled, self.scenario.final_settle_s)
        self._check_crashes()
        self.end_t = time.monotonic()
        self.stores = [self.check_store(a) for a in self.agents]

    def _sleep_until(self, when: float) -> None:
        delay = when - time.monotonic()
        if delay > 0:
            time.sleep(delay)

    def _check_crashes(self) -> None:
        for agent, daemon in self.daemons.items():
            if (
                daemon.process is not None
                and daemon.process.poll() is not None
                and agent not in self.crashes
            ):
                self.crashes[agent] = daemon.process.returncode
                self.echo(f"{agent} exited on its own with code {daemon.process.returncode}")

    def _settled(self) -> bool:
        if not self.full_mesh():
            return False
        states = self.latest()
        total = len(self._events)
        command = self._newest_command_id()
        return all(
            states[a]["events_known"] >= total
            and (command is None or states[a]["command_id"] == command)
            for a in self.running()
        )

    def _newest_command_id(self) -> str | None:
        active = [c for c in self._commands.values() if c.action == "set"]
        return active[-1].id if active else None

    def _mark(
        self, step: Step, expect: dict[str, Any], t: float | None = None, detail: str | None = None
    ) -> Mark:
        assert self.t0 is not None
        now = time.monotonic() if t is None else t
        mark = Mark(now, now - self.t0, step.do, detail or step.describe(), expect)
        with self._lock:
            self.marks.append(mark)
        self.echo(f"t={mark.rel:6.2f}  {mark.detail}")
        return mark

    def apply(self, step: Step) -> None:
        net = self.network
        assert net is not None
        others = {a: set(self.agents) - {a} for a in self.agents}
        if step.do in ("split", "isolate"):
            if step.do == "split":
                groups = step.resolved_groups(self.agents)
            else:
                assert step.agent is not None
                groups = [[step.agent], [a for a in self.agents if a != step.agent]]
            net.split(groups, reject=step.mode == "reject")
            group_of = {a: i for i, g in enumerate(groups) for a in g}
            for a in self.agents:
                self._hears[a] = {o for o in self._hears[a] if group_of.get(o) == group_of.get(a)}
            separated = [
                [a, b]
                for a in self.agents
                for b in self.agents
                if a != b and group_of.get(a) != group_of.get(b)
            ]
            self._mark(step, {"separated": separated, "groups": groups})
        elif step.do == "oneway":
            assert step.src is not None and step.dst is not None
            net.one_way(step.src, step.dst, reject=step.mode == "reject")
            self._hears[step.dst].discard(step.src)
            self._mark(
                step, {"separated": [[step.dst, step.src]], "reverse": [[step.src, step.dst]]}
            )
        elif step.do == "shape":
            assert step.agent is not None
            self.netem_backend = net.shape(step.agent, step.loss, step.delay_ms, step.jitter_ms)
            self._mark(
                step,
                {"watch": [step.agent]},
                detail=f"{step.describe()} (via {self.netem_backend})",
            )
        elif step.do == "flap":
            assert step.agent is not None
            self._start_flap(step)
            self._mark(step, {"watch": [step.agent]})
        elif step.do == "heal":
            for stop, thread in self._flaps.values():
                stop.set()
                thread.join(timeout=step.period_s + 5)
            self._flaps.clear()
            net.heal()
            self._hears = others
            running = [a for a in self.agents if self.daemons[a].running]
            expect: dict[str, Any] = {
                "joined": [[a, b] for a in running for b in running if a != b],
                "events": {a: len(self._events) for a in running},
            }
            command = self._newest_command_id()
            if command is not None:
                expect["commands"] = {a: command for a in running}
            for a in running:
                self._expected_events[a] = set(self._events)
            self._mark(step, expect)
        elif step.do in ("kill", "stop"):
            assert step.agent is not None
            daemon = self.daemons[step.agent]
            if step.do == "kill":
                daemon.kill()
            else:
                daemon.terminate()
            self._mark(
                step,
                {
                    "separated": [
                        [a, step.agent]
                        for a in self.agents
                        if a != step.agent and self.daemons[a].running
                    ]
                },
            )
        elif step.do == "restart":
            assert step.agent is not None
            self.daemons[step.agent].start()
            reach = connected(self.running(), self._hears, step.agent) - {step.agent}
            expect = {
                "joined": [p for o in sorted(reach) for p in ([step.agent, o], [o, step.agent])],
                "events": {step.agent: len(self._expected_events[step.agent])},
                "fresh_from": time.monotonic(),
            }
            self._mark(step, expect)
        elif step.do in ("event", "command"):
            self._inject(step)
        if step.do in NETWORK_ACTIONS:
            self._check_crashes()

    def _start_flap(self, step: Step) -> None:
        net = self.network
        assert net is not None and step.agent is not None
        agent = step.agent
        stop = threading.Event()

        def flap() -> None:
            while not stop.is_set():
                net.link(agent, False)
                if stop.wait(step.down_s):
                    break
                net.link(agent, True)
                stop.wait(step.period_s - step.down_s)
            net.link(agent, True)

        if agent in self._flaps:
            self._flaps.pop(agent)[0].set()
        thread = threading.Thread(target=flap, name=f"flap-{agent}", daemon=True)
        self._flaps[agent] = (stop, thread)
        thread.start()

    # -- operators next to a robot ----------------------------------------------------------

    def _inject(self, step: Step) -> None:
        assert step.agent is not None and self.network is not None
        swarm = self.scenario.swarm
        operator = step.operator or f"op-{step.agent}"
        message: Event | OperatorCommand
        if step.do == "event":
            assert step.position is not None
            self._event_counter += 1
            event_id = step.id or f"{step.kind}-{self._event_counter}"
            message = Event(
                id=event_id,
                kind=step.kind,
                status="active",
                position=step.position,
                origin=operator,
                time=time.time(),
                revision=0,
            )
            key = keys.event_key(swarm, event_id)
        else:
            assert step.polygon is not None
            previous = self._commands.get(operator)
            revision = 0 if previous is None else previous.revision + 1
            message = OperatorCommand(
                id=step.id or f"{operator}-{revision}",
                operator=operator,
                time=time.time(),
                action="set",
                regions=(Region(polygon=step.polygon),),
                revision=revision,
            )
            key = keys.command_key(swarm, operator)
        group = sorted(connected(self.running(), self._hears, step.agent))
        args = [
            *self.network.exec_prefix(step.agent),
            self.python,
            "-m",
            "tools.partition.inject",
            "--swarm",
            swarm,
            "--key",
            key,
            "--payload",
            codec.encode(message).hex(),
            "--expect",
            ",".join(group),
            *self._session_args(),
        ]
        # Through the robot's own ingress socket: a new Zenoh session during a split was
        # measured not to link up until the heal (zenoh 1.10 stalls new links behind
        # black-holed peers), while the robot's existing links keep flowing.
        args += ["--socket", str(self.workdir / f"{step.agent}-data" / "ingress.sock")]
        # Bookkeeping now, in timeline order; the put time comes from the injector.
        if isinstance(message, Event):
            self._events[message.id] = message
            for a in group:
                self._expected_events[a].add(message.id)
            expect: dict[str, Any] = {"events": {a: len(self._expected_events[a]) for a in group}}
        else:
            self._commands[operator] = message
            expect = {"commands": {a: message.id for a in group}}

        def run() -> None:
            result = subprocess.run(args, capture_output=True, text=True, timeout=30)
            line = (result.stdout.strip().splitlines() or ["{}"])[-1]
            try:
                info = json.loads(line)
            except json.JSONDecodeError:
                info = {}
            put_at = info.get("t")
            detail = f"{step.describe()}: {message.id} reached {','.join(info.get('reached', []))}"
            if result.returncode != 0 or put_at is None:
                now = time.monotonic()
                mark = Mark(
                    now,
                    now - (self.t0 or now),
                    step.do,
                    detail,
                    error=(f"injector exit {result.returncode}: {result.stderr.strip()[-300:]}"),
                )
                with self._lock:
                    self.marks.append(mark)
                return
            self._mark(step, expect, t=float(put_at), detail=detail)

        thread = threading.Thread(target=run, name=f"inject-{step.agent}", daemon=True)
        self._injections.append(thread)
        thread.start()

    # -- the stores on disk -----------------------------------------------------------------

    def check_store(self, agent: str) -> StoreCheck:
        return read_store(agent, self.workdir / f"{agent}-data")

    @property
    def expected_events(self) -> set[str]:
        return set(self._events)

    @property
    def expected_commands(self) -> dict[str, str]:
        return {op: c.id for op, c in self._commands.items()}
