"""``./maglev console``: the rig operator's web console for one running rig.

Runs the ``console`` executable of the ``maglev_console`` package (found as
the graph finds the nodes, :func:`maglev_bringup.graph.find_executable`) in
this process, with the options given here: the console is a client of the
graph like any other and the bring-up package does not import it.
``--measure`` starts a real-time simulated rig, the console and headless
Chromium, and prints the console's latency figures and the rig's deadline
figures with the console connected (docs/performance.md).
"""

from __future__ import annotations

import argparse
import os
import sys

HELP = "the operator's web console for one rig (live plots, lift-off/land/move/e-stop), http://127.0.0.1:8080"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ns", "--namespace", dest="ns", default="", metavar="NS",
                        help="the rig's namespace (as sim_rig/rig --ns; default: none)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind (default 127.0.0.1, loopback only; any other "
                             "address requires the token the console prints at start)")
    parser.add_argument("--port", type=int, default=8080, help="TCP port (default 8080; 0: a free one)")
    parser.add_argument("--measure", action="store_true",
                        help="measure instead: own real-time sim rig + headless Chromium, print "
                             "click-to-mode and plot latencies and the rig's deadline figures")


def run(args: argparse.Namespace) -> int:
    from maglev_bringup.graph import GraphError, find_executable

    try:
        exe = str(find_executable("maglev_console", "console"))
    except GraphError as exc:
        print(f"console: {exc}", file=sys.stderr)
        return 1
    argv = [exe, "--ns", args.ns, "--host", args.host, "--port", str(args.port)]
    if args.measure:
        argv.append("--measure")
    sys.stdout.flush()
    os.execv(exe, argv)
    return 1  # not reached
