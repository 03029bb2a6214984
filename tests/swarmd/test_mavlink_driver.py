"""MavlinkVehicle against the rover simulator: real MAVLink bytes over loopback, no mocks."""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmd.geodesy import GeoFrame, workspace_from_corners
from swarmd.vehicle.base import STOP, VehicleCommand, VehicleState
from swarmd.vehicle.connection import Connection, parse_connection
from swarmd.vehicle.mavlink import MavlinkVehicle
from swarmd.vehicle.mavlink_config import MavlinkConfig
from swarmd.workspace import Workspace
from tools.mavsim import GUIDED, RoverSimulator, SimConfig

# The workspace's SW corner is ~80 m S and ~110 m W of the simulator's EKF origin, so LOCAL_NED
# and workspace EN differ by an offset and by ArduPilot's projection (0.2 % here).
SW = (-35.3640, 149.1640)
NE = (-35.3600, 149.1690)
START = (250.0, 200.0)  # true metres E/N of the EKF origin
QUICK = 0.02


def make_sim(**overrides: object) -> RoverSimulator:
    fields: dict[str, object] = {
        "boot_scale": QUICK,
        "start_east_m": START[0],
        "start_north_m": START[1],
        "start_heading_deg": 90.0,
    }
    fields.update(overrides)
    return RoverSimulator(SimConfig(**fields))  # type: ignore[arg-type]


def frame_ws() -> tuple[GeoFrame, Workspace]:
    return workspace_from_corners(*SW, *NE)


def make_driver(sim: RoverSimulator, **overrides: object) -> MavlinkVehicle:
    fields: dict[str, object] = {
        "allow_arm": True,
        "connect_timeout_s": 3.0,
        "ready_timeout_s": 5.0,
    }
    fields.update(overrides)
    if "connection" not in fields:
        fields["connection"] = sim.connection
    frame, ws = frame_ws()
    return MavlinkVehicle(MavlinkConfig(**fields), frame, ws)


@contextmanager
def running(*pairs: tuple[RoverSimulator, MavlinkVehicle], ready: bool = True) -> Iterator[None]:
    """Simulators and drivers up; with `ready`, each driver commanding (generous deadline)."""
    with ExitStack() as stack:
        for sim, drv in pairs:
            sim.start()
            stack.callback(sim.stop)
            stack.callback(drv.close)
            drv.start(time.monotonic())
        if ready:
            for _, drv in pairs:
                assert drv.wait_for(lambda s: s.commanding, 10.0), drv.read(0.0).detail
        yield


def pump(
    drivers: Sequence[MavlinkVehicle],
    seconds: float,
    command: VehicleCommand | Callable[[VehicleState], VehicleCommand],
    until: Callable[[list[VehicleState]], bool] | None = None,
) -> list[list[VehicleState]]:
    """The control loop at 10 Hz: read, then send, for each driver."""
    history: list[list[VehicleState]] = [[] for _ in drivers]
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        now = time.monotonic()
        states = [d.read(now) for d in drivers]
        for d, st, h in zip(drivers, states, history, strict=True):
            h.append(st)
            d.send(command(st) if callable(command) else command, now)
        if until is not None and until(states):
            break
        time.sleep(0.1)
    return history


def truth_en(sim: RoverSimulator) -> tuple[float, float]:
    frame, _ = frame_ws()
    snap = sim.snapshot()
    return frame.to_en(snap.lat, snap.lon)


EAST = VehicleCommand(velocity_en=(1.5, 0.0))


def test_reaches_guided_arms_and_follows_velocity_targets() -> None:
    sim = make_sim()
    drv = make_driver(sim)
    with running((sim, drv)):
        state = drv.read(time.monotonic())
        assert state.commanding and state.link and state.fresh and state.healthy
        assert state.mode == "GUIDED" and state.armed and not state.human_override
        snap = sim.snapshot()
        assert snap.mode == "GUIDED" and snap.armed
        # Telemetry asked for at the loop's 10 Hz (SET_MESSAGE_INTERVAL), origin at 1 Hz.
        assert snap.intervals_us[33] == 100000 and snap.intervals_us[32] == 100000
        assert snap.intervals_us[49] == 1000000
        # Standing still: the driver's EN position is the truth's, through the EKF origin.
        time.sleep(0.3)
        assert math.dist(drv.read(time.monotonic()).position_en, truth_en(sim)) < 0.03
        before = truth_en(sim)
        pump([drv], 2.0, EAST)
        moving = drv.read(time.monotonic())
        after = truth_en(sim)
        assert after[0] - before[0] > 1.2 and abs(after[1] - before[1]) < 0.3
        assert moving.velocity_en[0] > 1.2 and abs(moving.heading) < 0.2
        assert sim.snapshot().counters.get("target_velocity", 0) >= 15
        assert sim.snapshot().counters.get("target_ignored_acc", 0) == 0
        # A stop command holds the heading instead of turning to North.
        pump([drv], 2.5, STOP, until=lambda _: abs(sim.snapshot().speed) < 0.03)
        snap = sim.snapshot()
        assert abs(snap.speed) < 0.05 and abs(snap.heading_deg - 90.0) < 5.0
        time.sleep(0.3)
        assert math.dist(drv.read(time.monotonic()).position_en, truth_en(sim)) < 0.03
        t0 = time.monotonic()
    assert time.monotonic() - t0 < 1.5  # close() joined the I/O thread promptly


