"""`swarmctl console` end to end (issue #7): three real daemons on loopback, the console as its
own process with its own Zenoh session, and a real headless Chromium driving the page by touch
and mouse.

Needs Debian's `chromium` and the PyPI `playwright` package (never `playwright install`: the
browser is the system's). Without them the browser tests skip, except under CI=true where they
fail. The screenshot lands in the test's tmp dir and is copied to runs/console.png.
"""

from __future__ import annotations

import itertools
import json
import os
import queue
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fleet_support import Fleet, Observer, connect_args, observed

slow = pytest.mark.slow
SWARM = "t7"
AGENTS = ["c1", "c2", "c3"]
OPERATOR = "tablet"
# Not SWARMD_*: the daemons read those as config overrides.
CHROMIUM = os.environ.get("CONSOLE_TEST_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
ARTIFACT = Path(__file__).resolve().parents[2] / "runs" / "console.png"


def _need_browser() -> None:
    reason = None
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        reason = "the 'playwright' Python package is not installed (pip install playwright)"
    if reason is None and not os.access(CHROMIUM, os.X_OK):
        reason = f"no Chromium at {CHROMIUM} (apt-get install chromium)"
    if reason is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"{reason}; the console's browser tests must run under CI=true")
        pytest.skip(reason)


# -- fixtures ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def swarm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Fleet, Observer]]:
    fleet = Fleet(tmp_path_factory.mktemp("console-fleet"), SWARM, AGENTS)
    with observed(fleet) as observer:
        yield fleet, observer


class Console:
    def __init__(self, process: subprocess.Popen[str], url: str, log: Path) -> None:
        self.process = process
        self.url = url
        self.log = log

    def get(self, path: str) -> Any:
        with urllib.request.urlopen(self.url + path.lstrip("/"), timeout=5) as response:
            return json.loads(response.read())

    def post(
        self,
        path: str,
        body: bytes,
        content_type: str = "application/json",
        headers: dict[str, str] | None = None,
    ) -> tuple[int, dict[str, Any]]:
        request = urllib.request.Request(
            self.url + path.lstrip("/"),
            data=body,
            method="POST",
            headers={"Content-Type": content_type, **(headers or {})},
        )
        try:
            with urllib.request.urlopen(request, timeout=5) as response:
                return response.status, json.loads(response.read())
        except urllib.error.HTTPError as err:
            return err.code, json.loads(err.read() or b"{}")

    def book(self) -> dict[str, Any]:
        return dict(self.get("/api/state")["book"])


@pytest.fixture(scope="module")
def console(
    swarm: tuple[Fleet, Observer], tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Console]:
    fleet, _ = swarm
    log = tmp_path_factory.mktemp("console") / "console.log"
    args = [
        sys.executable,
        "-m",
        "tools.console",
        "--port",
        "0",
        "--swarm",
        SWARM,
        "--operator",
        OPERATOR,
    ]
    for endpoint in fleet.endpoints:
        args += ["--connect", endpoint]
    with log.open("w") as err:
        process = subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
    lines: queue.Queue[str] = queue.Queue()

    def read() -> None:
        assert process.stdout is not None
        for line in process.stdout:
            lines.put(line)

    threading.Thread(target=read, daemon=True).start()
    try:
        url = None
        deadline = time.monotonic() + 20
        while url is None and time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.5)
            except queue.Empty:
                assert process.poll() is None, f"the console exited: {log.read_text()}"
                continue
            if " at http://" in line:
                url = line.split(" at ", 1)[1].split()[0]
        assert url is not None, f"the console did not start: {log.read_text()}"
        running = Console(process, url, log)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            if len(running.get("/healthz")["agents"]) == 3:
                break
            time.sleep(0.2)
        else:
            raise AssertionError(f"the console never saw 3 agents: {log.read_text()}")
        yield running
    finally:
        process.terminate()
        try:
            code = process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            code = process.wait()
        assert code == 0, f"console exit code {code}: {log.read_text()[-3000:]}"
        assert "Traceback" not in log.read_text(), log.read_text()[-3000:]


