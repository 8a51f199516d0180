"""``rig``: the real rig's graph as separate processes (console script).

Starts ``driver`` (talking UDP to the control board whose address and port
are in ``config/driver.yaml``, ``board_address``/``board_port``; override
with ``--board-address``/``--board-port``), ``estimator`` and ``controller``
(``--record``: also ``recorder``), all in real time (the board's clock), no
simulator. By default the driver, the estimator and the controller share one
process: the driver's receive of a board sample runs the control loop and the
command datagram leaves from that thread
(:class:`maglev_bringup.composed.RigHost`); every node runs the EventsExecutor
and the control path takes SCHED_FIFO 50 once built (``--compose``,
``--executor``, ``--rt-priority``). Stops every one of them on Ctrl-C, SIGTERM or SIGHUP exactly as
``sim_rig`` does (:mod:`maglev_bringup.sim_rig`). A node that dies stops the
rest: the driver's loss of commands makes the board go to its safe output
after its command time-out (docs/board_protocol.md).
"""

from __future__ import annotations

import argparse
import sys

from .graph import repo_root, rig_graph, validate_namespace
from .sim_rig import add_graph_arguments, add_performance_arguments, rt_priority_for, run_entry


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rig", description=__doc__.split("\n\n")[0])
    add_graph_arguments(parser, simulated=False)
    add_performance_arguments(parser, simulated=False)
    parser.add_argument("--board-address", default=None, metavar="ADDR",
                        help="the board's IP address (default: board_address of config/driver.yaml)")
    parser.add_argument("--board-port", type=int, default=None, metavar="PORT",
                        help="the board's UDP port (default: board_port of config/driver.yaml)")
    parser.add_argument("--record", action="store_true", help="also start the recorder")
    parser.add_argument("--bag", default=None, metavar="DIR", help="bag directory (implies --record)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after this many seconds")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, start nothing")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        ns = validate_namespace(args.namespace)
        if args.board_port is not None and not 0 < args.board_port < 65536:
            raise ValueError(f"board_port = {args.board_port}: expected 1..65535")
        root = repo_root()
        priority, note = rt_priority_for("realtime", args.rt_priority)
        if note:
            print(f"rig: {note}", file=sys.stderr)
        specs = rig_graph(args.board_address, args.board_port, record=args.record or bool(args.bag),
                          bag_dir=args.bag, root=root, config_dir=args.config_dir,
                          compose=args.compose, executor=args.executor, rt_priority=priority)
    except ValueError as exc:
        print(f"rig: error: {exc}", file=sys.stderr)
        return 2
    return run_entry(specs, "rig", args, ns, root)


if __name__ == "__main__":
    sys.exit(main())
