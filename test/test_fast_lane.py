"""The composed control path's fast lane (the sim's ``fast_lane``) against the messages' path:
the same samples give the same estimates and commands, bit for bit (real estimator and
controller nodes in one process, the rig in closed loop)."""

import numpy as np


def test_the_fast_lane_answers_as_the_messages_path(ros_env, config_dir):
    import rclpy
    from builtin_interfaces.msg import Time
    from maglev_bringup.composed import _LaneSample, connect_direct
    from maglev_control.controller_node import _make_node_class
    from maglev_estimator.estimator_node import EstimatorNode
    from maglev_model.params import default_params_path, load_params
    from maglev_sim.rig import Rig
    from maglev_sim.sim_node import SimNode
    from std_msgs.msg import Header

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    nodes = []
    try:
        def pair(tag):
            est = EstimatorNode(context=ctx, namespace=f"/fast_lane_{tag}", cli_args=[
                "--ros-args", "--params-file", str(config_dir / "estimator.yaml"), "-p", "hall_steady:=model"])
            ctl = _make_node_class()(context=ctx, namespace=f"/fast_lane_{tag}", cli_args=[
                "--ros-args", "--params-file", str(config_dir / "controller.yaml")])
            nodes.extend((est, ctl))
            assert ctl.core.request("levitate", "") == (True, "")
            return est, ctl

        est_a, ctl_a = pair("messages")
        est_b, ctl_b = pair("lane")
        connect_direct(est_a, ctl_a)              # the messages' path, by calls
        estimates, commands = [], []
        est_pub, cmd_pub = est_a.pub.publish, ctl_a.cmd_pub.publish
        est_a.pub.publish = lambda m: (estimates.append(m), est_pub(m))
        ctl_a.cmd_pub.publish = lambda m: (commands.append(m), cmd_pub(m))

        class _Sim:                               # SimNode.sample_message's only need
            values = {"frame_id": "magnet"}

        statuses = []                             # the lane's status, its header made on demand
        ctl_b.status_pub.publish = lambda m, _p=ctl_b.status_pub.publish: (statuses.append(m), _p(m))
        rig = Rig(load_params(default_params_path()))
        rig.reset(seed=3)
        modes = set()
        for k in range(2500):                     # lift-off (1.3 s), then levitation
            sample = rig.sample()
            ns = 10**9 + k * 10**6 + 137          # a wall-clock-like stamp
            stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
            flags = 16 if k % 97 == 5 else 0      # an extra flag now and then (late command)
            est_a._on_sample(SimNode.sample_message(_Sim(), sample, flags, stamp))
            view = _LaneSample(sample, flags, stamp)
            est = est_b.step_sample(view, sample.period)
            cmd = ctl_b.step_estimate(est)
            est_b.note_command(view.seq)
            n_status = len(statuses)
            if k % 2:                             # the sample's Header, or a function making it
                ctl_b.after_command(Header(stamp=stamp, frame_id="magnet"))
            else:
                ctl_b.after_command(lambda: Header(stamp=stamp, frame_id="magnet"))
            if len(statuses) > n_status:
                assert statuses[-1].header.stamp == stamp and statuses[-1].header.frame_id == "magnet"
                assert statuses[-1].seq == sample.seq
            est_b.finish_sample(view, est)
            msg_est, msg_cmd = estimates[-1], commands[-1]
            assert msg_est.seq == est.seq == msg_cmd.seq == sample.seq
            np.testing.assert_array_equal(msg_est.state, est.state)
            assert (msg_est.valid, msg_est.fault, msg_est.nis) == (est.valid, est.fault, est.nis)
            assert msg_cmd.coil_voltage == cmd.coil_voltage
            assert list(msg_cmd.slider_velocity) == list(cmd.slider_velocity)
            assert msg_cmd.enable == cmd.enable
            assert ctl_a.core.mode == ctl_b.core.mode
            modes.add(ctl_b.core.mode_name)
            rig.step(cmd, sample.period)
        assert modes >= {"liftoff", "levitate"}, modes
        assert ctl_b.core.mode_name == "levitate"
        assert abs(est_b.last_estimate.state[0]) < 2e-4     # levitating near the nominal gap
        assert (est_b.samples, est_b.seq_gaps) == (est_a.samples, est_a.seq_gaps) == (2500, 0)
        assert est_b.commands == 2500 and est_b.command_lag == 0
        assert len(statuses) >= 250                  # every 10th period, and each mode change
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