def test_never_arms_unless_allowed_and_waits_for_a_human() -> None:
    # The driver listens (udpin) and the simulator streams to it (udpout), as with
    # mavlink-router.
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    sim = RoverSimulator(
        SimConfig(boot_scale=QUICK, start_east_m=START[0], start_north_m=START[1]),
        udp_out=[("127.0.0.1", port)],
    )
    drv = make_driver(sim, connection=f"udpin:127.0.0.1:{port}", allow_arm=False)
    with running((sim, drv), ready=False):
        assert drv.wait_for(lambda s: s.mode == "GUIDED" and "arm" in s.detail, 10.0)
        time.sleep(0.3)
        state = drv.read(time.monotonic())
        assert state.mode == "GUIDED" and not state.armed and not state.commanding
        assert "arm" in state.detail
        assert not any(k.startswith("ack_400") for k in sim.snapshot().counters)
        pump([drv], 0.5, EAST)
        assert sim.snapshot().counters.get("target_local", 0) == 0
        sim.set_armed_from_rc(True)  # a human arms it
        hist = pump([drv], 2.5, EAST, until=lambda s: s[0].commanding)
        assert hist[0][-1].commanding
        pump([drv], 0.5, EAST)
        assert sim.snapshot().counters.get("target_velocity", 0) >= 3
        assert not any(k.startswith("ack_400") for k in sim.snapshot().counters)


def test_position_mode_follows_the_path_and_stays_in_the_workspace() -> None:
    sim = make_sim(accel_max=2.0, decel_max=2.0, initial_mode=GUIDED, armed=True)
    drv = make_driver(sim, command_mode="position")
    frame, ws = frame_ws()
    with running((sim, drv)):
        start = drv.read(time.monotonic()).position_en
        goal = (start[0] + 9.0, start[1] + 3.0)

        def towards_goal(st: VehicleState) -> VehicleCommand:
            # A planner's path: points every 0.1 s from here towards the goal.
            d = math.dist(st.position_en, goal)
            ux, uy = (
                ((goal[0] - st.position_en[0]) / d, (goal[1] - st.position_en[1]) / d)
                if d
                else (0, 0)
            )
            path = tuple(
                (st.position_en[0] + ux * min(d, 0.3 * k), st.position_en[1] + uy * min(d, 0.3 * k))
                for k in range(1, 30)
            )
            return VehicleCommand(path_en=path)

        hist = pump(
            [drv], 12.0, towards_goal, until=lambda s: math.dist(s[0].position_en, goal) < 2.5
        )
        assert math.dist(truth_en(sim), goal) < 2.5
        sent = sim.snapshot().counters.get("target_position", 0)
        # Sent only when the point moved meaningfully: far fewer than one per tick.
        assert 3 <= sent <= len(hist[0]) / 2
        # A path point beyond the workspace is clipped into it: the rover ends at the edge.
        far = VehicleCommand(path_en=((ws.width + 500.0, goal[1]),) * 20)
        hist = pump([drv], 0.3, far)
        assert hist[0][-1].commanding
        snap = sim.snapshot()
        assert snap.submode == "wp" and snap.wp_target is not None
        e_target = frame.to_en(*sim.frame().to_wgs84(*snap.wp_target))[0]
        assert e_target == pytest.approx(ws.width, abs=0.05)


