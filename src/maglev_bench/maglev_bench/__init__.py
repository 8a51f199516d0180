"""Benchmarks of the node graph (``./maglev bench``), see docs/performance.md.

Sub-benchmarks (modules of this package, selectable by name):

``floor``      rclpy ping-pong hop latency with the graph's message types (two processes),
               and the executor / QoS / transport / publication-mode matrix
``realtime``   the real-time graph at 1 kHz: on-time fraction, latency, lost samples, CPU
``lockstep``   lockstep throughput through the full graph (control steps per wall second)
``sim``        the offline simulator against python-control (``maglev_sim.bench``)
``recorder``   recorder throughput with zero drops
``multirig``   N rigs in separate namespaces at 1 kHz, N raised until deadlines break

Every benchmark is a function ``run(options) -> dict`` with JSON-able values.
"""

NAMES = ("floor", "realtime", "lockstep", "sim", "recorder", "multirig")
