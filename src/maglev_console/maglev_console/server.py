"""``console``: the rig operator's web console (aiohttp HTTP + WebSocket).

One page for one rig (``--ns``), served from this package (``static/``, uPlot
vendored with its licence; nothing from the internet), watched by any number
of browsers at once:

``GET /``
    the page;
``GET /ws``
    a WebSocket: first a ``hello`` (the rig's namespace, the plot window, the
    series' names and their decimated history), then a ``frame`` every
    :data:`FRAME_PERIOD`, and at once when the controller's mode or a move's state
    changes (the new decimated points of every series, each with
    ``rx``, the wall clock when its latest sample arrived; the rig's
    :meth:`~maglev_console.rig.ConsoleClient.snapshot`; ``server_time``, when the
    frame was made);
``GET /api/state``
    the snapshot as JSON;
``POST /api/action``
    ``{"action": NAME, ...}``, one of :data:`maglev_console.rig.ACTIONS`, done
    through the rig's own service; the answer is ``{"ok", "reason", ...,
    "times"}`` (``times``: the wall clock of the request's arrival and of the
    service's answer) with the service's own reason when it refused (200), 400 naming the value and
    the rule for a malformed request (nothing is called), 503 when the service
    is not there or did not answer.

The rclpy node (:class:`~maglev_console.rig.ConsoleClient`) spins in its own
thread; the frame loop drains its series in the event loop, woken early by the
node (``call_soon_threadsafe``) when the controller's mode or a move's state
changes; actions run in worker threads, so a slow service never stalls the frames.

Who may use it: on a loopback address (the default, 127.0.0.1) anyone on this
machine. Bound elsewhere (``--host``) every route needs the token printed at
start (``?token=`` in the address, which sets a cookie, or ``Authorization:
Bearer``), else 401; a cross-site request (an ``Origin`` that is not this
server) is refused with 403 either way.
"""

from __future__ import annotations

import argparse
import asyncio
import hmac
import ipaddress
import json
import secrets
import signal
import sys
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web

__all__ = ["build_app", "wake_on_change", "parse_action", "is_loopback", "main", "FRAME_PERIOD"]

STATIC = Path(__file__).resolve().parent / "static"
#: s, period of the frames sent to every browser (50 Hz: the plots refresh at 20 Hz or more)
FRAME_PERIOD = 0.02
#: frames queued for one browser before it is dropped as too slow (2 s)
MAX_QUEUED = 100
COOKIE = "maglev_console_token"

CLIENT_KEY = web.AppKey("client", object)
TOKEN_KEY = web.AppKey("token", object)
SOCKETS_KEY = web.AppKey("sockets", set)
WAKE_KEY = web.AppKey("wake", asyncio.Event)


# ----------------------------------------------------------------------------
# requests


def parse_action(body: Any) -> tuple[str, dict[str, Any]]:
    """Check one ``POST /api/action`` body.

    Parameters
    ----------
    body : object
        The decoded JSON: ``{"action": NAME, ...}``; ``move``: ``distance_y``,
        ``distance_z`` (m, finite, default 0), ``max_speed`` (m/s, > 0); ``calibrate``:
        ``duration`` (s, > 0), ``write`` (bool, default false); ``impulse``: ``force_x``,
        ``force_y``, ``force_z`` (N, finite, default 0), ``duration`` (s, > 0);
        ``liftoff``: ``law`` (optional, ``lqg`` or ``lqi``).

    Returns
    -------
    (str, dict)
        The action and its parameters as floats/bools.

    Raises
    ------
    maglev_model.validation.ParameterError
        Naming the value and the rule (an unknown action or key, a missing or bad value).
    """
    from maglev_model.validation import (check_bool, check_choice, check_finite, check_mapping,
                                         check_positive, check_unknown_keys, require_key)

    from .rig import ACTIONS

    body = check_mapping("request", body)
    action = check_choice("action", require_key(body, "action"), sorted(ACTIONS))
    keys = {"move": ("distance_y", "distance_z", "max_speed"), "calibrate": ("duration", "write"),
            "impulse": ("force_x", "force_y", "force_z", "duration"), "liftoff": ("law",)}
    check_unknown_keys(body, ("action",) + keys.get(action, ()))
    params: dict[str, Any] = {}
    if action == "move":
        params["distance_y"] = check_finite("distance_y", body.get("distance_y", 0.0), "m")
        params["distance_z"] = check_finite("distance_z", body.get("distance_z", 0.0), "m")
        params["max_speed"] = check_positive("max_speed", require_key(body, "max_speed", unit="m/s"),
                                             "m/s")
    elif action == "calibrate":
        params["duration"] = check_positive("duration", require_key(body, "duration", unit="s"), "s")
        params["write"] = check_bool("write", body.get("write", False))
    elif action == "impulse":
        for axis in "xyz":
            params[f"force_{axis}"] = check_finite(f"force_{axis}", body.get(f"force_{axis}", 0.0), "N")
        params["duration"] = check_positive("duration", require_key(body, "duration", unit="s"), "s")
    elif action == "liftoff":
        params["law"] = check_choice("law", body["law"], ("lqg", "lqi")) if "law" in body else ""
    return action, params


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) is a loopback address only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _error(status: int, text: str) -> web.Response:
    return web.json_response({"ok": False, "error": text}, status=status)