@pytest.fixture(scope="module")
def page(request: pytest.FixtureRequest) -> Iterator[Any]:
    _need_browser()  # before starting any daemon
    console: Console = request.getfixturevalue("console")
    from playwright.sync_api import sync_playwright

    problems: list[str] = []
    with sync_playwright() as playwright, tempfile.TemporaryDirectory() as profile:
        context = playwright.chromium.launch_persistent_context(
            profile,
            executable_path=CHROMIUM,
            headless=True,
            args=CHROMIUM_ARGS,
            viewport={"width": 1180, "height": 820},  # a 10-11" tablet, landscape
            device_scale_factor=1,
            has_touch=True,
        )
        try:
            tab = context.new_page()
            tab.on("pageerror", lambda err: problems.append(f"page error: {err}"))
            tab.on(
                "console",
                lambda m: (
                    problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None
                ),
            )
            tab.goto(console.url)
            tab.wait_for_selector("body[data-ready='1'][data-agents='3']", timeout=15000)
            yield tab
        finally:
            context.close()
    assert not problems, problems


def client_point(page: Any, x: float, y: float) -> tuple[float, float]:
    px, py = page.evaluate("([x, y]) => swarmConsole.toClient(x, y)", [x, y])
    return float(px), float(py)


def touch_drag(page: Any, points: list[tuple[float, float]]) -> None:
    """A finger drawn through workspace points, as real touch events (pointerType touch)."""
    cdp = page.context.new_cdp_session(page)
    try:
        screen = [client_point(page, x, y) for x, y in points]
        x, y = screen[0]
        cdp.send(
            "Input.dispatchTouchEvent", {"type": "touchStart", "touchPoints": [{"x": x, "y": y}]}
        )
        for (x0, y0), (x1, y1) in itertools.pairwise(screen):
            for step in range(1, 9):
                t = step / 8
                cdp.send(
                    "Input.dispatchTouchEvent",
                    {
                        "type": "touchMove",
                        "touchPoints": [{"x": x0 + (x1 - x0) * t, "y": y0 + (y1 - y0) * t}],
                    },
                )
        cdp.send("Input.dispatchTouchEvent", {"type": "touchEnd", "touchPoints": []})
    finally:
        cdp.detach()


def agent_rows(page: Any) -> dict[str, tuple[float, float]]:
    rows = page.eval_on_selector_all(
        "#agents li.agent", "els => els.map(e => [e.dataset.agent, e.dataset.x, e.dataset.y])"
    )
    return {name: (float(x), float(y)) for name, x, y in rows}


# -- tests -------------------------------------------------------------------------------------


@slow
def test_page_shows_the_agents_moving(page: Any) -> None:
    first = agent_rows(page)
    assert sorted(first) == AGENTS
    time.sleep(1.5)
    second = agent_rows(page)
    moved = [a for a in AGENTS if first[a] != second[a]]
    assert moved == AGENTS, f"positions did not change: {first} -> {second}"
    assert "3 agents · 3 live · 3 healthy" in page.inner_text("#agents-chip")
    assert page.inner_text("#link-chip") == "live"
    connected = page.inner_text("#connected")
    assert "c1, c2, c3" in connected


@slow
def test_trails_carry_their_age_for_the_page_to_fade(console: Console) -> None:
    # The page draws the last TRAIL_SECONDS of each trail, fading by age: the server's
    # trails say how old each point is, oldest first.
    trails = console.get("/api/state")["trails"]
    assert sorted(trails) == AGENTS
    for name, points in trails.items():
        assert len(points) >= 2, name
        ages = [p[2] for p in points]
        assert all(len(p) == 3 for p in points) and min(ages) >= 0
        assert ages == sorted(ages, reverse=True), f"{name}: not oldest first"
    from tools.console.server import static_file

    assert b"const TRAIL_SECONDS = 60;" in static_file("console.js")


