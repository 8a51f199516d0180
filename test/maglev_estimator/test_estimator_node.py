"""The ``estimator`` node in a ROS graph: same-seq answers, calibration service, shutdown."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import time

import pytest

from maglev_model.hall import hall_steady_voltages
from maglev_model.params import load_params

CLIENT = r'''
import json, sys, time
import numpy as np
import rclpy
from rclpy.node import Node
from maglev_msgs.msg import RawSample, StateEstimate, ControllerStatus
from maglev_msgs.srv import Calibrate

I_eq, E1 = float(sys.argv[1]), float(sys.argv[2])
H = [float(v) for v in sys.argv[3:7]]
rclpy.init()
node = rclpy.create_node("estimator_test_client")
pub = node.create_publisher(RawSample, "raw_sample", 10)
spub = node.create_publisher(ControllerStatus, "controller_status", 10)
got = {}
node.create_subscription(StateEstimate, "state_estimate", lambda m: got.__setitem__(m.seq, m), 100)
cli = node.create_client(Calibrate, "estimator/calibrate")
rng = np.random.default_rng(0)
seq = 0
def send():
    global seq
    m = RawSample()
    m.seq = seq
    m.header.stamp.sec, m.header.stamp.nanosec = seq // 1000, (seq % 1000) * 1000000
    m.period = 1e-3
    m.current = I_eq + rng.normal(0, 2e-3)
    m.hall = [h + rng.normal(0, 2e-3) for h in H]
    m.coil_voltage = E1
    m.enabled = True
    pub.publish(m)
    seq += 1
def status(law):
    s = ControllerStatus(); s.mode = ControllerStatus.MODE_LEVITATE; s.mode_name = "LEVITATE"
    s.levitation_law = law; spub.publish(s)
deadline = time.monotonic() + 20
while pub.get_subscription_count() == 0 or not cli.service_is_ready():
    rclpy.spin_once(node, timeout_sec=0.05)
    assert time.monotonic() < deadline, "estimator not found"
for k in range(300):  # lockstep: each sample waits for its answer
    send()
    t_end = time.monotonic() + 1.0
    while k not in got and time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.01)
answered = sorted(got)
x_max = max(abs(got[k].state[0]) for k in got) if got else None
def call(duration, law):
    t_end = time.monotonic() + 0.5  # let older statuses drain before asking
    while time.monotonic() < t_end:
        status(law); rclpy.spin_once(node, timeout_sec=0.01)
    fut = cli.call_async(Calibrate.Request(duration=duration, write=True))
    t_end = time.monotonic() + 10
    while not fut.done() and time.monotonic() < t_end:
        send(); status(law); rclpy.spin_once(node, timeout_sec=0.001)
    return fut.result()
r1 = call(0.2, "lqg")
r2 = call(0.2, "lqi")
print("RESULT " + json.dumps(dict(answered=answered[:5], n=len(answered), valid=all(got[k].valid for k in got),
    x_max=x_max, refused=[r1.success, r1.reason], ok=[r2.success, r2.reason, list(r2.hall_mean),
    r2.written_file, r2.backup_file])), flush=True)
node.destroy_node(); rclpy.shutdown()
'''


def _env(ros_env, domain):
    env = dict(ros_env)
    env["ROS_DOMAIN_ID"] = str(domain)
    return env


@pytest.mark.graph
def test_estimator_node_answers_and_calibrates(repo_root, config_dir, ros_env, ros_process, tmp_path):
    env = _env(ros_env, 71)
    plant = tmp_path / "plant.yaml"
    shutil.copy(config_dir / "plant.yaml", plant)
    params = load_params(plant)
    H = hall_steady_voltages(params, "model")  # the readings the client sends at the equilibrium
    exe = repo_root / "install/maglev_estimator/lib/maglev_estimator/estimator"
    est = ros_process([exe, "--ros-args", "--params-file", config_dir / "estimator.yaml",
                       "-p", f"plant_file:={plant}", "-p", "hall_steady:=model"], env=env)
    assert est.wait_for_output("estimator: profile source", timeout=30), est.output()
    client = ros_process([sys.executable, "-c", CLIENT, str(params.plant.I_eq), str(params.plant.E1),
                          *map(str, H)], env=env)
    deadline = time.monotonic() + 60
    while client.returncode is None and time.monotonic() < deadline:
        time.sleep(0.1)
    out = client.output()
    assert client.returncode == 0, out
    res = json.loads(out.split("RESULT ", 1)[1].splitlines()[0])
    assert res["n"] == 300 and res["answered"] == [0, 1, 2, 3, 4], res
    assert res["valid"] and res["x_max"] < 0.2e-3, res
    assert res["refused"][0] is False and "'lqi'" in res["refused"][1], res
    ok, reason, hall_mean, written, backup = res["ok"]
    assert ok, reason
    assert hall_mean == pytest.approx(list(H), abs=2e-3)
    assert written == str(plant) and os.path.exists(backup)
    assert load_params(plant).hall.H1 == pytest.approx(hall_mean, abs=1e-5)
    os.killpg(est.pgid, signal.SIGINT)
    deadline = time.monotonic() + 10
    while est.returncode is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert est.returncode == 0, est.output()
    assert "estimator: stopped" in est.output()


@pytest.mark.graph
def test_estimator_help_and_bad_parameter(repo_root, ros_env, ros_process):
    exe = repo_root / "install/maglev_estimator/lib/maglev_estimator/estimator"
    env = _env(ros_env, 72)
    h = ros_process([exe, "--help"], env=env)
    deadline = time.monotonic() + 20
    while h.returncode is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert h.returncode == 0 and "kalman_accurate.q_diag" in h.output(), h.output()
    bad = ros_process([exe, "--ros-args", "-p", "weights_profile:=fast"], env=env)
    deadline = time.monotonic() + 20
    while bad.returncode is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert bad.returncode == 1 and "weights_profile" in bad.output(), bad.output()


def test_shutdown_during_a_calibration_answers_it(ros_env):
    """close() during a calibration releases the waiting request with the reason
    (it called a ``_cal_done`` event that no longer exists: AttributeError)."""
    import rclpy
    from maglev_estimator.calibration import MODE_LEVITATE
    from maglev_estimator.estimator_node import EstimatorNode
    from maglev_msgs.msg import ControllerStatus
    from maglev_msgs.srv import Calibrate

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        node = EstimatorNode(context=ctx, namespace=f"/cal_{time.monotonic_ns() % 10**6}")
        node.status = ControllerStatus(mode=MODE_LEVITATE, levitation_law="lqi")
        request = Calibrate.Request(duration=1.0, write=False)
        pending = node._on_calibrate(request, Calibrate.Response())
        pending.send(None)                     # started: waits for its samples
        assert node._cal_avg is not None
        node.close()
        with pytest.raises(StopIteration) as done:
            pending.send(None)
        response = done.value.value
        assert not response.success and response.reason == "estimator shutting down"
        assert node._cal_avg is None
        node.close()                           # idle: nothing to release
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
