"""``composed``: several node classes in one process and one executor (console script).

Each node stays its own node (own name, parameters, topics, services); only
the process and the executor are shared, which saves one process' CPU and,
with ``--direct``, one DDS hop of the control path::

    composed estimator controller --direct \\
        --params estimator=config/estimator.yaml --params controller=config/controller.yaml \\
        --ros-args -r __ns:=/rig1 -p use_sim_time:=true

Nodes: the names ``sim``, ``estimator``, ``controller``, ``recorder`` (the
graph's node classes) or ``module:factory`` (a Node subclass or a function
returning one). ``--params NAME=FILE`` gives a node its own parameter file
(node-local ``--ros-args --params-file``, for node classes that take
``**kwargs``; other classes get it as a global argument, harmless for the
``/**:`` files because a node only reads the parameters it declares).
Arguments after ``--ros-args`` are global (namespace, ``use_sim_time``).

``--direct`` (estimator and controller both present): the controller's
``state_estimate`` callback is called straight from the estimator's
publish, in the same executor thread, before the estimate goes out on DDS to
the other subscribers; the controller's own ``state_estimate``
subscription is removed (it would see every estimate twice). This takes the
estimator -> controller DDS hop (serialize, wake-up, take) off the
sample -> command path. It needs the single-threaded executor (the default):
the controller's services must not run concurrently with its estimate
callback.

``--executor single|multi|events``: ``SingleThreadedExecutor`` (default), a
2-thread ``MultiThreadedExecutor`` or rclpy's experimental C++
``EventsExecutor`` (spun by a ``spin_once`` loop in the main thread, the only
way it stops on a signal). Note: with ``single`` the estimator's
``estimator/calibrate`` service blocks sample processing while it waits
(so it ends with a timeout answer); use ``multi`` without ``--direct`` when
calibrating.

SIGINT/SIGTERM set a flag; the main thread then shuts the executor down
(which wakes its wait set), calls each node's ``close()`` and destroys the
nodes: exit status 0 (1 when a node could not be built).
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys
from typing import Callable, Sequence

from .pingpong import install_stop_handlers, make_executor, spin_until

KNOWN = {
    "sim": "maglev_sim.sim_node:SimNode",
    "estimator": "maglev_estimator.estimator_node:EstimatorNode",
    "controller": "maglev_control.controller_node:_make_node_class()",
    "recorder": "maglev_analysis.recorder_node:Recorder",
}


def resolve(spec: str) -> Callable:
    """``name`` of :data:`KNOWN` or ``module:attr`` (``attr()`` = call it for the class)."""
    target = KNOWN.get(spec, spec)
    module_name, sep, attr = target.partition(":")
    if not sep:
        raise ValueError(f"node = {spec!r}: expected one of {sorted(KNOWN)} or module:factory")
    call = attr.endswith("()")
    attr = attr[:-2] if call else attr
    obj = getattr(importlib.import_module(module_name), attr)
    return obj() if call else obj


def _accepts_kwargs(factory: Callable) -> bool:
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return False
    return any(p.kind is inspect.Parameter.VAR_KEYWORD or p.name == "cli_args"
               for p in sig.parameters.values())


def _topic_ends(name: str, suffix: str) -> bool:
    return name == suffix or name.endswith("/" + suffix)


def connect_direct(estimator, controller) -> None:
    """Feed the estimator's ``state_estimate`` publications to the controller's callback directly."""
    pub = next((p for p in estimator.publishers if _topic_ends(p.topic_name, "state_estimate")), None)
    sub = next((s for s in controller.subscriptions if _topic_ends(s.topic_name, "state_estimate")), None)
    if pub is None or sub is None:
        raise ValueError("--direct: the estimator publishes no state_estimate or the controller "
                         "does not subscribe to it")
    callback = sub.callback
    controller.destroy_subscription(sub)
    publish = pub.publish

    def publish_and_control(msg):
        callback(msg)        # the command first: it is on the control path
        publish(msg)         # then the estimate for the other subscribers

    pub.publish = publish_and_control


def parse_args(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    argv = list(argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    p = argparse.ArgumentParser(prog="composed", description=__doc__.split("\n\n")[0])
    p.add_argument("nodes", nargs="+", metavar="NODE", help=f"{', '.join(KNOWN)} or module:factory")
    p.add_argument("--params", action="append", default=[], metavar="NAME=FILE",
                   help="parameter file of one node (repeatable)")
    p.add_argument("--executor", choices=("single", "multi", "events"), default="single")
    p.add_argument("--direct", action="store_true",
                   help="estimator -> controller by a direct call (no DDS hop)")
    return p.parse_args(argv), ros_args


def main(argv: Sequence[str] | None = None) -> int:
    args, ros_args = parse_args(sys.argv[1:] if argv is None else argv)
    params = {}
    for item in args.params:
        name, sep, path = item.partition("=")
        if not sep:
            print(f"composed: error: --params {item!r}: expected NAME=FILE", file=sys.stderr)
            return 2
        params[name] = path
    if args.direct and not {"estimator", "controller"} <= set(args.nodes):
        print("composed: error: --direct needs both estimator and controller", file=sys.stderr)
        return 2
    if args.direct and args.executor == "multi":
        print("composed: error: --direct needs a single-threaded executor (single or events)",
              file=sys.stderr)
        return 2
    try:
        factories = [(name, resolve(name)) for name in args.nodes]
    except (ValueError, ImportError, AttributeError) as exc:
        print(f"composed: error: {exc}", file=sys.stderr)
        return 2

    import rclpy

    global_args = list(ros_args)
    for name, factory in factories:
        if name in params and not _accepts_kwargs(factory):
            global_args = (global_args or ["--ros-args"]) + ["--params-file", params[name]]
    rclpy.init(args=["composed", *global_args],
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = install_stop_handlers()
    nodes = {}
    code = 0
    try:
        try:
            for name, factory in factories:
                if name in params and _accepts_kwargs(factory):
                    nodes[name] = factory(cli_args=["--ros-args", "--params-file", params[name]])
                else:
                    nodes[name] = factory()
            if args.direct:
                connect_direct(nodes["estimator"], nodes["controller"])
        except (ValueError, TypeError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            code = 1
            return code
        executor = make_executor(args.executor)
        for node in nodes.values():
            executor.add_node(node)
        print(f"composed: running {', '.join(nodes)}" + (" (direct)" if args.direct else ""), flush=True)
        # the events executor must be spun from the main thread (spin_once loop): from a
        # worker thread it cannot be stopped (see maglev_bringup.pingpong._stop_executor)
        spin_until(executor, stop, "once" if args.executor == "events" else "spin",
                   done=lambda: any(getattr(n, "finished", False) for n in nodes.values()))
    finally:
        for node in reversed(list(nodes.values())):
            close = getattr(node, "close", None)
            if callable(close):
                try:
                    close()
                except Exception as exc:  # noqa: BLE001 - tear the others down anyway
                    print(f"composed: close failed: {exc}", file=sys.stderr)
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