def test_rc_override_stops_commanding_until_the_operator_resumes() -> None:
    sim_op, sim_auto = make_sim(), make_sim()
    drv_op = make_driver(sim_op, resume_policy="operator")
    drv_auto = make_driver(sim_auto, resume_policy="auto")
    drivers = [drv_op, drv_auto]
    with running((sim_op, drv_op), (sim_auto, drv_auto)):
        pump(drivers, 0.5, EAST)
        sim_op.set_mode_from_rc("MANUAL")
        sim_auto.set_mode_from_rc("MANUAL")
        hist = pump(drivers, 2.0, EAST, until=lambda s: all(x.human_override for x in s))
        for h in hist:
            assert h[-1].human_override and not h[-1].commanding and h[-1].mode == "MANUAL"
        sent_op = sim_op.snapshot().counters.get("rx_SET_POSITION_TARGET_LOCAL_NED", 0)
        # The driver neither sends targets nor switches back while a human has it.
        pump(drivers, 1.0, EAST)
        assert sim_op.snapshot().counters.get("rx_SET_POSITION_TARGET_LOCAL_NED", 0) == sent_op
        assert sim_op.snapshot().mode == sim_auto.snapshot().mode == "MANUAL"
        # The human hands back GUIDED: "auto" resumes, "operator" waits for the operator.
        sim_op.set_mode_from_rc("GUIDED")
        sim_auto.set_mode_from_rc("GUIDED")
        hist = pump(drivers, 2.0, EAST, until=lambda s: s[1].commanding)
        assert hist[1][-1].commanding and not hist[1][-1].human_override
        pump(drivers, 0.5, EAST)
        assert drv_op.read(time.monotonic()).human_override
        assert sim_op.snapshot().counters.get("rx_SET_POSITION_TARGET_LOCAL_NED", 0) == sent_op
        # The operator's resume; and from MANUAL the driver may then select GUIDED itself.
        sim_op.set_mode_from_rc("MANUAL")
        pump([drv_op], 1.5, EAST, until=lambda s: s[0].mode == "MANUAL")
        drv_op.request_resume(time.monotonic())
        hist = pump([drv_op], 3.0, EAST, until=lambda s: s[0].commanding)
        assert hist[0][-1].commanding and not hist[0][-1].human_override
        assert sim_op.snapshot().mode == "GUIDED"
        pump([drv_op], 0.3, EAST)
        assert sim_op.snapshot().counters["rx_SET_POSITION_TARGET_LOCAL_NED"] > sent_op


def test_link_drop_of_10_s_then_recovery() -> None:
    # Two rovers drop their radio link for 10 s at once. A: GCS failsafe off (the default):
    # it stops on the 3 s velocity timeout and the driver resumes when the link is back.
    # B: FS_GCS_ENABLE watching our sysid: it goes to HOLD, and the driver treats that as
    # someone else's decision and does not switch back.
    sim_a = make_sim()
    sim_b = make_sim(fs_gcs_enable=True, gcs_sysid=245)
    drv_a, drv_b = make_driver(sim_a), make_driver(sim_b)
    drivers = [drv_a, drv_b]
    with running((sim_a, drv_a), (sim_b, drv_b)):
        pump(drivers, 1.0, EAST)
        sim_a.drop_link(10.0)
        sim_b.drop_link(10.0)
        dropped_at = time.monotonic()
        hist = pump(drivers, 3.5, EAST, until=lambda s: not any(x.link for x in s))
        lost_after = time.monotonic() - dropped_at
        print(f"link loss detected {lost_after:.1f} s after the radio went (link_timeout_s 2)")
        # link_timeout_s is 2 s; a busy machine may notice a little late, never early.
        assert 1.5 < lost_after < 4.0
        for h in hist:
            st = h[-1]
            assert not st.link and not st.fresh and not st.healthy and not st.commanding
            assert "link lost" in st.detail and st.phase == "link_lost"
        # While the link is down, A stops by itself on the 3 s target timeout (at about 4.5 s
        # after the drop; the link stays down for 10 s). Sampled during the drop, since once
        # the link is back the driver drives it again.
        pump(drivers, 9.0, EAST, until=lambda _: abs(sim_a.snapshot().speed) < 0.05)
        assert abs(sim_a.snapshot().speed) < 0.05
        assert sim_a.snapshot().link_dropped
        assert "target not received last 3secs, stopping" in sim_a.statustexts()
        hist = pump(drivers, 12.0, EAST, until=lambda s: all(x.link for x in s))
        back_after = time.monotonic() - dropped_at
        assert 10.0 <= back_after < 14.0
        assert "GCS Failsafe" in sim_b.statustexts()
        # A: commanding again, and moving.
        hist = pump(drivers, 3.0, EAST, until=lambda s: s[0].commanding and s[1].human_override)
        assert hist[0][-1].commanding and not hist[0][-1].human_override
        pump(drivers, 2.0, EAST, until=lambda s: s[0].velocity_en[0] > 0.6)
        assert sim_a.snapshot().speed > 0.5
        # B: HOLD, human override, never set back to GUIDED by the driver.
        st_b = drv_b.read(time.monotonic())
        assert st_b.human_override and st_b.mode == "HOLD" and not st_b.commanding
        assert sim_b.snapshot().mode == "HOLD"
        assert drv_a.counters.rejected.get("link_lost") == 1


