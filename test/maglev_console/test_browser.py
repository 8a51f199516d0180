"""The operator's console in a real browser (headless Chromium through Selenium) against a
running simulated rig, as a person at the rig would use it.

The rig runs in lockstep: its physics then does not depend on the load of the machine (a
real-time rig on a shared, overloaded CI machine misses deadlines until the controller's
estimate watchdog lands the ball, which would test the machine, not the console), at most
1000 periods per wall second (``lockstep_max_rate``), so that the page's 10 s window holds
at least 10 s of wall time and a move takes as long as it would on the rig, or longer. Real time, what a
rig at a bench runs, is where the latencies are measured (``./maglev console --measure``
prints them); no timing is asserted here. The console is started first: it shows that it
waits for the rig, then connects when the rig comes up.
"""

import asyncio
import json
import os
import re
import subprocess

import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

#: s, generous waits: the machine is shared and real-time graphs start slowly under load
WAIT = 90.0


@pytest.fixture(scope="session")
def chromium():
    """Debian's chromium and chromium-driver, installed when missing (CI runs as root), so
    that a fresh machine runs the browser test instead of skipping it."""
    from maglev_console.browser import find_chromium

    if find_chromium() is None:
        env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
        install = ["apt-get", "install", "-y", "--no-install-recommends", "chromium", "chromium-driver"]
        if subprocess.run(install, env=env).returncode != 0:
            subprocess.run(["apt-get", "update"], env=env, check=True)
            subprocess.run(install, env=env, check=True)
    found = find_chromium()
    assert found is not None, "chromium/chromedriver still missing after apt-get install"
    return found


def _text(driver, element_id):
    return driver.find_element("id", element_id).text


def _plotted(driver, chart, line):
    """The points of one plotted line (``charts[chart].data[line]``), nulls dropped."""
    return driver.execute_script(
        "return window.maglevConsole.charts[arguments[0]].data[arguments[1]].filter(v => v != null);",
        chart, line)


def _enabled(driver, *names):
    return {n: driver.find_element("id", "btn-" + n).is_enabled() for n in names}


async def _one_frame_with_mode(url, mode):
    """A second watcher (a plain WebSocket beside the browser): the first frame showing ``mode``."""
    import aiohttp

    async with aiohttp.ClientSession() as session:
        async with session.ws_connect(url.replace("http://", "ws://") + "ws") as ws:
            hello = json.loads((await ws.receive(timeout=WAIT)).data)
            assert hello["type"] == "hello"
            while True:
                frame = json.loads((await ws.receive(timeout=WAIT)).data)
                status = frame["state"]["status"]
                if status and status["mode_name"] == mode:
                    return frame