@slow
def test_bad_requests_are_refused_with_a_clear_message(console: Console) -> None:
    code, body = console.post("/api/command", b"{not json")
    assert code == 400 and body["error"].startswith("bad JSON")
    region = {"action": "set", "regions": [{"points": [[0.2, 0.2], [1.5, 0.2]]}]}
    code, body = console.post("/api/command", json.dumps(region).encode())
    assert code == 400 and "outside the workspace" in body["error"], body
    code, body = console.post("/api/command", b'{"regions": [{"polygon": [[0.1, 0.1]]}]}')
    assert code == 400 and "at least 3 vertices" in body["error"], body
    code, body = console.post("/api/event", b'{"kind": "ee", "x": NaN, "y": 0.5}')
    assert code == 400 and "NaN" in body["error"], body
    code, body = console.post("/api/event", b'{"kind": "xx", "x": 0.5, "y": 0.5}')
    assert code == 400 and "kind must be" in body["error"], body
    code, body = console.post("/api/event", b'{"kind": "ee", "x": -0.1, "y": 0.5}')
    assert code == 400 and "outside the workspace" in body["error"], body
    code, body = console.post("/api/event", b"[1, 2]")
    assert code == 400 and "JSON object" in body["error"], body
    code, body = console.post("/api/event/revise", b'{"id": "nope", "action": "clear"}')
    assert code == 404 and "unknown event id" in body["error"], body
    code, body = console.post("/api/preview", b'{"regions": [], "role": "pilot"}')
    assert code == 400 and "role must be" in body["error"], body
    code, body = console.post("/api/command", b"{}", content_type="text/plain")
    assert code == 415, body
    code, body = console.post("/api/nothing", b"{}")
    assert code == 404, body
    code, body = console.post("/api/command", b"{}", headers={"Host": "evil.example:80"})
    assert code == 403, body
    too_many = {"regions": [{"points": [[0.5, 0.5]] * 5000}]}
    code, body = console.post("/api/command", json.dumps(too_many).encode())
    assert code == 400 and "at most 4096" in body["error"], body
    rng = np.random.default_rng(7)
    shapes: list[Any] = [None, 1, "x", [], {}, [[0.1, 0.2]], {"points": 3}, [1e400], -1, True]
    for _ in range(60):  # random junk: always a 4xx, never a crash
        body = {
            str(k): shapes[int(rng.integers(len(shapes)))]
            for k in rng.choice(["action", "regions", "kind", "x", "y", "weight", "id", "zz"], 3)
        }
        path = str(rng.choice(["/api/command", "/api/event", "/api/preview", "/api/event/revise"]))
        if body.get("action") == "clear":
            body["action"] = "set"  # the one valid junk body would clear a real command
        code, answer = console.post(path, json.dumps(body).encode())
        assert 400 <= code < 500 and answer.get("error"), (path, body, code, answer)
    # Nothing was sent, and the server is still there.
    assert console.book()["commands"] == [] and console.book()["events"] == []
    assert len(console.get("/healthz")["agents"]) == 3


@slow
def test_shading_and_sending_a_region_reshapes_every_daemon(
    page: Any, console: Console, swarm: tuple[Fleet, Observer]
) -> None:
    fleet, observer = swarm
    before = {a: s.phi_revision for a, s in observer.fresh().items()}
    page.click("[data-tool=shade]")
    touch_drag(page, [(0.12, 0.15), (0.3, 0.22), (0.42, 0.4), (0.48, 0.18)])
    draft = page.evaluate("swarmConsole.draft()")
    assert draft["cells"] > 100, draft
    page.click("#btn-preview")
    page.wait_for_function("() => swarmConsole.layer() === 'preview'", timeout=5000)
    page.click("#btn-send")
    page.wait_for_function("() => swarmConsole.draft().cells === 0", timeout=5000)
    commands = console.book()["commands"]
    assert [c["operator"] for c in commands] == [OPERATOR]
    command_id = commands[0]["id"]
    regions = commands[0]["regions"]
    assert len(regions) == 1 and len(regions[0]["points"]) == draft["cells"]
    observer.wait_for(
        lambda s: all(
            s[a].command_id == command_id and s[a].phi_revision > before[a] for a in AGENTS
        ),
        20.0,
        "every daemon to take the shaded region",
        fleet,
    )
    page.wait_for_selector(f"#commands li[data-command='{command_id}']", timeout=5000)