@pytest.mark.parametrize("transport", ["udp", "tcp"])
def test_stop_holds_before_the_link_closes_every_time(transport: str) -> None:
    # SIGTERM's path in the daemon: stop() then close(). The HOLD must have landed (ACKed)
    # before the socket goes, every time (real rovers: 0 of 3 without waiting for the ACK).
    runs = 4
    held = 0
    for _ in range(runs):
        if transport == "tcp":
            sim = RoverSimulator(
                SimConfig(boot_scale=QUICK, start_east_m=START[0], start_north_m=START[1]),
                tcp_listen=[("127.0.0.1", 0)],
            )
            host, port = sim.addresses[0]
            drv = make_driver(sim, connection=f"tcp:{host}:{port}")
        else:
            sim = make_sim()
            drv = make_driver(sim)
        with running((sim, drv)):
            pump([drv], 0.3, EAST)
            drv.stop(time.monotonic())
            drv.close()
            held += sim.snapshot().mode == "HOLD"
    print(f"{transport}: in HOLD before the link closed in {held} of {runs} runs")
    assert held == runs


def test_stop_keeps_asking_for_hold_through_a_link_gap_longer_than_one_try() -> None:
    # On a loaded machine the simulator answered none of three tries within 1 s (its loop
    # starved for up to 0.7 s): the HOLD is asked for again until it lands, within the budget.
    sim = make_sim()
    drv = make_driver(sim)
    with running((sim, drv)):
        pump([drv], 0.3, EAST)
        sim.drop_link(1.5)
        drv.stop(time.monotonic())
        drv.close()
        assert sim.snapshot().mode == "HOLD"
        assert sim.snapshot().counters.get("dropped_in", 0) >= 1
    assert drv.link.phase.value == "stopped"


def test_stop_done_on_a_heartbeat_in_hold_when_the_acks_are_lost(
    caplog: pytest.LogCaptureFixture,
) -> None:
    sim = make_sim()
    drv = make_driver(sim)
    with running((sim, drv)):
        pump([drv], 0.3, EAST)
        sim.mute_acks(30.0)
        caplog.set_level("INFO", logger="swarmd.vehicle.mavlink")
        drv.stop(time.monotonic())
        drv.close()
        assert sim.snapshot().mode == "HOLD"
        assert sim.snapshot().counters.get("ack_muted", 0) >= 1
    assert drv.link.phase.value == "stopped"
    text = " ".join(r.getMessage() for r in caplog.records)
    assert "HOLD seen in a HEARTBEAT" in text and "zero-velocity target" not in text


def test_autopilot_reboot_resumes_by_itself_and_is_no_override() -> None:
    sim = make_sim()
    drv = make_driver(sim)
    with running((sim, drv)):
        pump([drv], 1.5, EAST)
        sim.reboot()
        assert sim.snapshot().mode == "INITIALISING" and not sim.snapshot().armed
        hist = pump(
            [drv],
            10.0,
            EAST,
            until=lambda s: (
                drv.counters.rejected.get("autopilot_reboot", 0) == 1 and s[0].commanding
            ),
        )
        assert hist[0][-1].commanding
        assert not any(st.human_override for st in hist[0])
        assert sim.snapshot().mode == "GUIDED" and sim.snapshot().armed
        assert drv.counters.rejected.get("autopilot_reboot") == 1
        assert drv.counters.rejected.get("human_override", 0) == 0


