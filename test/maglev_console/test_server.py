"""The console's HTTP side (maglev_console.server): who may use it, and malformed requests.

The app runs on a real :class:`maglev_console.rig.ConsoleClient` in a namespace with no rig:
a request that got past the checks would reach the rig's service and be answered 503 (not
available), so a 400 shows that it was stopped before anything was called.
"""

import asyncio
import json
import os
import re
import urllib.error
import urllib.request

import pytest
from aiohttp.test_utils import TestClient, TestServer

from maglev_console.server import build_app, is_loopback, parse_action
from maglev_model.validation import ParameterError

pytestmark = pytest.mark.graph


@pytest.fixture
def client(ros_env):
    from maglev_console.rig import ConsoleClient

    c = ConsoleClient(f"no_rig_{os.getpid()}")
    yield c
    c.close()


def _run(app, scenario):
    async def main():
        async with TestClient(TestServer(app)) as http:
            return await scenario(http)

    return asyncio.run(main())


def test_token_guards_every_route(client):
    async def scenario(http):
        out = {}
        for path in ("/", "/ws", "/api/state", "/static/console.js"):
            out[path] = (await http.get(path)).status
        r = await http.post("/api/action", json={"action": "estop"})
        out["post"] = r.status, (await r.json())["error"]
        out["wrong"] = (await http.get("/api/state?token=nope")).status
        r = await http.get("/?token=s3cret")
        out["query"] = r.status, r.cookies.get("maglev_console_token").value
        out["cookie"] = (await http.get("/api/state")).status  # the cookie from the last answer
        http.session.cookie_jar.clear()
        out["bearer"] = (await http.get("/api/state", headers={"Authorization": "Bearer s3cret"})).status
        ws = await http.ws_connect("/ws", headers={"Authorization": "Bearer s3cret"})
        out["hello"] = json.loads((await ws.receive()).data)
        await ws.close()
        return out

    out = _run(build_app(client, token="s3cret"), scenario)
    assert all(out[p] == 401 for p in ("/", "/ws", "/api/state", "/static/console.js")), out
    assert out["post"][0] == 401 and "token" in out["post"][1]
    assert out["wrong"] == 401
    assert out["query"] == (200, "s3cret")
    assert out["cookie"] == 200 and out["bearer"] == 200
    assert out["hello"]["type"] == "hello" and out["hello"]["namespace"] == "/" + client.namespace
    assert set(out["hello"]["names"]) == {"estimate", "truth", "coil", "slider", "reference"}


BAD = [
    (b"not json", "JSON"),
    (b'{"action": "move", "distance_y": NaN, "max_speed": 0.2}', "NaN"),
    (b"[1, 2]", "request"),
    (b'{"distance_y": 0.1}', "action"),
    (b'{"action": "fly"}', "'fly'"),
    (b'{"action": "move", "distance_y": 0.1}', "max_speed"),
    (b'{"action": "move", "distance_y": 0.1, "max_speed": -0.2}', "max_speed"),
    (b'{"action": "move", "distance_y": "far", "max_speed": 0.2}', "distance_y"),
    (b'{"action": "move", "distance_y": 0.1, "max_speed": 0.2, "speed": 1}', "speed"),
    (b'{"action": "estop", "now": true}', "now"),
    (b'{"action": "calibrate", "duration": 0}', "duration"),
    (b'{"action": "calibrate", "duration": 5, "write": "yes"}', "write"),
    (b'{"action": "impulse", "force_y": 0.5}', "duration"),
    (b'{"action": "liftoff", "law": "pid"}', "law"),
]


