"""The ``controller`` node: --help without a graph, parameter rejection, one command per estimate, services."""

import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.graph

EXE = "install/maglev_control/lib/maglev_control/controller"


def _env(ros_env, domain):
    env = dict(ros_env)
    env["ROS_DOMAIN_ID"] = str(domain)
    return env


def _wait_exit(proc, timeout=30.0):
    deadline = time.monotonic() + timeout
    while proc.returncode is None and time.monotonic() < deadline:
        time.sleep(0.05)
    return proc.returncode


def test_controller_help_and_bad_parameter(repo_root, ros_env, ros_process):
    exe = repo_root / EXE
    env = _env(ros_env, 81)
    h = ros_process([exe, "--help"], env=env)
    assert _wait_exit(h) == 0, h.output()
    out = h.output()
    assert "usage: controller" in out and "lqi.q_integral" in out and "conveyor.servo_mode" in out
    bad = ros_process([exe, "--ros-args", "-p", "levitation_law:=pid"], env=env)
    assert _wait_exit(bad) == 1 and "levitation_law" in bad.output(), bad.output()


CLIENT = textwrap.dedent("""
    import sys, time
    import rclpy
    from maglev_msgs.msg import ActuatorCommand, ControllerStatus, StateEstimate
    from maglev_msgs.srv import Move, SetMode
    from maglev_ros.qos import CONTROL, STATUS
    from rcl_interfaces.srv import SetParameters
    from rcl_interfaces.msg import Parameter, ParameterValue, ParameterType
    from std_srvs.srv import Trigger

    rclpy.init()
    node = rclpy.create_node("controller_test_client")
    got = {}
    status = []
    sub = node.create_subscription(ActuatorCommand, "actuator_command", lambda m: got.__setitem__(m.seq, m),
                                   CONTROL)
    node.create_subscription(ControllerStatus, "controller_status", lambda m: status.append(m), STATUS)
    pub = node.create_publisher(StateEstimate, "state_estimate", CONTROL)
    clients = {n: node.create_client(t, "controller/" + n) for n, t in
               (("set_mode", SetMode), ("move", Move), ("cancel_move", Trigger))}
    params = node.create_client(SetParameters, "controller/set_parameters")

    def call(client, req):
        assert client.wait_for_service(timeout_sec=20.0)
        fut = client.call_async(req)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=20.0)
        return fut.result()

    deadline = time.monotonic() + 20
    while (pub.get_subscription_count() == 0 or sub.get_publisher_count() == 0) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    for _ in range(20):
        rclpy.spin_once(node, timeout_sec=0.05)
    seq = 0
    def send(n):
        global seq
        for _ in range(n):
            m = StateEstimate()
            m.seq = seq
            m.header.stamp.sec = seq // 1000
            m.header.stamp.nanosec = (seq % 1000) * 1000000
            m.current = 0.0
            m.valid = True
            pub.publish(m)
            t_end = time.monotonic() + 2.0  # lockstep-like: the next estimate after the answer
            while seq not in got and time.monotonic() < t_end:
                rclpy.spin_once(node, timeout_sec=0.01)
            seq += 1
    send(50)
    t_end = time.monotonic() + 5
    while len(got) < 50 and time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print("answered", len(got), "of", seq, flush=True)
    assert all(k in got for k in range(seq)), sorted(set(range(seq)) - set(got))
    assert not got[10].enable and got[10].coil_voltage == 0.0  # idle: coil off
    r = call(clients["set_mode"], SetMode.Request(request=SetMode.Request.REQUEST_LAND))
    print("land:", r.success, r.reason, flush=True)
    assert not r.success and "nothing to land" in r.reason and r.mode == 0
    r = call(clients["move"], Move.Request(distance_y=0.1, max_speed=0.2))
    print("move:", r.accepted, r.reason, flush=True)
    assert not r.accepted and "levitate" in r.reason
    r = call(clients["cancel_move"], Trigger.Request())
    assert not r.success and r.message
    r = call(clients["set_mode"], SetMode.Request(request=SetMode.Request.REQUEST_LEVITATE, levitation_law="pid"))
    assert not r.success and "levitation_law" in r.reason
    r = call(clients["set_mode"], SetMode.Request(request=SetMode.Request.REQUEST_LEVITATE))
    print("levitate:", r.success, r.reason, r.mode, flush=True)
    assert r.success and r.mode == 1
    send(20)
    t_end = time.monotonic() + 5
    while seq - 1 not in got and time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    assert got[seq - 1].enable  # pre-charge: coil on
    bad = Parameter(name="levitation_law", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                                  string_value="pid"))
    res = call(params, SetParameters.Request(parameters=[bad]))
    print("set levitation_law:=pid:", res.results[0].successful, res.results[0].reason, flush=True)
    assert not res.results[0].successful and "levitation_law" in res.results[0].reason
    ro = Parameter(name="loop_period", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.002))
    res = call(params, SetParameters.Request(parameters=[ro]))
    assert not res.results[0].successful
    r = call(clients["set_mode"], SetMode.Request(request=SetMode.Request.REQUEST_ESTOP))
    assert r.success and r.mode == 4
    t_end = time.monotonic() + 3
    while not any(s.mode == 4 for s in status) and time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    assert any(s.mode == 4 and s.mode_name == "estop" for s in status)
    print("CLIENT OK", flush=True)
""")