def test_skid_steer_rover_driven_into_the_edge_recovers_within_5_s() -> None:
    # The real case (issue 16): a skid-steer rover at the north edge, the daemon commanding
    # zero speed with +-1.5 rad/s turns that flip every ~2 s; it turns at ~0.8 rad/s, so it
    # never completes a turn and sat there for minutes.
    frame, ws = frame_ws()
    _, origin_n = frame.to_en(-35.363261, 149.165230)
    sim = make_sim(
        start_north_m=ws.height - 4.0 - origin_n,
        start_heading_deg=0.0,
        initial_mode=GUIDED,
        armed=True,
    )
    drv = make_driver(sim)
    with running((sim, drv)):
        # Full speed north, into the edge (the unicycle controller's speed + turn rate).
        pump([drv], 4.0, VehicleCommand(velocity_en=(0.0, 1.5), yaw_rate=0.0))
        north_at_edge = truth_en(sim)[1]
        assert north_at_edge <= ws.height  # the braking margin kept it in the field
        t0 = time.monotonic()

        def dither(_: VehicleState) -> VehicleCommand:
            flip = 1.0 if int((time.monotonic() - t0) / 2.0) % 2 == 0 else -1.0
            return VehicleCommand(velocity_en=(0.0, 0.0), yaw_rate=1.5 * flip)

        pump([drv], 8.0, dither, until=lambda _: truth_en(sim)[1] < north_at_edge - 0.5)
        recovered_after = time.monotonic() - t0
        print(f"edge recovery on the skid-steer rover simulator: {recovered_after:.1f} s", end=" ")
        model = drv.link.targets.tracker.model
        print(
            f"(after the dithering commands start; watchdog {model.watchdog_s:g} s, "
            f"{model.edge_watchdog_s:g} s when only turning at an edge)"
        )
        assert truth_en(sim)[1] < north_at_edge - 0.5
        # Recovered, not stuck (the real rover sat for 170 s). The 5 s is a wall-clock
        # figure, printed above (1.4-2.7 s measured at load ~30, notes/h-mav-round3.md; 6.3 s
        # on a starved machine before the edge watchdog), so the test allows 2x.
        assert recovered_after < 10.0
        assert 0.0 <= truth_en(sim)[1] <= ws.height


def test_fence_uploaded_enabled_verified_refreshed_and_enforced() -> None:
    sim = make_sim()
    drv = make_driver(sim)
    with running((sim, drv)):
        assert drv.wait_for(lambda _: drv.fence_status()[0] == "verified", 10.0)
        took = drv.fence_status()[1]
        assert took is not None
        print(f"fence upload + params + read-back (4 vertices): {took:.2f} s")
        assert [int(it.command) for it in sim.fence.items] == [5001] * 4
        assert sim.fence.params == {"FENCE_ENABLE": 1.0, "FENCE_TYPE": 4.0, "FENCE_ACTION": 2.0}
        frame, ws = frame_ws()
        corners = [frame.to_en(it.x / 1e7, it.y / 1e7) for it in sim.fence.items]
        assert (
            max(
                math.dist(c, w)
                for c, w in zip(
                    corners,
                    [(0, 0), (ws.width, 0), (ws.width, ws.height), (0, ws.height)],
                    strict=True,
                )
            )
            < 0.05
        )
        # An obstacle 3 m ahead (east) of the rover: the set changed, so upload again.
        here = drv.read(time.monotonic()).position_en
        box = [
            (here[0] + 3, here[1] - 2),
            (here[0] + 6, here[1] - 2),
            (here[0] + 6, here[1] + 2),
            (here[0] + 3, here[1] + 2),
        ]
        assert drv.set_exclusion_zones([box])
        assert not drv.set_exclusion_zones([box])  # unchanged: nothing to do
        assert drv.wait_for(
            lambda _: drv.fence_status()[0] == "verified" and len(sim.fence.items) == 8, 10.0
        )
        print(f"fence refresh (8 vertices): {drv.fence_status()[1]:.2f} s")
        assert [int(it.command) for it in sim.fence.items[4:]] == [5002] * 4
        # Driven into it, the autopilot holds by itself.
        pump([drv], 8.0, EAST, until=lambda _: sim.snapshot().mode == "HOLD")
        assert sim.snapshot().mode == "HOLD"
        assert "Fence Breached" in sim.statustexts()
        assert truth_en(sim)[0] - here[0] < 4.5
        # The fence's HOLD reads as a fence breach (FENCE_STATUS), never a human override.
        assert drv.wait_for(lambda s: s.phase == "fence_breach", 5.0), drv.read(0.0).detail
        held = drv.read(time.monotonic())
        assert not held.human_override and not held.commanding and "fence breach" in held.detail
        assert drv.link.counters.rejected.get("human_override", 0) == 0
        with pytest.raises(ValueError, match="3 vertices"):
            drv.set_exclusion_zones([[(0.0, 0.0), (1.0, 1.0)]])