def test_malformed_requests_are_refused_before_any_service_call(client):
    async def scenario(http):
        answers = []
        for body, _word in BAD:
            r = await http.post("/api/action", data=body, headers={"Content-Type": "application/json"})
            answers.append((r.status, await r.json()))
        r = await http.post("/api/action", json={"action": "move", "distance_y": 0.1, "max_speed": 0.2})
        answers.append((r.status, await r.json()))
        r = await http.post("/api/action", json={"action": "estop"},
                            headers={"Origin": "http://evil.example"})
        answers.append((r.status, await r.json()))
        answers.append(((await http.get("/api/nothing")).status, None))
        return answers

    answers = _run(build_app(client), scenario)
    for (body, word), (status, answer) in zip(BAD, answers):
        assert status == 400, (body, status, answer)
        assert word in answer["error"], (body, answer)
    status, answer = answers[len(BAD)]  # well-formed: reaches the (absent) service
    assert status == 503 and "controller/move" in answer["reason"] and "not available" in answer["reason"]
    assert answers[len(BAD) + 1][0] == 403
    assert answers[len(BAD) + 2][0] == 404


def test_parse_action_returns_si_values():
    assert parse_action({"action": "move", "distance_y": 0.1, "max_speed": 0.2}) == (
        "move", {"distance_y": 0.1, "distance_z": 0.0, "max_speed": 0.2})
    assert parse_action({"action": "impulse", "force_y": 0.5, "duration": 0.01})[1] == {
        "force_x": 0.0, "force_y": 0.5, "force_z": 0.0, "duration": 0.01}
    assert parse_action({"action": "liftoff"}) == ("liftoff", {"law": ""})
    with pytest.raises(ParameterError, match="max_speed"):
        parse_action({"action": "move", "distance_y": 0.1, "max_speed": float("inf")})


def test_loopback_addresses():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("rig.local")


@pytest.mark.slow
def test_console_off_loopback_prints_a_token_and_needs_it(ros_process, repo_root):
    exe = repo_root / "install/maglev_console/lib/maglev_console/console"
    proc = ros_process([exe, "--ns", f"no_rig_{os.getpid()}", "--host", "0.0.0.0", "--port", "0"])
    assert proc.wait_for_output("console: token", timeout=120), proc.output()
    url = re.search(r"at (http://\S+)", proc.output()).group(1)
    token = re.search(r"token=(\S+)", url).group(1)
    port = re.search(r":(\d+)/", url).group(1)
    with pytest.raises(urllib.error.HTTPError) as refused:
        urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10)
    assert refused.value.code == 401
    page = urllib.request.urlopen(f"http://127.0.0.1:{port}/?token={token}", timeout=10).read().decode()
    assert "EMERGENCY STOP" in page and "uPlot.iife.min.js" in page


@pytest.mark.parametrize("args, word", [(["--port", "70000"], "port"), (["--ns", "bad ns"], "namespace")])
def test_console_bad_arguments_exit_2(ros_process, repo_root, args, word):
    proc = ros_process([repo_root / "maglev", "console", *args])
    assert proc.popen.wait(timeout=120) == 2
    assert word in proc.output()


def test_a_change_of_the_rig_sends_a_frame_at_once(client, monkeypatch):
    """The client's ``on_change`` (from its ROS thread) wakes the frame loop: with a period
    of an hour, the only frame that comes is the one the change asked for."""
    import threading

    from maglev_console import server

    monkeypatch.setattr(server, "FRAME_PERIOD", 3600.0)

    async def scenario(http):
        ws = await http.ws_connect("/ws")
        assert json.loads((await ws.receive()).data)["type"] == "hello"
        with pytest.raises(asyncio.TimeoutError):
            await ws.receive(timeout=1.0)          # no change, no frame
        on_change = server.wake_on_change(asyncio.get_running_loop(), http.server.app[server.WAKE_KEY])
        threading.Thread(target=on_change).start()  # as the ROS thread calls it
        frame = json.loads((await ws.receive(timeout=30.0)).data)
        await ws.close()
        return frame

    frame = _run(build_app(client), scenario)
    assert frame["type"] == "frame" and frame["state"]["namespace"] == "/" + client.namespace
    assert frame["series"] == {} and not frame["state"]["connected"]  # no rig in this namespace