@slow
def test_a_drill_ee_reaches_every_daemon(
    page: Any, console: Console, swarm: tuple[Fleet, Observer]
) -> None:
    fleet, observer = swarm
    before = {a: s.events_known for a, s in observer.fresh().items()}
    page.click("[data-tool=ee]")
    page.touchscreen.tap(*client_point(page, 0.75, 0.3))
    observer.wait_for(
        lambda s: all(s[a].events_known > before[a] for a in AGENTS),
        20.0,
        "every daemon to know the drill EE",
        fleet,
    )
    events = console.book()["events"]
    assert len(events) == 1 and events[0]["kind"] == "ee" and events[0]["origin"] == OPERATOR
    assert abs(events[0]["x"] - 0.75) < 0.01 and abs(events[0]["y"] - 0.3) < 0.01
    page.wait_for_selector(f"#events li[data-event='{events[0]['id']}']", timeout=5000)


@slow
def test_a_polygon_closes_on_double_tap_and_previews(page: Any) -> None:
    page.click("[data-tool=polygon]")
    for x, y in [(0.6, 0.62), (0.88, 0.66), (0.84, 0.9)]:
        page.touchscreen.tap(*client_point(page, x, y))
        time.sleep(0.5)  # separate taps, not a double-tap
    last = client_point(page, 0.62, 0.86)
    page.touchscreen.tap(*last)
    time.sleep(0.1)
    page.touchscreen.tap(*last)
    assert page.evaluate("swarmConsole.draft()") == {"cells": 0, "polygons": 1, "open": 0}
    page.click("#btn-preview")
    page.wait_for_function("() => swarmConsole.layer() === 'preview'", timeout=5000)
    page.click("[data-tool=view]")


@slow
def test_screenshot_shows_a_real_console(page: Any, console: Console, tmp_path: Path) -> None:
    page.click("#layer-seg [data-layer=target]")
    time.sleep(1.2)  # a couple of state ticks: trails and heat maps drawn
    page.wait_for_function(
        "() => !document.querySelector('#toast').classList.contains('show')", timeout=8000
    )
    agents = {a["name"]: a for a in console.get("/api/state")["state"]["agents"]}
    box = page.locator("#map").bounding_box()
    assert box is not None
    shot = tmp_path / "console.png"
    page.screenshot(path=str(shot))
    ARTIFACT.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(shot, ARTIFACT)

    import matplotlib.image

    pixels = np.asarray(matplotlib.image.imread(str(shot)))[..., :3]
    if pixels.dtype != np.uint8:
        pixels = np.round(pixels * 255).astype(np.int16)
    pixels = pixels.astype(np.int16)
    assert pixels.shape[:2] == (820, 1180)
    assert pixels.std() > 20, "the screenshot is nearly uniform"
    colours = np.unique(pixels.reshape(-1, 3), axis=0)
    assert len(colours) > 1000, f"only {len(colours)} colours in the screenshot"
    # the workspace rectangle on the map (the toolbar and the overlays lie outside it)
    left, top = client_point(page, 0.0, 1.0)
    right, bottom = client_point(page, 1.0, 0.0)
    assert box["x"] <= left < right <= box["x"] + box["width"]
    stage = pixels[int(top) + 2 : int(bottom) - 2, int(left) + 2 : int(right) - 2]
    for name, agent in agents.items():
        rgb = np.array([int(agent["color"][i : i + 2], 16) for i in (1, 3, 5)])
        close = np.all(np.abs(stage - rgb) <= 12, axis=-1).sum()
        assert close >= 60, f"{name}'s colour {agent['color']} barely shows ({close} px)"
    # the shaded region's amber outline and the EE's green marker are on the map too
    for what, colour in (("EE marker", (0x00, 0xE6, 0x76)), ("region", (0x22, 0xD3, 0xEE))):
        close = np.all(np.abs(stage - np.array(colour)) <= 12, axis=-1).sum()
        assert close >= 30, f"no {what} on the map ({close} px)"