def test_a_refused_exclusion_upload_keeps_the_workspace_fence() -> None:
    # The autopilot's storage takes 10 items: the workspace (4) and one box (4) fit, two
    # boxes do not. The refused upload falls back to the workspace alone, verified.
    sim = make_sim(fence_max_items=10)
    drv = make_driver(sim)
    with running((sim, drv)):
        assert drv.wait_for(lambda _: drv.fence_status()[0] == "verified", 10.0)
        here = drv.read(time.monotonic()).position_en

        def box(dx: float) -> list[tuple[float, float]]:
            e, n = here[0] + dx, here[1]
            return [(e, n - 2), (e + 2, n - 2), (e + 2, n + 2), (e, n + 2)]

        assert drv.set_exclusion_zones([box(3.0)])
        assert drv.wait_for(
            lambda _: drv.fence_status()[0] == "verified" and len(sim.fence.items) == 8, 10.0
        )
        assert drv.set_exclusion_zones([box(3.0), box(8.0)])
        assert drv.wait_for(
            lambda _: (
                drv.counters.rejected.get("fence_refused", 0) >= 1
                and drv.fence_status()[0] == "verified"
            ),
            10.0,
        ), drv.fence_status()
        assert [int(it.command) for it in sim.fence.items] == [5001] * 4
        assert sim.fence.params["FENCE_ENABLE"] == 1.0
        assert drv.link.fence.exclusions_dropped == 2
        # The same set again changes nothing (no upload loop); a smaller one fits again.
        assert not drv.set_exclusion_zones([box(3.0), box(8.0)])
        assert drv.set_exclusion_zones([box(8.0)])
        assert drv.wait_for(
            lambda _: drv.fence_status()[0] == "verified" and len(sim.fence.items) == 8, 10.0
        )
        assert drv.link.fence.exclusions_dropped == 0


def test_exclusions_past_the_point_bound_are_left_out_and_counted() -> None:
    sim = make_sim()
    drv = make_driver(sim, fence_max_points=12)
    with running((sim, drv)):
        here = drv.read(time.monotonic()).position_en
        boxes = [
            [(here[0] + d, here[1]), (here[0] + d + 1, here[1]), (here[0] + d + 1, here[1] + 1)]
            for d in (3.0, 6.0, 9.0)
        ]
        drv.set_exclusion_zones(boxes)
        # 4 + 3 + 3 = 10 fit under 12; the third triangle would make 13.
        assert drv.wait_for(
            lambda _: drv.fence_status()[0] == "verified" and len(sim.fence.items) == 10, 10.0
        )
        assert drv.link.fence.exclusions_dropped == 1
        assert drv.counters.rejected.get("fence_exclusions_dropped", 0) == 1
        assert drv.counters.rejected.get("fence_refused", 0) == 0


def test_garbage_and_other_systems_are_counted_and_ignored() -> None:
    sim = make_sim(initial_mode=GUIDED, armed=True)
    drv = make_driver(sim)
    with running((sim, drv)):
        time.sleep(0.3)
        where = drv.read(time.monotonic()).position_en
        other = mav.MAVLink(None, srcSystem=2, srcComponent=1)
        sim.inject_raw(b"\x00\x01 no mavlink here \xff" * 4)
        frame = bytearray(other.heartbeat_encode(10, 3, 0, 0, 4).pack(other))
        frame[-1] ^= 0x5A  # bad CRC
        sim.inject_raw(bytes(frame))
        # Another rover (sysid 2) far away, a gimbal and a GCS on the link.
        sim.inject_message(mav.MAVLink_heartbeat_message(10, 3, 129, 0, 4, 3), 2, 1)
        sim.inject_message(
            mav.MAVLink_global_position_int_message(0, -353000000, 1491000000, 0, 0, 0, 0, 0, 0),
            2,
            1,
        )
        sim.inject_message(mav.MAVLink_heartbeat_message(26, 8, 0, 0, 4, 3), 1, 154)
        sim.inject_message(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), 255, 190)
        # Our autopilot's own sysid/compid, but a NaN position.
        sim.inject_message(
            mav.MAVLink_local_position_ned_message(0, math.nan, 1.0, 0.0, 0.0, 0.0, 0.0), 1, 1
        )
        hist = pump([drv], 1.0, EAST)
        counts = drv.counters.rejected
        assert counts.get("bad_data", 0) >= 1
        assert counts.get("bad_crc", 0) == 1
        assert counts.get("other_system", 0) >= 3
        assert counts.get("other_component", 0) >= 1
        assert counts.get("nan_field", 0) == 1
        for st in hist[0]:
            assert st.commanding and st.link
            assert math.dist(st.position_en, where) < 3.0