def test_controller_node_answers_every_estimate_and_services(repo_root, config_dir, ros_env, ros_process, tmp_path):
    env = _env(ros_env, 82)
    node = ros_process([repo_root / EXE, "--ros-args", "--params-file", config_dir / "controller.yaml"], env=env)
    assert node.wait_for_output("controller: law gap_integral", timeout=60), node.output()
    script = tmp_path / "client.py"
    script.write_text(CLIENT)
    client = ros_process([sys.executable, script], env=env)
    code = _wait_exit(client, timeout=120)
    assert code == 0 and "CLIENT OK" in client.output(), client.output() + "\n--- node ---\n" + node.output()
    assert node.returncode is None, node.output()
    assert node.stop() == 0, node.output()
    # each mode change is in the node's log; ESTOP as an error
    out = node.output()
    assert "[INFO]" in out.split("controller: mode liftoff at seq")[0].splitlines()[-1], out
    assert "[ERROR]" in out.split("controller: mode estop at seq")[0].splitlines()[-1], out


def test_watchdog_counts_the_rigs_samples_when_composed_with_it(ros_env):
    """Composed with the sim (the host passes ``sample_clock``), the estimate watchdog's
    age is the samples published since the last estimate (stamps), not the wall clock: a
    stall of the rig's own thread stops samples and estimates alike. Alone, it is the node
    clock's time since the last estimate arrived."""
    import rclpy
    from maglev_control.controller_node import ControllerNode
    from maglev_msgs.msg import StateEstimate

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        latest = [None]
        ns = f"/wd_{time.monotonic_ns() % 10**6}"
        alone = ControllerNode(context=ctx, namespace=ns + "a")
        node = ControllerNode(context=ctx, namespace=ns, sample_clock=lambda: latest[0])
        ages = []
        alone.core.watchdog = lambda age: ages.append(age)
        node.core.watchdog = lambda age: ages.append(age)     # what the node hands its core
        est = StateEstimate(seq=7)
        est.header.stamp.sec, est.header.stamp.nanosec = 100, 0
        alone._on_estimate(est)
        alone._on_watchdog()                       # alone: wall clock since the arrival
        assert 0.0 <= ages[-1] < 1.0
        node._on_estimate(est)
        latest[0] = 100.0
        time.sleep(0.05)
        node._on_watchdog()                        # the rig stalled: no sample since, age 0
        assert ages[-1] == 0.0
        latest[0] = 100.030                        # 30 samples without an estimate
        node._on_watchdog()
        assert ages[-1] == pytest.approx(0.030)
        latest[0] = None                           # no sample yet
        node._on_watchdog()
        assert ages[-1] == 0.0
        node.destroy_node()
        alone.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