@slow
def test_clearing_my_regions_reaches_every_daemon(page: Any, swarm: tuple[Fleet, Observer]) -> None:
    fleet, observer = swarm
    page.click("#btn-discard")
    page.click("#btn-clear")
    page.click("#btn-clear")  # a second tap confirms
    observer.wait_for(
        lambda s: all(s[a].command_id is None for a in AGENTS),
        20.0,
        "every daemon to drop the region",
        fleet,
    )


# -- without a swarm -------------------------------------------------------------------------


def _settings() -> Any:
    from tools.ops.client import client_settings

    return client_settings(None, "s", ["tcp/127.0.0.1:9"], "op")


def test_heat_grids_travel_as_scaled_bytes() -> None:
    from tools.console.render import encode_grid

    values = np.outer(np.linspace(0, 2, 5), np.ones(3))  # (G1=5, G2=3), peak 2 on x = max
    encoded = encode_grid(values)
    assert (encoded["w"], encoded["h"], encoded["max"]) == (5, 3, 2.0)
    import base64

    raw = np.frombuffer(base64.b64decode(encoded["data"]), dtype=np.uint8).reshape(3, 5)
    assert raw[0].tolist() == [0, 64, 128, 191, 255]  # rows of constant y, x along each row
    flat = encode_grid(np.full((4, 4), 3.0))  # a flat map reads as middling, not as all peak
    assert flat["max"] == 6.0 and set(base64.b64decode(flat["data"])) == {128}
    assert encode_grid(np.full((2, 2), np.nan))["max"] == 0.0


def test_the_preview_is_the_daemons_phi() -> None:
    from agents.basis import CosineBasis
    from agents.roles import DEFAULT_ROLES
    from protocol.models import Event
    from swarmd.core import event_spec, region_specs
    from tools.console import actions
    from tools.console.render import target_grid

    settings = _settings()
    body = {
        "regions": [
            {"points": [[0.105, 0.205], [0.115, 0.205]]},
            {"polygon": [[0.5, 0.5], [0.9, 0.5], [0.7, 0.9]]},
        ]
    }
    regions = actions.regions_of(settings, body, required=True)
    command = actions.new_command(settings, "set", regions, 2.0, 3)
    assert command.id == "op-3" and command.revision == 3
    event = Event(
        id="e1", kind="ee", status="active", position=(0.3, 0.7), origin="op", time=1.0, revision=0
    )
    basis = CosineBasis(10, settings.workspace.lengths)
    grid = target_grid(basis, DEFAULT_ROLES["explorer"], [event], [command])
    from agents.roles import compose_target

    phik = compose_target(
        DEFAULT_ROLES["explorer"], [event_spec(event)], region_specs(command)
    ).coefficients(basis)
    # the region groups agree exactly on the raster; the Gaussian one to the grid's accuracy
    assert np.abs(basis.project(grid) - phik).max() < 2e-3


