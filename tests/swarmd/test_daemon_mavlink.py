"""A real `swarmd` process driving the MAVLink rover simulator over UDP loopback (issue #4).

The simulator runs in the test process (its own thread, real MAVLink bytes on a UDP socket);
the daemon is a separate process; an observer hears the daemon's state over Zenoh.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from fleet_support import Fleet, Observer, RoverAndDaemon, mavlink_rover

from protocol.models import AgentState, LoopStats
from swarmd.config import parse_config
from swarmd.core import AgentCore, CoreSettings
from swarmd.effects import Drive
from swarmd.inputs import Tick
from swarmd.vehicle.sim import SimVehicle
from swarmd.workspace import Workspace
from tools.cli import main as swarmctl
from tools.mavsim import RoverSimulator, SimConfig
from tools.sim.fleet import free_ports

pytestmark = pytest.mark.slow
SWARM = "t4"
ORIGIN = (-35.363261, 149.165230)


@pytest.fixture
def rover_and_daemon(rover_daemon: Callable[..., RoverAndDaemon]) -> RoverAndDaemon:
    return rover_daemon(SWARM, ORIGIN, (10.0, 10.0), mavlink={"link_timeout_s": 1.5})


def commanding(states: dict[str, AgentState]) -> bool:
    state = states.get("rover1")
    return bool(state and state.vehicle.commanding and state.vehicle.mode == "GUIDED")


def test_daemon_drives_the_rover_and_yields_to_a_human(
    rover_and_daemon: tuple[RoverSimulator, Fleet, Observer],
    capsys: pytest.CaptureFixture[str],
) -> None:
    sim, fleet, observer = rover_and_daemon
    observer.wait_for(commanding, 30.0, "the daemon to take the rover into GUIDED", fleet)
    assert sim.snapshot().armed and sim.snapshot().mode == "GUIDED"
    # It covers: the rover travels and visits several parts of the field.
    seen = []
    for _ in range(60):
        snap = sim.snapshot()
        seen.append((snap.east_m, snap.north_m))
        time.sleep(0.1)
    path = np.diff(np.array(seen), axis=0)
    travelled = float(np.hypot(path[:, 0], path[:, 1]).sum())
    print(f"travelled {travelled:.1f} m in 6 s")
    assert travelled > 5.0
    # The RC switch goes to MANUAL: the daemon stops commanding and never switches back.
    sim.set_mode_from_rc("MANUAL")
    observer.wait_for(
        lambda s: s["rover1"].vehicle.human_override and not s["rover1"].vehicle.commanding,
        20.0,
        "the daemon to yield",
        fleet,
    )
    time.sleep(2.0)
    assert sim.snapshot().mode == "MANUAL"
    assert observer.fresh()["rover1"].vehicle.human_override
    # Only the operator's explicit request gives it back.
    connect = [arg for endpoint in fleet.endpoints for arg in ("--connect", endpoint)]
    with pytest.raises(SystemExit) as exit_:
        swarmctl(["resume", "rover1", "--swarm", SWARM, *connect])
    assert exit_.value.code == 0, capsys.readouterr().err
    observer.wait_for(commanding, 15.0, "the daemon to drive again after resume", fleet)


def test_link_drop_and_garbage(rover_and_daemon: tuple[RoverSimulator, Fleet, Observer]) -> None:
    sim, fleet, observer = rover_and_daemon
    observer.wait_for(commanding, 30.0, "the daemon to take the rover into GUIDED", fleet)
    ticks = observer.fresh()["rover1"].loop.ticks
    sim.drop_link(10.0)
    observer.wait_for(
        lambda s: not s["rover1"].vehicle.link and not s["rover1"].vehicle.healthy,
        20.0,
        "the daemon to mark the link lost",
        fleet,
    )
    time.sleep(6.0)
    # The daemon keeps running and sharing while the rover is out of reach.
    assert observer.fresh()["rover1"].loop.ticks > ticks + 10
    observer.wait_for(commanding, 15.0, "the daemon to command again after the link returns", fleet)
    before = observer.fresh()["rover1"]
    for chunk in (b"\xfe\x09garbage", bytes(range(256)), b"\xfd" + b"\x00" * 40):
        sim.inject_raw(chunk)
    time.sleep(1.5)
    after = observer.fresh()["rover1"]
    assert after.vehicle.commanding and after.vehicle.link
    assert after.loop.ticks > before.loop.ticks


def test_wgs84_box_covers_like_the_equivalent_local_box() -> None:
    geo = parse_config(
        {
            "swarm": "s",
            "agent": "a",
            "dynamics": {"model": "single_integrator"},
            "workspace": {"sw_lat": 47.3960, "sw_lon": 8.5440, "ne_lat": 47.3970, "ne_lon": 8.5460},
        },
        environ={},
    )
    workspace_geo, frame = geo.workspace.build()
    assert frame is not None
    local = parse_config(
        {
            "swarm": "s",
            "agent": "a",
            "dynamics": {"model": "single_integrator"},
            "workspace": {"width_m": workspace_geo.width, "height_m": workspace_geo.height},
        },
        environ={},
    )
    workspace_local, _ = local.workspace.build()
    assert workspace_local.lengths == pytest.approx(workspace_geo.lengths, abs=1e-12)

    def run(workspace: Workspace) -> np.ndarray:
        settings = CoreSettings(
            swarm="s",
            agent="a",
            role=geo.role_table()["explorer"],
            dynamics=geo.dynamics.build(workspace),
            workspace=workspace,
        )
        core = AgentCore(settings)
        vehicle = SimVehicle(settings.dynamics, workspace, (0.3, 0.2))
        loop = LoopStats(
            rate_hz=10, ticks=0, overruns=0, jitter_ms_p99=0, last_tick_ms=0, rejected=0
        )
        for n in range(300):
            effects = core.feed(Tick(n * 0.1, n * 0.1, vehicle.read(n * 0.1), loop))
            (drive,) = [e for e in effects if isinstance(e, Drive)]
            vehicle.send(drive.command, n * 0.1)
        return core.stats.coefficients()

    c_geo, c_local = run(workspace_geo), run(workspace_local)
    assert np.allclose(c_geo, c_local, atol=1e-9)


def test_a_bad_connection_string_is_one_line_and_exit_78(tmp_path: Path) -> None:
    example = Path(__file__).resolve().parents[2] / "deploy" / "examples" / "explorer-serial.toml"
    config = tmp_path / "bad.toml"
    config.write_text(example.read_text().replace('"/dev/ttyACM0"', '"udpout://:14550"'))
    done = subprocess.run(
        [sys.executable, "-m", "swarmd.cli", "run", "-c", str(config)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 78
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "udpout needs a HOST" in lines[0], done.stderr


START_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 60.0
STATE_AGE_S = 5.0


def test_daemon_runs_before_its_autopilot_and_holds_it_on_sigterm(tmp_path: Path) -> None:
    # Robots boot in any order: with no autopilot yet the daemon's loop runs and publishes
    # the vehicle's phase; when the autopilot comes it drives; SIGTERM leaves it in HOLD.
    port = free_ports(1)[0]
    fleet = Fleet(tmp_path, SWARM, [], None)
    fleet.add("rover1", **mavlink_rover(ORIGIN, f"tcp:127.0.0.1:{port}", 1.0, 0.8))
    fleet.start()
    observer = Observer(SWARM, fleet.endpoints)
    sim = RoverSimulator(
        SimConfig(
            origin_lat=ORIGIN[0], origin_lon=ORIGIN[1], start_east_m=10.0, start_north_m=10.0
        ),
        tcp_listen=[("127.0.0.1", port)],
    )
    # Deadlines, not expectations: at load 29 on 2 cores the daemon's start alone took most
    # of the 30 s this test used to allow, and its SIGTERM shutdown (HOLD, then exit) more
    # than the 5 s `terminate` waits before SIGKILL.
    try:
        observer.wait_for(
            lambda s: "rover1" in s and s["rover1"].vehicle.phase == "waiting_for_autopilot",
            START_TIMEOUT_S,
            "the daemon to publish its state with no autopilot",
            fleet,
            max_age=STATE_AGE_S,
        )
        sim.start()
        observer.wait_for(
            lambda s: commanding(s) and s["rover1"].vehicle.phase == "active",
            START_TIMEOUT_S,
            "the daemon to take the rover once it came",
            fleet,
            max_age=STATE_AGE_S,
        )
        codes = fleet.stop_all(timeout=STOP_TIMEOUT_S)
        assert codes == {"rover1": 0}, fleet.logs()
        assert sim.snapshot().mode == "HOLD"
        logs = fleet.logs()
        assert logs.count("no autopilot HEARTBEAT") <= 1 and "Traceback" not in logs
    finally:
        observer.close()
        fleet.stop_all()
        sim.stop()
