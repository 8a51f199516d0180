"""The one control loop (maglev_model.loop) in every host gives the same estimates and
commands, bit for bit: the separate-process callbacks (raw_sample -> estimator ->
state_estimate on DDS -> controller -> actuator_command on DDS), the composed host
(:class:`maglev_bringup.composed.RigHost`: the nodes' stages by calls, no subscription),
and the pure loop of the offline runs (ObserverStage, ControllerStage), each closing
the loop on its own simulated rig (same seed): the three rigs stay identical through
lift-off and levitation."""

import numpy as np


def test_the_loop_answers_alike_in_every_host(ros_env, config_dir):
    import rclpy
    from builtin_interfaces.msg import Time
    from maglev_bringup import offline
    from maglev_bringup.composed import RigHost
    from maglev_control.controller_node import ControllerNode
    from maglev_estimator.estimator_node import EstimatorNode
    from maglev_model.loop import ControlLoop, ControllerStage, ObserverStage
    from maglev_model.params import default_params_path, load_params
    from maglev_msgs.msg import ActuatorCommand, RawSample, StateEstimate
    from maglev_ros.messages import fill_raw_sample
    from maglev_ros.qos import CONTROL
    from maglev_ros.stamps import Stamped, stamp_seconds
    from maglev_sim.rig import Rig
    from rclpy.executors import SingleThreadedExecutor

    params = load_params(default_params_path())
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    nodes = []
    try:
        def node_pair(ns, **kw):
            est = EstimatorNode(context=ctx, namespace=ns, cli_args=[
                "--ros-args", "--params-file", str(config_dir / "estimator.yaml"),
                "-p", "hall_steady:=model"], **kw.get("estimator", {}))
            ctl = ControllerNode(context=ctx, namespace=ns, cli_args=[
                "--ros-args", "--params-file", str(config_dir / "controller.yaml")],
                **kw.get("controller", {}))
            nodes.extend((est, ctl))
            assert ctl.core.request("levitate", "") == (True, "")
            return est, ctl

        # A: the separate processes' callbacks, the messages through DDS
        est_a, ctl_a = node_pair("/loop_callbacks")
        listener = rclpy.create_node("loop_listener", namespace="/loop_callbacks", context=ctx)
        nodes.append(listener)
        got = {"state_estimate": [], "actuator_command": []}
        listener.create_subscription(StateEstimate, "state_estimate", got["state_estimate"].append, CONTROL)
        listener.create_subscription(ActuatorCommand, "actuator_command", got["actuator_command"].append,
                                     CONTROL)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(listener)

        def take(topic, seq):
            for _ in range(2000):
                if got[topic] and got[topic][-1].seq == seq:
                    return got[topic][-1]
                executor.spin_once(timeout_sec=0.01)
            raise AssertionError(f"no {topic} for seq {seq}")

        # B: the composed host with a stand-in for the sim node (its answer and frame_id)
        host = RigHost("sim")
        est_b, ctl_b = node_pair("/loop_host", estimator=host.stage_kwargs("estimator"),
                                 controller=host.stage_kwargs("controller"))
        assert not [s for n in (est_b, ctl_b) for s in n.subscriptions
                    if s.topic_name.endswith(("raw_sample", "state_estimate"))]
        answers = []

        class _SimStandIn:
            values = {"frame_id": "magnet"}

            def answer(self, cmd, seq):
                answers.append((seq, cmd))

        host.attach(est_b, ctl_b)
        host.bind(_SimStandIn())

        # C: the pure loop (offline's), its samples at the same stamps
        rig_c = Rig(params)
        rig_c.reset(seed=3)
        stamp_of = {}

        class _StampedRig:
            def read(self, time, period):
                s = rig_c.sample()
                return Stamped(s, stamp_seconds(stamp_of[s.seq]))

            def write(self, time, period, command):
                rig_c.step(command, period)

        ctl_c = offline.make_controller(params, 1e-3)
        assert ctl_c.request("levitate", "") == (True, "")
        loop = ControlLoop(_StampedRig(), ObserverStage(offline.make_observer(params, 1e-3)),
                           ControllerStage(ctl_c))

        rig_a, rig_b = Rig(params), Rig(params)
        rig_a.reset(seed=3)
        rig_b.reset(seed=3)
        modes = set()
        for k in range(1800):                     # lift-off (1.3 s), then levitation
            ns = 10**9 + k * 10**6 + 137          # a wall-clock-like stamp
            stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
            sa, sb = rig_a.sample(), rig_b.sample()
            stamp_of[sa.seq] = stamp
            raw = RawSample()
            raw.header.stamp, raw.header.frame_id = stamp, "magnet"
            est_a._on_sample(fill_raw_sample(raw, sa))
            ctl_a._on_estimate(take("state_estimate", sa.seq))
            msg_cmd = take("actuator_command", sa.seq)
            host._on_sample(sb, stamp)
            seq_b, cmd_b = answers[-1]
            loop.cycle(stamp_seconds(stamp), sa.period)
            cmd_c = loop.command
            assert seq_b == sa.seq == sb.seq
            np.testing.assert_array_equal(est_b.last_estimate.state, est_a.last_estimate.state)
            np.testing.assert_array_equal(loop.estimate.state, est_a.last_estimate.state)
            for cmd in (cmd_b, cmd_c):
                assert (cmd.coil_voltage, list(cmd.slider_velocity), cmd.enable) == \
                    (msg_cmd.coil_voltage, list(msg_cmd.slider_velocity), msg_cmd.enable)
            assert ctl_a.core.mode == ctl_b.core.mode == ctl_c.mode
            modes.add(ctl_b.core.mode_name)
            rig_a.step(msg_cmd, sa.period)
            rig_b.step(cmd_b, sb.period)
            np.testing.assert_array_equal(rig_a.state, rig_b.state)
            np.testing.assert_array_equal(rig_a.state, rig_c.state)
        assert modes >= {"liftoff", "levitate"}, modes
        assert abs(est_b.last_estimate.state[0]) < 2e-4     # levitating near the nominal gap
        assert (est_b.samples, est_b.seq_gaps) == (est_a.samples, est_a.seq_gaps) == (1800, 0)
        assert est_b.commands == 1800 and est_b.command_lag == 0
        assert host.last_sample_time() == stamp_seconds(stamp)
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