@web.middleware
async def _guard(request: web.Request, handler):
    """401 without the token (when the app has one); 403 for a cross-site request."""
    token = request.app[TOKEN_KEY]
    if token is not None:
        given = request.query.get("token") or request.cookies.get(COOKIE, "")
        auth = request.headers.get("Authorization", "")
        if auth.startswith("Bearer "):
            given = auth[len("Bearer "):]
        if not hmac.compare_digest(given.encode(), token.encode()):
            return _error(401, "401 unauthorized: this console needs its token (printed at its "
                               "start): open /?token=TOKEN")
    origin = request.headers.get("Origin")
    if origin and urlsplit(origin).netloc != request.host:
        return _error(403, f"403 forbidden: Origin {origin!r} is not this console ({request.host})")
    response = await handler(request)
    if token is not None and request.query.get("token") and isinstance(response, web.StreamResponse):
        response.set_cookie(COOKIE, token, httponly=True, samesite="Strict")
    return response


# ----------------------------------------------------------------------------
# handlers


async def _index(request: web.Request) -> web.StreamResponse:
    return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})


async def _state(request: web.Request) -> web.Response:
    return web.json_response(request.app[CLIENT_KEY].snapshot())


async def _action(request: web.Request) -> web.Response:
    from maglev_model.validation import ParameterError

    from .rig import ActionError

    received = time.time()
    try:
        body = await request.json(loads=lambda text: json.loads(text, parse_constant=_no_constant))
    except ValueError as exc:
        return _error(400, f"request body: expected a JSON object ({exc})")
    try:
        action, params = parse_action(body)
    except ParameterError as exc:
        return _error(400, str(exc))
    client = request.app[CLIENT_KEY]
    loop = asyncio.get_running_loop()
    # wall clock (s) of the request's arrival and of the service's answer: the hops of a
    # click that console --measure times
    times = {"request": received}
    try:
        answer = await loop.run_in_executor(None, client.act, action, params)
    except ActionError as exc:
        return web.json_response({"ok": False, "action": action, "reason": str(exc)}, status=503)
    times["answered"] = time.time()
    return web.json_response({"action": action, **answer, "times": times})


def _no_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def _columns(rows) -> dict[str, list]:
    return {"t": rows[:, 0].tolist(), "v": [rows[:, j].tolist() for j in range(1, rows.shape[1])]}


async def _socket(request: web.Request) -> web.WebSocketResponse:
    ws = web.WebSocketResponse(heartbeat=10.0)
    await ws.prepare(request)
    client = request.app[CLIENT_KEY]
    queue: asyncio.Queue = asyncio.Queue(maxsize=MAX_QUEUED)
    hello = {"type": "hello", "namespace": "/" + client.namespace,
             "window": next(iter(client.series.values())).window,
             "names": {k: list(s.names) for k, s in client.series.items()},
             "history": {k: _columns(s.history()) for k, s in client.series.items()}}
    await ws.send_str(json.dumps(hello))
    request.app[SOCKETS_KEY].add(queue)

    async def send() -> None:
        while True:
            item = await queue.get()
            if isinstance(item, bytes):  # the close message
                await ws.close(message=item)
                return
            await ws.send_str(item)

    sender = asyncio.create_task(send())
    try:
        async for msg in ws:  # the page sends nothing; reading keeps the close handshake
            if msg.type == WSMsgType.ERROR:
                break
    finally:
        request.app[SOCKETS_KEY].discard(queue)
        sender.cancel()
    return ws


async def _frames(app: web.Application) -> None:
    """Every :data:`FRAME_PERIOD`, and at once when the app's wake event is set (the
    controller's mode or a move's state changed): drain and decimate every series once,
    send the frame to every browser."""
    loop = asyncio.get_running_loop()
    wake = app[WAKE_KEY]
    due = loop.time() + FRAME_PERIOD
    while True:
        try:
            await asyncio.wait_for(wake.wait(), max(0.0, due - loop.time()))
        except TimeoutError:
            pass
        wake.clear()
        now = loop.time()
        if now >= due:
            # (after a stall of more than 10 periods: no catching up)
            due = now + FRAME_PERIOD if now - due > 10 * FRAME_PERIOD else due + FRAME_PERIOD
        _send_frame(app)


def _send_frame(app: web.Application) -> None:
    """Drain and decimate every series, queue the frame for every browser."""
    client = app[CLIENT_KEY]
    series = {}
    restarted = []
    for name, s in client.series.items():
        rows = s.flush()
        if s.restarted:
            restarted.append(name)
        if rows.shape[0]:
            series[name] = {**_columns(rows), "rx": s.last_received}
    frame = {"type": "frame", "server_time": time.time(), "series": series,
             "restarted": restarted, "state": client.snapshot()}
    text = json.dumps(frame, allow_nan=False, default=_json_default)
    for queue in list(app[SOCKETS_KEY]):
        if queue.full():
            _close(app, queue, b"too slow: frames were piling up")
        else:
            queue.put_nowait(text)


