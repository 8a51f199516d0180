"""``python -m maglev_console.watch URL``: one watcher of a running console, as a page is.

Connects to the console's WebSocket (``URL``: the address the console prints, with its
``?token=`` when it has one), reads the ``hello`` and then every frame, decoding each
as the page does, until SIGINT/SIGTERM; then prints one JSON line: ``frames``,
``frames_per_s``, ``points`` (plotted points received), ``bytes``, ``window_s`` and
``sample_to_watcher_ms`` (the newest sample of each frame, from its stamp to the frame's
arrival here: median, p90, n). ``./maglev bench realtime`` runs it beside the
``realtime_1khz_console`` graph: the console connected and a client watching, without
a browser's own rendering on the machine (``./maglev console --measure`` measures the
same rig with headless Chromium). Prints ``watch: hello`` once connected; exit 1 when
the console cannot be reached or closes the connection.
"""

from __future__ import annotations

import asyncio
import json
import signal
import sys
import time
from urllib.parse import urlsplit, urlunsplit

__all__ = ["watch", "main"]


def ws_url(url: str) -> str:
    """The WebSocket address (``/ws``, the token kept) of a console's page address."""
    parts = urlsplit(url)
    scheme = "wss" if parts.scheme == "https" else "ws"
    return urlunsplit((scheme, parts.netloc, "/ws", parts.query, ""))


async def watch(url: str, stop: asyncio.Event) -> dict:
    """Watch the console at ``url`` until ``stop`` is set; returns the figures (module docstring)."""
    import aiohttp

    from .measure import summary

    frames = points = nbytes = 0
    ages: list[float] = []
    async with aiohttp.ClientSession() as session:
        async with session.ws_connect(ws_url(url), heartbeat=10.0) as ws:
            hello = json.loads((await ws.receive(timeout=30.0)).data)
            if hello.get("type") != "hello":
                raise RuntimeError(f"expected the console's hello, got {str(hello)[:200]}")
            print("watch: hello", flush=True)
            t0 = time.monotonic()
            stopping = asyncio.create_task(stop.wait())
            while not stop.is_set():
                receiving = asyncio.create_task(ws.receive())
                await asyncio.wait({receiving, stopping}, return_when=asyncio.FIRST_COMPLETED)
                if not receiving.done():
                    receiving.cancel()
                    break
                msg = receiving.result()
                if msg.type != aiohttp.WSMsgType.TEXT:
                    raise RuntimeError(f"the console closed the connection ({msg.type.name}: {msg.extra})")
                got = time.time()
                frame = json.loads(msg.data)
                frames += 1
                nbytes += len(msg.data)
                newest = max((cols["t"][-1] for cols in frame["series"].values()), default=None)
                points += sum(len(cols["t"]) for cols in frame["series"].values())
                if newest is not None:
                    ages.append(1e3 * (got - newest))
            window = time.monotonic() - t0
    return {"frames": frames, "frames_per_s": frames / window if window > 0 else None,
            "points": points, "bytes": nbytes, "window_s": window,
            "sample_to_watcher_ms": summary(ages)}


def main(argv: list[str] | None = None) -> int:
    """``watch URL``: exit 0 after SIGINT/SIGTERM with the JSON line, 1 on a lost console."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or not argv[0].startswith(("http://", "https://")):
        print("usage: python -m maglev_console.watch http://HOST:PORT/[?token=TOKEN]", file=sys.stderr)
        return 2

    async def run() -> dict:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        return await watch(argv[0], stop)

    try:
        result = asyncio.run(run())
    except Exception as exc:  # noqa: BLE001 - reported, exit 1
        print(f"watch: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
