"""The real graph in lockstep: sim + estimator + controller as separate processes.

Levitate through ``controller/set_mode``, the thesis impulses through
``sim/inject_disturbance``, bounds from ``ground_truth`` (the same metric
functions as ``./maglev simulate``); then SIGTERM to the ``sim_rig`` entry
script leaves no child alive.
"""

import os
import re
import signal
import subprocess
import time

import pytest

from maglev_analysis import metrics as M
from maglev_bringup import graph as G

pytestmark = [pytest.mark.graph, pytest.mark.slow]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.timeout(900)  # lockstep speed is the machine's: generous under load
def test_lockstep_graph_levitates_and_damps_the_impulses(lockstep_session):
    graph, client, ses = lockstep_session
    ses.connect()
    t0 = ses.levitate(settle=0.5)
    ses.impulses(t0, after=2.5)
    summary = ses.summary()
    client.close()
    codes = graph.stop()
    pids = [c.pid for c in graph.children]
    assert not [p for p in pids if _alive(p)]
    m = summary["metrics"]
    print("graph lockstep:", summary["steps"], "steps,", f"{summary['steps_per_second']:.0f} steps/s",
          "max|x|", m["max_abs_x_m"], "ring-down", m["ring_down_time_s"], "codes", codes)
    assert summary["samples"] > 5000
    # |x| from the settled levitation on (the lift-off transient is the controller's own test)
    gt = client.truth()
    max_x = M.max_abs(gt[:, 2], gt[:, 0], t_start=t0)
    assert max_x <= 1.0e-3, max_x
    assert m["touched_pole_face"] is False
    for axis in ("y", "z"):
        rd = m["ring_down_time_s"][axis]
        # 2 s, twice the LQG's 0.97 s: the graph runs the default levitation law (issue 19 may
        # change it); each law's own ring-down is checked offline (test_offline, ./maglev fidelity)
        assert rd is not None and rd <= 2.0, m["ring_down"]
        for r in m["ring_down"]:
            assert r[f"peak_{axis}_m"] > 0.3e-3, r  # the impulses reached the ball
    # ground truth is not in the lockstep loop (the sim waits for the controller only):
    # under load the client may miss a few, never many
    seq = gt[:, 1]
    assert seq.size / (seq[-1] - seq[0] + 1) > 0.95


def test_sigterm_to_sim_rig_stops_every_node(repo_root, ros_env, tmp_path, graph_nodes):
    exe = G.find_executable("maglev_bringup", "sim_rig", repo_root)
    out = tmp_path / "sim_rig.out"
    with open(out, "wb") as log:
        proc = subprocess.Popen([str(exe), "--ns", f"term_{os.getpid()}", "--log-dir",
                                 str(tmp_path / "logs"), "--compose", "separate"], env=ros_env, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and "sim_rig: running" not in out.read_text():
            assert proc.poll() is None, out.read_text()
            time.sleep(0.1)
        text = out.read_text()
        pids = [int(p) for p in re.findall(r"\w+ \((\d+)\)", text.split("sim_rig: started", 1)[1]
                                           .splitlines()[0])]
        assert len(pids) == 3, text
        time.sleep(3.0)  # let the nodes come up and talk (DDS participants, shm segments)
        assert all(_alive(p) for p in pids), text
        os.kill(proc.pid, signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, out.read_text()
        assert not [p for p in pids if _alive(p)], out.read_text()
        # nothing left in any child's process group either
        assert not [p for pid in pids for p in G._group_members(pid)]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