def test_velocity_is_cut_at_the_workspace_edge() -> None:
    frame, ws = frame_ws()
    origin_e, _ = frame.to_en(-35.363261, 149.165230)
    # Start 2 m inside the east edge; a horizon long enough for the rover's braking.
    sim = make_sim(start_east_m=ws.width - 2.0 - origin_e, initial_mode=GUIDED, armed=True)
    drv = make_driver(sim, boundary_horizon_s=1.0)
    with running((sim, drv)):
        assert ws.width - drv.read(time.monotonic()).position_en[0] == pytest.approx(2.0, abs=0.1)
        pump([drv], 2.5, EAST)
        edge = truth_en(sim)
        # Speed towards the edge is cut to what stops edge_margin_m short at the braking
        # limit: it eases in without crossing (the watchdog may then back it off a little).
        assert ws.width - 4.0 < edge[0] <= ws.width
        # Held at the edge with nowhere to go, the watchdog may have backed it off already;
        # what follows must not need it.
        recoveries = drv.link.targets.tracker.recoveries
        # Along the edge is still allowed: the component into it is cut, the rover turns in
        # place to North (~2 s at ~0.8 rad/s; turning towards the target counts as progress,
        # so the watchdog leaves it alone) and slides north, inside the field.
        pump(
            [drv],
            8.0,
            VehicleCommand(velocity_en=(1.5, 1.0)),
            until=lambda _: truth_en(sim)[1] - edge[1] > 1.0,
        )
        slid = truth_en(sim)
        assert slid[1] - edge[1] > 1.0 and slid[0] <= ws.width
        assert drv.link.targets.tracker.recoveries == recoveries


def test_stop_hold_and_zero_velocity_and_driving_again() -> None:
    sim_hold = RoverSimulator(
        SimConfig(boot_scale=QUICK, start_east_m=START[0], start_north_m=START[1]),
        tcp_listen=[("127.0.0.1", 0)],
    )
    host, port = sim_hold.addresses[0]
    drv_hold = make_driver(sim_hold, connection=f"tcp:{host}:{port}")
    sim_zero = make_sim()
    drv_zero = make_driver(sim_zero, stop_action="zero_velocity")
    with running((sim_hold, drv_hold), (sim_zero, drv_zero)):
        pump([drv_hold, drv_zero], 1.0, EAST)
        drv_hold.stop(time.monotonic())
        drv_zero.stop(time.monotonic())
        time.sleep(0.5)
        assert sim_hold.snapshot().mode == "HOLD"
        assert sim_zero.snapshot().mode == "GUIDED"
        for drv in (drv_hold, drv_zero):
            st = drv.read(time.monotonic())
            assert not st.commanding and not st.human_override and "stopped" in st.detail
        time.sleep(1.0)
        assert abs(sim_hold.snapshot().speed) < 0.1 and abs(sim_zero.snapshot().speed) < 0.1
        # Driving again undoes our own HOLD.
        hist = pump([drv_hold], 4.0, EAST, until=lambda s: s[0].commanding)
        assert hist[0][-1].commanding and sim_hold.snapshot().mode == "GUIDED"


def test_no_autopilot_is_a_state_logged_once_then_it_connects(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # Robots boot in any order: the driver starts before its autopilot, says so in its
    # state (and once in the log), and takes the autopilot when it comes.
    tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    tcp.bind(("127.0.0.1", 0))
    port = tcp.getsockname()[1]
    tcp.close()
    frame, ws = frame_ws()
    drv = MavlinkVehicle(
        MavlinkConfig(connection=f"tcp:127.0.0.1:{port}", connect_timeout_s=0.3, allow_arm=True),
        frame,
        ws,
    )
    t0 = time.monotonic()
    caplog.set_level("WARNING", logger="swarmd.vehicle.mavlink")
    drv.start(t0)
    assert time.monotonic() - t0 < 0.5  # start never waits for the autopilot
    try:
        time.sleep(1.0)
        state = drv.read(time.monotonic())
        assert state.phase == "waiting_for_autopilot"
        assert (
            not state.link and not state.commanding and "waiting for an autopilot" in state.detail
        )
        drv.send(EAST, time.monotonic())  # never raises, nothing to send to
        warnings = [r for r in caplog.records if "no autopilot HEARTBEAT" in r.getMessage()]
        assert len(warnings) == 1
        sim = RoverSimulator(
            SimConfig(boot_scale=QUICK, start_east_m=START[0], start_north_m=START[1]),
            tcp_listen=[("127.0.0.1", port)],
        )
        with sim:
            assert drv.wait_for(lambda s: s.commanding, 10.0), drv.read(0.0).detail
            assert drv.read(time.monotonic()).phase == "active"
    finally:
        drv.close()
    assert len([r for r in caplog.records if "no autopilot HEARTBEAT" in r.getMessage()]) == 1


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("connection", "udp:nowhere"),
        ("connection", "tcp:host:99999"),
        ("source_system", 0),
        ("resume_policy", "sometimes"),
        ("reboot_policy", "never"),
        ("telemetry_hz", 0),
        ("unknown_field", 1),
    ],
)
def test_config_rejects_bad_values(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        MavlinkConfig(**{field: value})


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("udpin:0.0.0.0:14550", Connection("udpin", "0.0.0.0", 14550)),
        ("udp:127.0.0.1:14550", Connection("udpin", "127.0.0.1", 14550)),
        ("udpout:10.0.0.2:14550", Connection("udpout", "10.0.0.2", 14550)),
        ("tcp:127.0.0.1:5760", Connection("tcp", "127.0.0.1", 5760)),
        ("tcpin:0.0.0.0:5760", Connection("tcpin", "0.0.0.0", 5760)),
        ("udp://:14540", Connection("udpin", "0.0.0.0", 14540)),
        ("udpout://192.168.1.5:14550", Connection("udpout", "192.168.1.5", 14550)),
        ("tcp://sitl.local:5770", Connection("tcp", "sitl.local", 5770)),
        ("/dev/ttyTHS1:921600", Connection("serial", device="/dev/ttyTHS1", baud=921600)),
        ("/dev/ttyUSB0,57600", Connection("serial", device="/dev/ttyUSB0", baud=57600)),
        ("serial:/dev/ttyUSB0:57600", Connection("serial", device="/dev/ttyUSB0", baud=57600)),
        ("serial:///dev/ttyACM0:115200", Connection("serial", device="/dev/ttyACM0", baud=115200)),
        ("/dev/ttyACM0", Connection("serial", device="/dev/ttyACM0", baud=57600)),
        (
            "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0",
            Connection(
                "serial", device="/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0", baud=57600
            ),
        ),
    ],
)
def test_connection_strings_users_paste(text: str, expected: Connection) -> None:
    assert parse_connection(text, baud=57600) == expected
    assert MavlinkConfig(connection=text, baud=57600).endpoint() == expected


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("", "empty"),
        ("udp:nowhere", "missing :PORT"),
        ("tcp:host:99999", "port must be 1..65535"),
        ("tcp::5760", "needs a HOST"),
        ("udpout://:14550", "needs a HOST"),
        ("http://example.com:80", "unknown scheme 'http'"),
        ("COM3", "not a form we know"),
        ("127.0.0.1:14550", "not a form we know"),
        ("serial:ttyUSB0", "device path"),
        ("/dev/ttyUSB0:100", "baud must be >= 300"),
        ("tcp:bad host:5760", "bad host"),
    ],
)
def test_bad_connection_strings_say_what_is_wrong(text: str, why: str) -> None:
    with pytest.raises(ValueError, match=why):
        parse_connection(text)


