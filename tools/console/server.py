"""The operator console's web server: standard library HTTP, Server-Sent Events, JSON POST.

Routes (all JSON unless said otherwise):

* ``GET /`` the page; ``GET /static/<file>`` its script, style sheet and icon (package data);
  ``GET /background`` the ``--background`` image.
* ``GET /api/config`` the swarm, the operator, the workspace, the grid, the roles, the outline.
* ``GET /api/state`` everything at once: agents, events, commands, heat maps, trails.
* ``GET /api/stream`` Server-Sent Events: ``hello`` (the trails), then ``state`` every tick
  and ``book`` (events and commands), ``coverage`` and ``targets`` (heat maps) when they
  change.
* ``POST /api/event``, ``/api/event/revise``, ``/api/command``, ``/api/preview``: see
  `tools.console.actions` for the bodies. A bad body is answered 400 with ``{"error": ...}``.

The server only binds to loopback unless told otherwise, checks the Host header (a page on
another site that re-resolves its name to 127.0.0.1 cannot drive the swarm) and accepts POSTs
only as ``application/json`` from its own origin (a cross-site form or fetch cannot send that
without a CORS preflight, which is never granted). No handler exception takes the server down:
each becomes a 500 with a one-line message, and the traceback goes to the log.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import logging
import mimetypes
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from protocol import keys
from protocol.keys import MAX_REGION_POINTS, MAX_REGIONS
from protocol.models import Event
from tools.console import actions
from tools.console.actions import RequestError
from tools.console.render import TARGET_RESOLUTION
from tools.console.state import SwarmView
from tools.errors import UserError
from tools.ops import messages
from tools.ops.client import ClientSettings, publish

log = logging.getLogger("swarmctl.console")

MAX_BODY_BYTES = 2 * 1024 * 1024
STATIC_FILES = {
    "index.html": "text/html; charset=utf-8",
    "console.js": "text/javascript; charset=utf-8",
    "console.css": "text/css; charset=utf-8",
    "icon.svg": "image/svg+xml",
}
IMAGE_TYPES = {
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".gif": "image/gif",
    ".webp": "image/webp",
    ".svg": "image/svg+xml",
}
SECURITY_HEADERS = {
    "Content-Security-Policy": (
        "default-src 'self'; img-src 'self' data: blob:; style-src 'self'; "
        "script-src 'self'; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'"
    ),
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}
SSE_KEEPALIVE_S = 10.0


def static_file(name: str) -> bytes:
    return (resources.files("tools.console") / "static" / name).read_bytes()


def outline_from_geojson(settings: ClientSettings, path: Path) -> list[list[list[float]]]:
    """The rings and lines of a GeoJSON file (WGS84) in workspace units, for drawing."""
    try:
        document = json.loads(path.read_text())
    except OSError as err:
        raise UserError(f"cannot read {path}: {err.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise UserError(f"{path}: not valid JSON: {err}") from None
    if settings.frame is None:
        raise UserError(
            "--outline is GeoJSON (WGS84): it needs a --config whose [workspace] gives "
            "sw_lat, sw_lon, ne_lat, ne_lon"
        )
    lines: list[list[list[float]]] = []

    def convert(pair: Any) -> list[float]:
        if not (isinstance(pair, list) and len(pair) >= 2):
            raise UserError(f"{path}: a position must be [lon, lat], got {pair!r}"[:200])
        try:
            east, north = settings.frame.to_en(float(pair[1]), float(pair[0]))
        except (TypeError, ValueError) as err:
            raise UserError(f"{path}: {err}") from None
        x, y = settings.workspace.to_units((east, north))
        return [round(x, 6), round(y, 6)]

    def collect(node: Any) -> None:
        if not isinstance(node, dict):
            return
        kind, coords = node.get("type"), node.get("coordinates")
        if kind == "FeatureCollection":
            for feature in node.get("features") or []:
                collect(feature)
        elif kind == "Feature":
            collect(node.get("geometry"))
        elif kind == "GeometryCollection":
            for geometry in node.get("geometries") or []:
                collect(geometry)
        elif kind == "LineString":
            lines.append([convert(c) for c in coords or []])
        elif kind in ("MultiLineString", "Polygon"):
            lines.extend([convert(c) for c in ring] for ring in coords or [])
        elif kind == "MultiPolygon":
            for polygon in coords or []:
                lines.extend([convert(c) for c in ring] for ring in polygon)

    collect(document)
    lines = [line for line in lines if len(line) >= 2]
    if not lines:
        raise UserError(f"{path}: no LineString, Polygon or MultiPolygon found")
    if sum(len(line) for line in lines) > 200_000:
        raise UserError(f"{path}: too many vertices to draw (over 200000)")
    return lines


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass
class ConsoleApp:
    """What the handlers share: the settings, the swarm view and the page's options."""

    settings: ClientSettings
    view: SwarmView
    background: Path | None = None
    outline: list[list[list[float]]] | None = None
    metres_known: bool = False
    bind: str = "127.0.0.1"
    publish_lock: threading.Lock = field(default_factory=threading.Lock)

    def config(self) -> dict[str, Any]:
        settings = self.settings
        workspace = settings.workspace
        gx, gy = self.view.basis.grid_axes(TARGET_RESOLUTION)
        roles = sorted(self.view.roles)
        return {
            "swarm": settings.swarm,
            "operator": settings.operator,
            "workspace": {
                "lengths": list(workspace.lengths),
                "width_m": workspace.width if self.metres_known else None,
                "height_m": workspace.height if self.metres_known else None,
                "geographic": settings.frame is not None,
            },
            "grid": {"w": int(gx.size), "h": int(gy.size)},
            "roles": roles,
            "default_role": "explorer" if "explorer" in roles else roles[0],
            "limits": {"region_points": MAX_REGION_POINTS, "regions": MAX_REGIONS},
            "background": "/background" if self.background is not None else None,
            "outline": self.outline,
        }

    # -- actions ----------------------------------------------------------------------------

    def _session(self) -> Any:
        session = self.view.session
        if session is None:
            raise RequestError("the console is not connected to the swarm", 503)
        return session

    def _require_agents(self) -> None:
        if not self.view.live_agents():
            where = ", ".join(self.settings.zenoh.connect) or "multicast"
            raise RequestError(
                f"no agent of swarm {self.settings.swarm!r} is live via {where}", 503
            )

    def _send_event(self, build: Callable[[], Event]) -> Event:
        """Build an event from what the console knows, publish it, and show it at once."""
        with self.publish_lock:
            event = build()
            self._require_agents()
            publish(
                self._session(),
                keys.event_key(self.settings.swarm, event.id),
                messages.to_wire(event, self.settings.signer),
            )
            self.view.offer_event(event)
        return event

    def post_event(self, body: dict[str, Any]) -> dict[str, Any]:
        event = self._send_event(lambda: actions.new_event(self.settings, body, self.view.events()))
        return {"ok": True, "id": event.id, "kind": event.kind, "revision": event.revision}

    def revise_event(self, body: dict[str, Any]) -> dict[str, Any]:
        event = self._send_event(
            lambda: actions.revised_event(self.settings, body, self.view.events())
        )
        return {
            "ok": True,
            "id": event.id,
            "kind": event.kind,
            "status": event.status,
            "revision": event.revision,
        }

    def post_command(self, body: dict[str, Any]) -> dict[str, Any]:
        actions.only_fields(body, {"action", "regions", "weight"}, "command")
        action = actions.command_action(body)
        regions = actions.regions_of(self.settings, body, required=action == "set")
        if action == "clear" and regions:
            raise RequestError("a 'clear' command takes no regions")
        weight = actions.weight_of(body)
        self._require_agents()
        with self.publish_lock:
            revision = self.view.next_revision(self.settings.operator)
            command = actions.new_command(self.settings, action, regions, weight, revision)
            publish(
                self._session(),
                keys.command_key(self.settings.swarm, self.settings.operator),
                messages.to_wire(command, self.settings.signer),
            )
            self.view.offer_command(command)
        return {
            "ok": True,
            "id": command.id,
            "action": action,
            "regions": len(regions),
            "revision": command.revision,
        }

    def preview(self, body: dict[str, Any]) -> dict[str, Any]:
        actions.only_fields(body, {"regions", "weight", "role"}, "preview")
        regions = actions.regions_of(self.settings, body, required=False)
        weight = actions.weight_of(body)
        role = body.get("role") or self.config()["default_role"]
        if not isinstance(role, str) or role not in self.view.roles:
            known = ", ".join(sorted(self.view.roles))
            raise RequestError(f"role must be one of {known}, got {role!r}"[:200])
        own = None
        if regions:
            mine = self.view.commands().get(self.settings.operator)
            revision = 0 if mine is None else mine.revision + 1
            own = actions.new_command(self.settings, "set", regions, weight, revision)
        try:
            grid = self.view.preview(role, own)
        except ValueError as err:
            raise RequestError(f"cannot compose the target: {err}") from None
        return {"ok": True, "role": role, "regions": len(regions), "grid": grid}


