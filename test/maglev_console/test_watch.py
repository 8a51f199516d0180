"""The console's watcher (maglev_console.watch): a client that reads every frame, as a page."""

import asyncio
import os

import pytest
from aiohttp.test_utils import TestServer

from maglev_console.server import build_app
from maglev_console.watch import watch, ws_url

pytestmark = pytest.mark.graph


def test_ws_url_keeps_the_token():
    assert ws_url("http://127.0.0.1:8080/") == "ws://127.0.0.1:8080/ws"
    assert ws_url("http://[::1]:81/?token=abc") == "ws://[::1]:81/ws?token=abc"
    assert ws_url("https://rig.local/") == "wss://rig.local/ws"


def test_watch_reads_the_frames_of_a_console(ros_env):
    from maglev_console.rig import ConsoleClient

    client = ConsoleClient(f"no_rig_{os.getpid()}")

    async def main():
        async with TestServer(build_app(client)) as server:
            stop = asyncio.Event()
            task = asyncio.create_task(watch(str(server.make_url("/")), stop))
            await asyncio.sleep(1.0)  # frames every 20 ms meanwhile
            stop.set()
            return await asyncio.wait_for(task, 30.0)

    try:
        result = asyncio.run(main())
    finally:
        client.close()
    assert result["frames"] > 0 and result["bytes"] > 0
    assert result["points"] == 0 and result["sample_to_watcher_ms"]["n"] == 0  # no rig: nothing plotted


def test_watch_fails_without_a_console():
    async def main():
        return await watch("http://127.0.0.1:9/", asyncio.Event())

    with pytest.raises(Exception, match="Cannot connect|Connect"):
        asyncio.run(main())
