"""The rover simulator on its own, spoken to with raw pymavlink over loopback."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from tools.mavsim import GUIDED, HOLD, MANUAL, RoverSimulator, SimConfig

QUICK = 0.02  # boot timeline: fix 0.2 s, origin 0.4 s, pre-arm 0.48 s
VELOCITY = 0x0DC7
POSITION = 0x0DF8


class RawGcs:
    """A bare MAVLink peer on UDP (sysid 255), collecting everything it hears."""

    def __init__(self, port: int, sysid: int = 255) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(0.02)
        self.addr = ("127.0.0.1", port)
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.mav.robust_parsing = True
        self.heard: list[tuple[float, Any]] = []

    def send(self, msg: Any) -> None:
        self.sock.sendto(bytes(msg.pack(self.mav)), self.addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(6, 8, 0, 0, 4))

    def poll(self, seconds: float) -> list[Any]:
        end = time.monotonic() + seconds
        got: list[Any] = []
        while time.monotonic() < end:
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for m in self.mav.parse_buffer(data) or []:
                self.heard.append((time.monotonic(), m))
                got.append(m)
        return got

    def wait_for(self, pred: Callable[[Any], bool], timeout: float) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in self.poll(0.05):
                if pred(m):
                    return m
        raise AssertionError("message not received in time")

    def command(self, cmd: int, *params: float) -> int:
        p = (list(params) + [0.0] * 7)[:7]
        self.send(self.mav.command_long_encode(1, 1, cmd, 0, *p))
        ack = self.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 10.0)
        return int(ack.result)

    def velocity(self, vn: float, ve: float, mask: int = VELOCITY) -> None:
        self.send(
            self.mav.set_position_target_local_ned_encode(
                0, 1, 1, 1, mask, 0, 0, 0, vn, ve, 0, 0, 0, 0, 0, 0
            )
        )

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def sim_gcs(request: pytest.FixtureRequest) -> Iterator[tuple[RoverSimulator, RawGcs]]:
    config = getattr(request, "param", SimConfig(boot_scale=QUICK))
    sim = RoverSimulator(config).start()
    gcs = RawGcs(sim.udp_port)
    gcs.heartbeat()  # the simulator answers peers it has heard from
    try:
        yield sim, gcs
    finally:
        gcs.close()
        sim.stop()


def guided_armed(sim: RoverSimulator, gcs: RawGcs) -> None:
    deadline = time.monotonic() + 20.0
    while not sim.snapshot().prearm_ok and time.monotonic() < deadline:
        time.sleep(0.05)
    assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == mav.MAV_RESULT_ACCEPTED
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED


def texts(gcs: RawGcs) -> list[str]:
    """STATUSTEXTs heard, chunks (same non-zero id) joined."""
    out: list[str] = []
    parts: dict[int, list[str]] = {}
    for _, m in gcs.heard:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id == 0:
            out.append(m.text)
            continue
        parts.setdefault(m.id, []).append(m.text)
        if len(m.text) < 50:
            out.append("".join(parts.pop(m.id)))
    return out


def test_identity_and_default_1hz_streams(sim_gcs: tuple[RoverSimulator, RawGcs]) -> None:
    _sim, gcs = sim_gcs
    msgs = gcs.poll(1.2)
    hbs = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert 1 <= len(hbs) <= 2
    hb = hbs[-1]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert (hb.type, hb.autopilot, hb.custom_mode) == (10, 3, MANUAL)
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    kinds = {m.get_type() for m in msgs}
    assert {"GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "SYS_STATUS", "GPS_GLOBAL_ORIGIN"} <= kinds
    assert 1 <= sum(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs) <= 2
    status = [m for m in msgs if m.get_type() == "SYS_STATUS"][-1]
    assert status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
    origin = [m for m in msgs if m.get_type() == "GPS_GLOBAL_ORIGIN"][-1]
    assert (origin.latitude, origin.longitude) == (-353632610, 1491652300)


@pytest.mark.parametrize(
    "sim_gcs", [SimConfig(boot_scale=1.0, heartbeat_after_s=0.0)], indirect=True
)
def test_boot_modes_and_arming_need_the_ekf(sim_gcs: tuple[RoverSimulator, RawGcs]) -> None:
    sim, gcs = sim_gcs
    gcs.poll(0.2)
    assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == mav.MAV_RESULT_FAILED
    assert "Flight mode change failed" in texts(gcs)
    assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, HOLD) == mav.MAV_RESULT_ACCEPTED
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_FAILED
    pos = [m for m in gcs.poll(1.1) if m.get_type() == "GLOBAL_POSITION_INT"]
    assert pos and (pos[-1].lat, pos[-1].lon) == (0, 0)
    snap = sim.snapshot()
    assert not snap.armed and not snap.has_fix and snap.mode == "HOLD"


def test_every_command_is_acked_and_intervals_apply(
    sim_gcs: tuple[RoverSimulator, RawGcs],
) -> None:
    sim, gcs = sim_gcs
    gcs.poll(0.6)
    assert gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 200000) == mav.MAV_RESULT_ACCEPTED
    assert gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 200000) == mav.MAV_RESULT_FAILED
    assert gcs.command(mav.MAV_CMD_USER_1) == mav.MAV_RESULT_UNSUPPORTED
    assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 1) == mav.MAV_RESULT_FAILED  # ACRO
    n = sum(m.get_type() == "GLOBAL_POSITION_INT" for m in gcs.poll(1.0))
    assert 4 <= n <= 6
    # SET_MODE (the message) is answered with the message id as the command.
    gcs.send(gcs.mav.set_mode_encode(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED))
    ack = gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 11, 10.0)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert ack.target_system == 255
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_ACCEPTED
    assert sim.snapshot().intervals_us[33] == 200000
    # A command for another system is not ours to answer.
    gcs.send(gcs.mav.command_long_encode(7, 1, mav.MAV_CMD_USER_1, 0, 0, 0, 0, 0, 0, 0, 0))
    assert not [m for m in gcs.poll(0.3) if m.get_type() == "COMMAND_ACK"]


def test_guided_target_rules_and_the_3_s_velocity_timeout(
    sim_gcs: tuple[RoverSimulator, RawGcs],
) -> None:
    sim, gcs = sim_gcs
    gcs.poll(0.6)
    # Not GUIDED: ignored.
    gcs.velocity(2.0, 0.0)
    gcs.poll(0.3)
    assert sim.snapshot().counters.get("target_ignored_not_guided") == 1
    guided_armed(sim, gcs)
    # Acceleration not marked ignored: rejected, with ArduRover's text.
    for _ in range(5):
        gcs.velocity(2.0, 0.0, mask=0x0C07)
        gcs.poll(0.1)
    assert "Ignoring SET_POSITION_TARGET_LOCAL_NED; set ACC_IGNORE in mask" in texts(gcs)
    assert abs(sim.snapshot().speed) < 1e-9
    # Velocity targets at 10 Hz for 1 s: it drives north, accelerating at ~1 m/s/s.
    for _ in range(10):
        gcs.velocity(2.0, 0.0)
        gcs.poll(0.1)
    moving = sim.snapshot()
    assert moving.speed > 0.7 and moving.north_m > 0.3 and moving.submode == "heading_speed"
    last_target = time.monotonic()
    text = gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "target not" in m.text, 20.0)
    waited = time.monotonic() - last_target
    assert text.text == "target not received last 3secs, stopping"
    # Never before its 3 s; a busy machine only makes it later.
    assert waited > 2.8
    # It had reached 2 m/s and now brakes at ~1.2 m/s/s (ArduRover took ~2.5 s from 3 m/s),
    # staying in GUIDED and armed.
    gcs.poll(0.5)
    braking = sim.snapshot()
    assert braking.speed < 1.6
    assert braking.mode == "GUIDED" and braking.armed


@pytest.mark.parametrize(
    "sim_gcs", [SimConfig(boot_scale=QUICK, accel_max=3.0, decel_max=3.0)], indirect=True
)
def test_position_target_is_held_until_reached(sim_gcs: tuple[RoverSimulator, RawGcs]) -> None:
    sim, gcs = sim_gcs
    gcs.poll(0.6)
    guided_armed(sim, gcs)
    # Position and velocity together: the velocity is ignored.
    mask = POSITION & ~0x38
    gcs.send(
        gcs.mav.set_position_target_local_ned_encode(
            0, 1, 1, 1, mask, 5.0, 0.0, 0.0, 0.0, 3.0, 0, 0, 0, 0, 0, 0
        )
    )
    reached = gcs.wait_for(lambda m: m.get_type() == "MISSION_ITEM_REACHED", 12.0)
    assert reached.seq == 0
    snap = sim.snapshot()
    assert math.hypot(snap.east_m, snap.north_m - 5.0) <= sim.config.wp_radius_m + 0.1
    # No velocity timeout applies to a position target.
    gcs.poll(0.5)
    assert not [t for t in texts(gcs) if "target not" in t]
    # SET_POSITION_TARGET_GLOBAL_INT goes to a lat/lon.
    lat, lon = sim.frame().to_wgs84(1.0, 9.0)
    gcs.send(
        gcs.mav.set_position_target_global_int_encode(
            0, 1, 1, 6, POSITION, int(lat * 1e7), int(lon * 1e7), 0, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    gcs.wait_for(lambda m: m.get_type() == "MISSION_ITEM_REACHED", 12.0)
    snap = sim.snapshot()
    assert math.hypot(snap.east_m - 1.0, snap.north_m - 9.0) <= sim.config.wp_radius_m + 0.1


@pytest.mark.parametrize(
    "sim_gcs",
    [SimConfig(boot_scale=QUICK, fs_gcs_enable=True, fs_gcs_timeout_s=0.8, fs_timeout_s=0.3)],
    indirect=True,
)
def test_gcs_failsafe_holds_and_stays(sim_gcs: tuple[RoverSimulator, RawGcs]) -> None:
    sim, gcs = sim_gcs
    gcs.poll(0.6)
    guided_armed(sim, gcs)
    gcs.heartbeat()
    start = time.monotonic()
    gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.text == "GCS Failsafe", 20.0)
    # FS_GCS_TIMEOUT + FS_TIMEOUT after the last heartbeat, never before.
    assert time.monotonic() - start > 1.0
    assert sim.snapshot().mode == "HOLD"
    gcs.heartbeat()
    gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "Cleared" in m.text, 10.0)
    gcs.heartbeat()
    gcs.poll(0.3)
    assert sim.snapshot().mode == "HOLD"


def test_side_channel_rc_switch_and_link_drop(sim_gcs: tuple[RoverSimulator, RawGcs]) -> None:
    sim, gcs = sim_gcs
    gcs.poll(0.6)
    sim.set_mode_from_rc("HOLD")
    hb = gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT", 10.0)
    assert hb.custom_mode == HOLD
    with pytest.raises(ValueError, match="unknown rover mode"):
        sim.set_mode_from_rc("WARP")
    sim.drop_link(0.5)
    assert not gcs.poll(0.45)
    gcs.poll(0.1)
    assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, MANUAL) == mav.MAV_RESULT_ACCEPTED
    # Garbage towards the simulator is counted and ignored.
    gcs.sock.sendto(b"not mavlink at all", gcs.addr)
    gcs.poll(0.2)
    assert sim.snapshot().counters.get("bad_data", 0) >= 1


def test_tcp_endpoint_and_control_port() -> None:
    with RoverSimulator(SimConfig(boot_scale=QUICK), tcp_listen=[("127.0.0.1", 0)]) as sim:
        host, port = sim.serve_control("127.0.0.1", 0)
        tcp = socket.create_connection(sim.addresses[0], timeout=2.0)
        parser = mav.MAVLink(None, 255, 190)
        got: list[Any] = []
        end = time.monotonic() + 2.0
        while not any(m.get_type() == "HEARTBEAT" for m in got) and time.monotonic() < end:
            got += parser.parse_buffer(tcp.recv(4096)) or []
        assert any(m.get_type() == "HEARTBEAT" for m in got)
        tcp.close()
        ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        ctl.settimeout(2.0)
        ctl.sendto(b"mode HOLD", (host, port))
        state = json.loads(ctl.recvfrom(65535)[0])
        assert state["mode"] == "HOLD"
        ctl.sendto(b"fly away", (host, port))
        assert ctl.recvfrom(65535)[0].startswith(b"error")
        ctl.close()


def test_runs_as_a_process() -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(30.0)  # the interpreter and pymavlink start slowly on a busy machine
    port = sock.getsockname()[1]
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tools.mavsim",
            "run",
            "--udp-out",
            f"127.0.0.1:{port}",
            "--duration",
            "10",
        ],
        cwd=root,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        data, _ = sock.recvfrom(65535)
        msgs = mav.MAVLink(None, 255, 190).parse_buffer(data) or []
        assert msgs and msgs[0].get_srcSystem() == 1
    finally:
        sock.close()
        proc.terminate()
        out, _ = proc.communicate(timeout=5.0)
    assert b"mavsim sysid 1 on 127.0.0.1:" in out
