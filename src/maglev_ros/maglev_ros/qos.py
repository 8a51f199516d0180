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

#: status, progress, diagnostics, ground truth
STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)

#: /clock as rosgraph expects it
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                   reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.VOLATILE)