class ConsoleServer(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False
    app: ConsoleApp

    def __init__(self, address: tuple[str, int], app: ConsoleApp) -> None:
        self.app = app
        super().__init__(address, ConsoleHandler)

    @property
    def url(self) -> str:
        host, port = self.server_address[0], self.server_address[1]
        host = str(host)
        if host in ("0.0.0.0", "::", ""):
            host = "127.0.0.1"
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{port}/"


class ConsoleHandler(BaseHTTPRequestHandler):
    server: ConsoleServer
    server_version = "swarmctl-console/1"
    error_content_type = "text/plain; charset=utf-8"
    error_message_format = "%(code)d %(message)s\n"

    # -- plumbing -------------------------------------------------------------------------------

    def log_message(self, format: str, *args: Any) -> None:
        log.debug("%s %s", self.address_string(), format % args)

    def _send(
        self,
        status: int,
        body: bytes,
        content_type: str = "application/json",
        extra: dict[str, str] | None = None,
    ) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        for name, value in {**SECURITY_HEADERS, **(extra or {})}.items():
            self.send_header(name, value)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, data: Any) -> None:
        self._send(status, json.dumps(data, separators=(",", ":")).encode())

    def _error(self, status: int, message: str) -> None:
        if status >= 500:
            log.warning("%s %s: %s", self.command, self.path, message)
        self._json(status, {"error": message})

    def _host_ok(self) -> bool:
        app = self.server.app
        if not is_loopback(app.bind):
            return True
        host = self.headers.get("Host", "")
        name = urlsplit(f"//{host}").hostname or ""
        return is_loopback(name)

    def _guard(self, handler: Any) -> None:
        try:
            if not self._host_ok():
                raise RequestError(
                    f"unexpected Host header {self.headers.get('Host', '')!r}: open the console "
                    f"as {self.server.url}",
                    403,
                )
            handler()
        except RequestError as err:
            self._error(err.status, err.message)
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            pass  # the browser went away
        except Exception as err:  # never let one request take the server down
            log.exception("%s %s failed", self.command, self.path)
            with contextlib.suppress(OSError):
                self._error(500, f"internal error: {type(err).__name__}: {err}"[:300])

    def do_GET(self) -> None:
        self._guard(self._get)

    def do_HEAD(self) -> None:
        self._guard(self._get)

    def do_POST(self) -> None:
        self._guard(self._post)

    def do_PUT(self) -> None:
        self._guard(self._not_allowed)

    def do_DELETE(self) -> None:
        self._guard(self._not_allowed)

    def _not_allowed(self) -> None:
        raise RequestError(f"{self.command} is not supported", 405)

    # -- GET ------------------------------------------------------------------------------------

    def _get(self) -> None:
        app = self.server.app
        path = urlsplit(self.path).path
        if path in ("/", "/index.html"):
            self._send(200, static_file("index.html"), STATIC_FILES["index.html"])
        elif path.startswith("/static/"):
            name = path.removeprefix("/static/")
            if name not in STATIC_FILES:
                raise RequestError(f"no such file {name!r}", 404)
            self._send(200, static_file(name), STATIC_FILES[name])
        elif path == "/favicon.ico":
            self._send(200, static_file("icon.svg"), STATIC_FILES["icon.svg"])
        elif path == "/background":
            if app.background is None:
                raise RequestError("no --background image was given", 404)
            kind = IMAGE_TYPES.get(app.background.suffix.lower())
            kind = kind or mimetypes.guess_type(app.background.name)[0] or "image/png"
            try:
                data = app.background.read_bytes()
            except OSError as err:
                raise RequestError(f"cannot read the background: {err.strerror}", 500) from None
            self._send(200, data, kind)
        elif path == "/api/config":
            self._json(200, app.config())
        elif path == "/api/state":
            self._json(200, app.view.snapshot())
        elif path == "/api/stream":
            self._stream()
        elif path == "/healthz":
            self._json(200, {"ok": True, "agents": app.view.live_agents()})
        else:
            raise RequestError(f"no such page {path!r}", 404)

    def _stream(self) -> None:
        view = self.server.app.view
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream; charset=utf-8")
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Accel-Buffering", "no")
        for name, value in SECURITY_HEADERS.items():
            self.send_header(name, value)
        self.end_headers()
        if self.command == "HEAD":
            return
        self.close_connection = True
        view.viewer(+1)
        try:
            self._write_event("hello", json.dumps({"trails": view.trails()}).encode(), retry=2000)
            sent = {"state": -1, "book": -1, "coverage": -1, "targets": -1}
            sources = {
                "state": view.state_json,
                "book": view.book_json,
                "coverage": view.coverage_json,
                "targets": view.targets_json,
            }
            last_write = time.monotonic()
            while not view.stopping:
                for name in ("book", "targets", "coverage", "state"):
                    version, body = sources[name]()
                    if version != sent[name]:
                        self._write_event(name, body)
                        sent[name] = version
                        last_write = time.monotonic()
                if time.monotonic() - last_write > SSE_KEEPALIVE_S:
                    self.wfile.write(b": keep-alive\n\n")
                    self.wfile.flush()
                    last_write = time.monotonic()
                view.wait_state(sent["state"], timeout=1.0)
        except (BrokenPipeError, ConnectionResetError, TimeoutError, OSError):
            pass
        finally:
            view.viewer(-1)

    def _write_event(self, name: str, data: bytes, retry: int | None = None) -> None:
        head = f"retry: {retry}\n" if retry is not None else ""
        self.wfile.write(f"{head}event: {name}\ndata: ".encode() + data + b"\n\n")
        self.wfile.flush()

    # -- POST -----------------------------------------------------------------------------------

    def _body(self) -> dict[str, Any]:
        content_type = self.headers.get("Content-Type", "")
        if content_type.split(";")[0].strip().lower() != "application/json":
            raise RequestError(
                f"send the body as application/json (got {content_type or 'no content type'!r})",
                415,
            )
        origin = self.headers.get("Origin")
        if origin is not None and origin != "null":
            host = urlsplit(origin).netloc
            if host != self.headers.get("Host", ""):
                raise RequestError(f"cross-origin request from {origin!r} refused", 403)
        length_text = self.headers.get("Content-Length")
        if length_text is None:
            raise RequestError("a Content-Length header is required", 411)
        try:
            length = int(length_text)
        except ValueError:
            raise RequestError(f"bad Content-Length {length_text!r}") from None
        if length < 0:
            raise RequestError(f"bad Content-Length {length_text!r}")
        if length > MAX_BODY_BYTES:
            raise RequestError(
                f"request body too large ({length} bytes, at most {MAX_BODY_BYTES})", 413
            )
        raw = self.rfile.read(length)
        if len(raw) != length:
            raise RequestError("request body ended early")

        def no_constants(name: str) -> Any:
            raise ValueError(f"{name} is not a number JSON allows")

        try:
            body = json.loads(raw.decode("utf-8"), parse_constant=no_constants)
        except UnicodeDecodeError:
            raise RequestError("request body is not UTF-8") from None
        except json.JSONDecodeError as err:
            raise RequestError(
                f"bad JSON: {err.msg} at line {err.lineno} column {err.colno}"
            ) from None
        except (ValueError, RecursionError) as err:
            raise RequestError(f"bad JSON: {err}"[:200]) from None
        return actions.expect_object(body)

    def _post(self) -> None:
        app = self.server.app
        path = urlsplit(self.path).path
        routes = {
            "/api/event": app.post_event,
            "/api/event/revise": app.revise_event,
            "/api/command": app.post_command,
            "/api/preview": app.preview,
        }
        route = routes.get(path)
        if route is None:
            raise RequestError(f"no such action {path!r}", 404)
        body = self._body()
        try:
            result = route(body)
        except ValueError as err:  # a model's own validation, past the checks above
            raise RequestError(str(err).splitlines()[-1].strip()[:300]) from None
        self._json(HTTPStatus.OK, result)


def serve(app: ConsoleApp, port: int) -> ConsoleServer:
    """A bound server (not yet serving); raise UserError if the address is taken."""
    try:
        return ConsoleServer((app.bind, port), app)
    except OSError as err:
        raise UserError(f"cannot listen on {app.bind}:{port}: {err.strerror or err}") from None
