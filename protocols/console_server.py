"""The operator console served over HTTP (Starlette on uvicorn, in a thread beside the run): a plain page
and a small script from the package (`console_static/`, no CDN, no build step) and a JSON API onto the
console's state.

Every request but the static files carries the run's token (the page's URL has it; answers send it in a
header a page from another site cannot set), the Host must be the console's own (no DNS rebinding), bodies
are bounded, and the page may not be framed. The API only reads the state and hands answers to
`ConsoleState.answer`, which checks them; nothing here touches a driver.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import logging
import os
import signal
import subprocess
import threading
import time
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import quote

from targo.core.errors import ConfigError
from targo.protocols.console import ConsoleError, ConsoleState

log = logging.getLogger(__name__)

MAX_BODY = 8192  # bytes of an answer
STATIC = {"console.js": "text/javascript", "console.css": "text/css"}
HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; frame-ancestors 'none'",
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-store",
    "Referrer-Policy": "no-referrer",
}


def _static(name: str) -> bytes:
    return resources.files("targo.protocols").joinpath("console_static", name).read_bytes()


def check_bind(host: str) -> str:
    """The interface to serve on: an address, or ConfigError (the token is always in the URL; another
    interface than loopback also exposes the console to that network, which `--bind` says on purpose)."""
    try:
        ipaddress.ip_address(host)
    except ValueError:
        if host != "localhost":
            raise ConfigError(f"--bind {host!r}: give an interface's IP address (or 127.0.0.1)") from None
    return host


def _refused(status: int, why: str):
    from starlette.responses import JSONResponse

    return JSONResponse({"error": why}, status_code=status, headers=HEADERS)


def _client_of(value: Any) -> str:
    if not isinstance(value, str) or not 8 <= len(value) <= 64 or not value.isalnum():
        raise ConsoleError("the page's client id is missing")
    return value


def _why_not(host: str, hosts: set[str] | None, token_given: str | None, token: str) -> str:
    """Why a request may not be served ("" when it may): another Host (DNS rebinding; `hosts` None on a
    wildcard bind, where the address a page uses is not known: the token alone guards it), no or a wrong
    token."""
    if hosts is not None and host not in hosts:
        return "unknown host"
    if token_given is None or not hmac.compare_digest(token_given.encode(), token.encode()):
        return "open the console with the URL the run printed (its token is missing or wrong)"
    return ""


async def _json_body(request):
    """(the request's JSON object, None) or (None, the refusal): JSON only, at most MAX_BODY bytes, read in
    chunks so a larger body is refused before it is all read."""
    if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
        return None, _refused(415, "the body must be JSON")
    body = b""
    async for chunk in request.stream():
        body += chunk
        if len(body) > MAX_BODY:
            return None, _refused(413, f"a body is at most {MAX_BODY} bytes")
    try:
        doc = json.loads(body)
    except ValueError:
        return None, _refused(400, "the body is not JSON")
    if not isinstance(doc, dict):
        return None, _refused(400, "the body must be a JSON object")
    return doc, None


def make_app(state: ConsoleState, token: str, hosts: set[str] | None, viewer: RecordingViewer | None = None):
    """The Starlette app: `hosts` are the Host headers it answers (its address and port); `viewer` opens a
    listed trial's recording in rerun's web viewer."""
    from starlette.applications import Starlette
    from starlette.routing import Route

    h = _Handlers(state, token, hosts, viewer)
    routes = [
        Route("/", h.index),
        Route("/static/{name}", h.static),
        Route("/api/state", h.view),
        Route("/api/image/{step}", h.image),
        Route("/api/answer", h.answer, methods=["POST"]),
        Route("/api/view", h.view_recording, methods=["POST"]),
    ]
    return Starlette(routes=routes)


class _Handlers:
    """The console's routes: every one but the page's static files wants the token and a Host it serves."""

    def __init__(self, state: ConsoleState, token: str, hosts: set[str] | None, viewer: RecordingViewer | None):
        self.state, self.token, self.hosts, self.viewer = state, token, hosts, viewer

    def allowed(self, request, token_given: str | None) -> str:
        return _why_not(request.headers.get("host", ""), self.hosts, token_given, self.token)

    async def index(self, request):
        from starlette.responses import Response

        why = self.allowed(request, request.query_params.get("token"))
        if why:
            return Response(why + "\n", status_code=403, media_type="text/plain", headers=HEADERS)
        return Response(_static("index.html"), media_type="text/html", headers=HEADERS)

    async def static(self, request):
        from starlette.responses import Response

        name = request.path_params["name"]
        if name not in STATIC:
            return _refused(404, "not found")
        return Response(_static(name), media_type=STATIC[name], headers=HEADERS)

    async def view(self, request):
        from starlette.responses import JSONResponse

        why = self.allowed(request, request.headers.get("x-targo-token"))
        if why:
            return _refused(403, why)
        try:
            client = _client_of(request.query_params.get("client"))
        except ConsoleError as e:
            return _refused(400, str(e))
        return JSONResponse(self.state.view(client), headers=HEADERS)

    async def image(self, request):
        from starlette.responses import Response

        why = self.allowed(request, request.query_params.get("token"))
        if why:
            return _refused(403, why)
        try:
            step = int(request.path_params["step"])
        except ValueError:
            return _refused(404, "no such image")
        data = self.state.image(step)
        if data is None:
            return _refused(404, "that step is over")
        return Response(data, media_type="image/png", headers=HEADERS)

    async def answer(self, request):
        from starlette.responses import JSONResponse

        why = self.allowed(request, request.headers.get("x-targo-token"))
        doc, bad = (None, _refused(403, why)) if why else await _json_body(request)
        if doc is None:
            return bad
        try:
            taken = self.state.answer(_client_of(doc.get("client")), doc.get("step"), doc.get("answer"))
        except ConsoleError as e:
            return _refused(409, str(e).splitlines()[0])
        return JSONResponse({"ok": True, "answer": taken}, headers=HEADERS)

    async def view_recording(self, request):
        """Open a trial of the page's list in the web viewer: only a recording the protocol lists."""
        from starlette.responses import JSONResponse

        why = self.allowed(request, request.headers.get("x-targo-token"))
        doc, bad = (None, _refused(403, why)) if why else await _json_body(request)
        if doc is None:
            return bad
        path = self.state.recording_of(doc.get("trial"))
        if self.viewer is None or path is None:
            return _refused(404, "no recording of that trial to open here (the commands beside it open it)")
        return JSONResponse({"url": self.viewer.open(path)}, headers=HEADERS)


class RecordingViewer:
    """One rerun web viewer at a time (`rerun --web-viewer`, served locally by the rerun-sdk package) on a
    trial's recording: a new one replaces the last; the console's end stops it."""

    def __init__(self, rerun: str, host: str):
        self.rerun, self.host = rerun, host
        self.proc: subprocess.Popen | None = None
        self.lock = threading.Lock()

    def open(self, recording: Path) -> str:
        """Serve `recording`; the viewer's URL."""
        import socket

        ports = []
        for _ in range(2):
            with socket.socket() as s:
                s.bind((self.host, 0))
                ports.append(s.getsockname()[1])
        web, grpc = ports
        with self.lock:
            self.close()
            # no terminal to prompt on (rerun asks about analytics once per HOME), nothing written to ours
            self.proc = subprocess.Popen(
                [
                    self.rerun,
                    "--web-viewer",
                    "--bind",
                    self.host,
                    "--web-viewer-port",
                    str(web),
                    "--port",
                    str(grpc),
                    str(recording),
                ],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,  # its own group: the rerun wrapper starts the viewer as a child
            )
        name = f"[{self.host}]" if ":" in self.host else self.host
        proxy = quote(f"rerun+http://{name}:{grpc}/proxy", safe="")
        return f"http://{name}:{web}/?url={proxy}"

    def close(self) -> None:
        if self.proc is not None:
            for sig in (signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(5)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self.proc = None


class ConsoleServer:
    """The console on `host:port` (0: a free port) in a daemon thread; `url` has the token."""

    def __init__(
        self, state: ConsoleState, token: str, host: str = "127.0.0.1", port: int = 0, rerun: str | None = None
    ):
        """`rerun`: the rerun executable the page's "open in the web viewer" starts (None: the page shows the
        commands only)."""
        self.state, self.token, self.host, self.port = state, token, check_bind(host), port
        self.server: Any = None
        self.thread: threading.Thread | None = None
        self.viewer = RecordingViewer(rerun, self.host) if rerun else None

    def start(self, timeout: float = 10.0) -> str:
        import socket

        import uvicorn

        sock = socket.socket(socket.AF_INET6 if ":" in self.host else socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.port))
        except OSError as e:
            sock.close()
            raise ConfigError(f"the console cannot listen on {self.host}:{self.port}: {e.strerror or e}") from None
        self.port = sock.getsockname()[1]
        name = f"[{self.host}]" if ":" in self.host else self.host
        hosts: set[str] | None = {f"{name}:{self.port}"} | (
            {f"localhost:{self.port}"} if self.host == "127.0.0.1" else set()
        )
        if self.host in ("0.0.0.0", "::"):
            hosts = None
        app = make_app(self.state, self.token, hosts, self.viewer)
        config = uvicorn.Config(app, log_level="warning", lifespan="off", access_log=False)
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [sock]}, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + timeout
        while not self.server.started and time.monotonic() < deadline and self.thread.is_alive():
            time.sleep(0.02)
        if not self.server.started:
            raise ConfigError(f"the console did not start on {self.host}:{self.port}")
        return self.url

    @property
    def url(self) -> str:
        name = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{name}:{self.port}/?token={self.token}"

    def stop(self, linger_s: float = 10.0) -> None:
        """End the console: the run is over. A page that was open gets up to `linger_s` to read the final
        figures before the server goes."""
        self.state.close()
        state = self.state
        if state.controller is not None and time.monotonic() - state.seen_at < state.lease_s:  # a page is open
            state.final_seen.wait(linger_s)
        if self.viewer is not None:
            self.viewer.close()
        if self.server is not None:
            self.server.should_exit = True
        if self.thread is not None:
            self.thread.join(5)
