"""QoS profiles of the graph, in one place.

The control path (samples, estimates, commands) carries one message per
period that is useless once the next one exists: KEEP_LAST with a short
depth.  RELIABLE is kept so that lockstep never loses a step on loopback;
latency under load is measured in ``./maglev bench``.
"""
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)

#: samples, estimates, commands: one per period, newest wins
CONTROL = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)

#: Publishers of the control path: the same, with a deep writer history. A reliable
#: KEEP_LAST writer overwrites what a slow reader (the recorder, a client) has not yet
#: acknowledged once ``depth`` newer messages exist: 200 covers a 0.2 s stall at 1 kHz
#: (measured: with 10, a recorder behind a fast lockstep graph lost 0.5 % of the samples).
#: The writer never blocks on it; the control-path readers keep ``CONTROL``'s short queue,
#: so that after a stall they do not work through stale samples.
CONTROL_PUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)

#: status, progress, diagnostics, ground truth
STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)

#: /clock as rosgraph expects it
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                   reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.VOLATILE)