def test_request_checks_name_the_field() -> None:
    from tools.console.actions import RequestError, new_event, regions_of

    settings = _settings()
    cases: list[tuple[dict[str, Any], str]] = [
        ({"regions": "x"}, "regions must be a list"),
        ({"regions": [{"points": [[0.1, 0.1]], "polygon": [[0, 0]] * 3}]}, "exactly one of"),
        ({"regions": [{"points": [[0.1, True]]}]}, "coordinates must be numbers"),
        ({"regions": [{"points": [[0.1, 0.2, 0.3]]}]}, "a point must be [x, y]"),
        ({"regions": [{"polygon": [[0.1, 0.1], [0.2, 0.1], [0.1, 0.1]]}]}, "at least 3 vertices"),
        ({"regions": [{"points": [[0.1, 2.0]]}]}, "outside the workspace"),
        ({"regions": [{"blob": 1}]}, "unknown field 'blob'"),
        ({"regions": []}, "no region given"),
    ]
    for body, message in cases:
        with pytest.raises(RequestError, match=re.escape(message)):
            regions_of(settings, body, required=True)
    with pytest.raises(RequestError, match="sigma must be a variance"):
        new_event(settings, {"kind": "dd", "x": 0.5, "y": 0.5, "sigma": 2}, {})
    event = new_event(settings, {"kind": "dd", "x": 0.5, "y": 0.5, "id": "dd-1"}, {})
    assert (event.kind, event.origin, event.position) == ("dd", "op", (0.5, 0.5))
    with pytest.raises(RequestError, match="exists already") as err:
        new_event(settings, {"kind": "dd", "x": 0.5, "y": 0.5, "id": "dd-1"}, {"dd-1": event})
    assert err.value.status == 409


@slow
def test_the_console_shows_an_operators_zone(
    console: Console, swarm: tuple[Fleet, Observer]
) -> None:
    from tools.cli import main as swarmctl

    fleet, _ = swarm
    connect = connect_args(fleet)
    args = ["zone", "add", "--id", "pit", "--polygon", "0.6,0.6", "0.8,0.6", "0.7,0.8"]
    with pytest.raises(SystemExit) as done:
        swarmctl([*args, "--operator", "crew", *connect])
    assert done.value.code == 0
    deadline = time.monotonic() + 20.0
    while not console.book().get("zones") and time.monotonic() < deadline:
        time.sleep(0.2)
    zones = console.book()["zones"]
    assert [(z["id"], z["operator"]) for z in zones] == [("pit", "crew")]
    assert zones[0]["polygon"] == [[0.6, 0.6], [0.8, 0.6], [0.7, 0.8]]
    with pytest.raises(SystemExit) as done:
        swarmctl(["zone", "clear", "--id", "pit", *connect])
    assert done.value.code == 0
    deadline = time.monotonic() + 20.0
    while console.book().get("zones") and time.monotonic() < deadline:
        time.sleep(0.2)
    assert console.book()["zones"] == []


def test_the_console_target_is_the_daemons_phi_with_zones() -> None:
    from agents.basis import CosineBasis
    from agents.dynamics import make_dynamics
    from agents.roles import DEFAULT_ROLES
    from protocol import codec, keys
    from protocol.models import Zone
    from swarmd.core import AgentCore
    from swarmd.inputs import Received
    from swarmd.settings import CoreSettings
    from swarmd.workspace import Workspace
    from tools.console.render import target_grid

    settings = CoreSettings(
        swarm="s1",
        agent="a1",
        role=DEFAULT_ROLES["explorer"],
        dynamics=make_dynamics("single_integrator", speed=0.05),
        workspace=Workspace(20.0, 12.0),
    )
    zone = Zone(
        id="pit",
        polygon=((0.2, 0.2), (0.5, 0.2), (0.35, 0.5)),
        status="active",
        operator="op",
        time=1.0,
        revision=0,
    )
    core = AgentCore(settings)
    core.feed(Received(keys.zone_key(settings.swarm, "pit"), codec.encode(zone), 0.0, "put"))
    basis = CosineBasis(settings.k, settings.workspace.lengths)
    grid = target_grid(basis, settings.role, [], [], resolution=100, zones=[np.array(zone.polygon)])
    assert np.abs(basis.project(grid) - core.phik).max() < 1e-12