@pytest.mark.timeout(900)
def test_console_drives_the_simulated_rig_in_a_browser(chromium, ros_process, repo_root, ros_env, tmp_path,
                                                        graph_nodes):
    from maglev_bringup import graph as G
    from maglev_console.browser import headless_chromium
    from selenium.webdriver.support.ui import WebDriverWait

    ns = f"console_{os.getpid()}"
    console = ros_process([repo_root / "install/maglev_console/lib/maglev_console/console",
                           "--ns", ns, "--port", "0"])
    assert console.wait_for_output("console: rig", timeout=WAIT), console.output()
    url = re.search(r"at (http://\S+)", console.output()).group(1)
    graph = G.Graph(G.sim_graph("lockstep", "sim", root=repo_root, compose="all", executor="events",
                                sim_parameters={"lockstep_max_rate": 1000.0}),
                    namespace=ns, env=ros_env, root=repo_root, log_dir=tmp_path / "logs")
    driver = headless_chromium()
    wait = WebDriverWait(driver, WAIT, poll_frequency=0.05)

    def mode_is(mode):
        wait.until(lambda d: _text(d, "mode") == mode,
                   message=f"mode {mode} not shown (shown: {_text(driver, 'mode')!r}, "
                           f"reply: {_text(driver, 'reply')!r})")

    try:
        driver.get(url)
        # started before the rig: the page is served at once and says it waits
        wait.until(lambda d: "waiting for the rig /" + ns in _text(d, "connection"))
        assert _enabled(driver, "liftoff", "move") == {"liftoff": False, "move": False}
        assert driver.find_element("id", "btn-estop").is_displayed()
        graph.start()
        mode_is("IDLE")
        assert "connected" in _text(driver, "connection")
        assert _enabled(driver, "liftoff", "land", "move", "cancel", "reset") == {
            "liftoff": True, "land": False, "move": False, "cancel": False, "reset": False}
        # the nodes that publish /diagnostics (the sim, the estimator) show their level and message
        # (under heavy load the real-time sim defers its reports: STALE is a level shown too)
        wait.until(lambda d: len(re.findall(rf"(?:OK|WARN|ERROR|STALE)\s+/{ns}/(?:sim|estimator):",
                                            _text(d, "diagnostics"))) == 2,
                   message=f"diagnostics shown: {_text(driver, 'diagnostics')!r}")
        # several watchers at once: a second one gets the same frames
        frame = asyncio.run(_one_frame_with_mode(url, "IDLE"))
        assert frame["state"]["namespace"] == "/" + ns and frame["state"]["connected"]

        driver.find_element("id", "btn-liftoff").click()
        mode_is("LEVITATE")
        assert _enabled(driver, "liftoff", "land", "move") == {"liftoff": False, "land": True, "move": True}
        # the ball is held at the nominal gap: the plotted true x within 0.5 mm of it
        wait.until(lambda d: abs(_plotted(d, "position", 4)[-1]) < 0.5,
                   message=f"true x not at the gap: {_plotted(driver, 'position', 4)[-5:]} mm")
        ys0 = _plotted(driver, "slider", 1)[-1]

        # a 0.1 m move: progress to DONE while the plotted slider y follows
        for field, value in (("move-dy", "100"), ("move-dz", "0"), ("move-speed", "200")):
            box = driver.find_element("id", field)
            box.clear()
            box.send_keys(value)
        driver.find_element("id", "btn-move").click()
        seen = []  # every plotted slider y read while the move runs (the window scrolls on)

        def progress_is(d, state):
            seen.extend(_plotted(d, "slider", 1))
            return state in _text(d, "progress-state")

        wait.until(lambda d: progress_is(d, "RUNNING") or progress_is(d, "DONE"))
        driver.save_screenshot(str(tmp_path / "console-move.png"))
        wait.until(lambda d: progress_is(d, "DONE"))
        assert "move accepted" in _text(driver, "reply")
        wait.until(lambda d: abs(_plotted(d, "slider", 1)[-1] - ys0 - 100.0) < 0.5,
                   message=f"plotted slider y did not reach {ys0 + 100.0:.1f} mm")
        # ... through the way between: the page plotted the slider on its way, not a jump
        # (read while the move ran: on a loaded host the 10 s window has scrolled past it by now)
        assert any(20.0 < v - ys0 < 80.0 for v in seen), seen[-20:]
        assert abs(_plotted(driver, "slider", 2)[-1]) < 0.5  # z held

        # a 5 m move: refused with the controller's own reason (beyond the slider's travel)
        box = driver.find_element("id", "move-dy")
        box.clear()
        box.send_keys("5000")
        driver.find_element("id", "btn-move").click()
        wait.until(lambda d: "refused" in _text(d, "reply"))
        assert "travel" in _text(driver, "reply"), _text(driver, "reply")
        assert "DONE" in _text(driver, "progress-state")  # nothing started

        # emergency stop: coil off, the ball falls onto the support (x down to +1.5 mm)
        driver.find_element("id", "btn-estop").click()
        mode_is("ESTOP")
        wait.until(lambda d: _plotted(d, "position", 4)[-1] > 1.0,
                   message="plotted true x did not reach the support")
        wait.until(lambda d: _plotted(d, "coil", 1)[-1] < 0.05)  # coil current gone
        assert _enabled(driver, "liftoff", "land", "reset") == {"liftoff": False, "land": False, "reset": True}
        driver.save_screenshot(str(tmp_path / "console-estop.png"))
        assert not [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    except BaseException:
        driver.save_screenshot(str(tmp_path / "console-failure.png"))
        raise
    finally:
        driver.quit()
        graph.stop()