def test_serial_link_over_a_pseudo_terminal() -> None:
    sim = RoverSimulator(
        SimConfig(
            boot_scale=QUICK,
            start_east_m=START[0],
            start_north_m=START[1],
            start_heading_deg=90.0,
        ),
        serial_pty=True,
    )
    drv = make_driver(sim, connection=f"serial:{sim.serial_device}:921600")
    with running((sim, drv)):
        before = truth_en(sim)
        pump([drv], 2.0, EAST)
        assert truth_en(sim)[0] - before[0] > 1.0
        assert sim.snapshot().counters.get("target_velocity", 0) >= 10
        drv.stop(time.monotonic())
        drv.close()
        assert sim.snapshot().mode == "HOLD"


def test_tcpin_link_the_autopilot_connects_to_us() -> None:
    probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    frame, ws = frame_ws()
    drv = MavlinkVehicle(MavlinkConfig(connection=f"tcpin:127.0.0.1:{port}"), frame, ws)
    drv.start(time.monotonic())
    autopilot = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=5.0) as conn:
            conn.sendall(bytes(autopilot.heartbeat_encode(10, 3, 0, 0, 3).pack(autopilot)))
            assert drv.wait_for(lambda s: s.phase == "setup", 10.0), drv.read(0.0).detail
            # We are heard too: our HEARTBEAT and the telemetry requests come back.
            conn.settimeout(5.0)
            kinds: set[str] = set()
            deadline = time.monotonic() + 5.0
            while not {"HEARTBEAT", "COMMAND_LONG"} <= kinds and time.monotonic() < deadline:
                for msg in parser.parse_buffer(conn.recv(4096)) or []:
                    kinds.add(msg.get_type())
            assert {"HEARTBEAT", "COMMAND_LONG"} <= kinds
    finally:
        drv.close()


def test_config_accepts_the_documented_connections() -> None:
    for c in (
        "udpin:0.0.0.0:14550",
        "udpout:10.0.0.2:14550",
        "tcp:127.0.0.1:5760",
        "/dev/ttyACM0",
        "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0",
    ):
        assert MavlinkConfig(connection=c).connection == c
    cfg = MavlinkConfig()
    assert (cfg.source_system, cfg.source_component, cfg.target_system) == (245, 191, None)
    assert (cfg.allow_arm, cfg.allow_mode_change, cfg.stop_action) == (False, True, "hold")