def _close(app: web.Application, queue: asyncio.Queue, message: bytes) -> None:
    """Have one browser's sender close its WebSocket with ``message``."""
    app[SOCKETS_KEY].discard(queue)
    if queue.full():
        queue.get_nowait()
    queue.put_nowait(message)


def _json_default(value):
    raise TypeError(f"not JSON: {value!r}")


def build_app(client, token: str | None = None, wake: asyncio.Event | None = None) -> web.Application:
    """The console's aiohttp application for ``client`` (a
    :class:`~maglev_console.rig.ConsoleClient`, or anything with its ``series``,
    ``snapshot()``, ``act()`` and ``namespace``); ``token`` None: no token needed;
    ``wake``: set (in the app's event loop) to send a frame at once (the client's
    ``on_change``, see :func:`wake_on_change`); None: frames at their period only."""
    app = web.Application(middlewares=[_guard], client_max_size=64 * 1024)
    app[CLIENT_KEY] = client
    app[TOKEN_KEY] = token
    app[WAKE_KEY] = asyncio.Event() if wake is None else wake
    app[SOCKETS_KEY] = set()
    app.router.add_get("/", _index)
    app.router.add_get("/ws", _socket)
    app.router.add_get("/api/state", _state)
    app.router.add_post("/api/action", _action)
    app.router.add_static("/static/", STATIC, follow_symlinks=False)

    async def frames(app: web.Application):
        task = asyncio.create_task(_frames(app))
        yield
        task.cancel()

    app.cleanup_ctx.append(frames)

    async def close_sockets(app: web.Application) -> None:
        for queue in list(app[SOCKETS_KEY]):
            _close(app, queue, b"the console is stopping")

    app.on_shutdown.append(close_sockets)
    return app


def wake_on_change(loop: asyncio.AbstractEventLoop, wake: asyncio.Event):
    """The client's ``on_change`` for :func:`build_app`'s ``wake``: called in the ROS
    thread, it sets ``wake`` in ``loop`` (``call_soon_threadsafe``: the loop wakes at
    once); nothing once the loop is closed."""
    def on_change() -> None:
        try:
            loop.call_soon_threadsafe(wake.set)
        except RuntimeError:  # the loop is closed: the console is stopping
            pass

    return on_change


# ----------------------------------------------------------------------------
# the command


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``console`` (and of ``./maglev console``, which passes them on)."""
    parser.add_argument("--ns", "--namespace", dest="ns", default="", metavar="NS",
                        help="the rig's namespace (as sim_rig/rig --ns; default: none)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind (default 127.0.0.1, loopback only; any other "
                             "address requires the token printed at start)")
    parser.add_argument("--port", type=int, default=8080,
                        help="TCP port (default 8080; 0 picks a free one)")
    parser.add_argument("--measure", action="store_true",
                        help="measure instead: own real-time sim rig + headless Chromium, print "
                             "click-to-mode and plot latencies and the rig's deadline figures")


async def _serve(args: argparse.Namespace, token: str | None) -> int:
    from .rig import ConsoleClient

    loop = asyncio.get_running_loop()
    wake = asyncio.Event()
    client = ConsoleClient(args.ns, on_change=wake_on_change(loop, wake))
    runner = web.AppRunner(build_app(client, token, wake), access_log=None)
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        loop.add_signal_handler(sig, stop.set)
    try:
        await runner.setup()
        site = web.TCPSite(runner, args.host, args.port)
        try:
            await site.start()
        except OSError as exc:
            print(f"console: cannot listen on {args.host}:{args.port}: {exc}", file=sys.stderr)
            return 1
        port = site._server.sockets[0].getsockname()[1]
        host = f"[{args.host}]" if ":" in args.host else args.host
        url = f"http://{host}:{port}/" + (f"?token={token}" if token else "")
        print(f"console: rig /{client.namespace} at {url}", flush=True)
        if token:
            print(f"console: token {token} (needed by every request: not a loopback address)",
                  flush=True)
        await stop.wait()
    finally:
        await runner.cleanup()
        client.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``console [--ns NS] [--host H] [--port P]``: exit 2 on bad arguments, 1 when the port
    cannot be bound, 0 on Ctrl-C / SIGTERM."""
    from maglev_bringup.graph import validate_namespace

    parser = argparse.ArgumentParser(prog="console", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        args.ns = validate_namespace(args.ns)
    except ValueError as exc:
        parser.error(str(exc))
    if not 0 <= args.port <= 65535:
        parser.error(f"port = {args.port}: expected 0..65535")
    if args.measure:
        from .measure import main as measure

        return measure()
    token = None if is_loopback(args.host) else secrets.token_urlsafe(18)
    return asyncio.run(_serve(args, token))


if __name__ == "__main__":
    sys.exit(main())
