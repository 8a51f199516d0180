"""Simulator benchmark: simulated seconds per wall second (pure; not a test).

Workload: the levitated ball in closed loop under the reference truth-state
LQR (:mod:`maglev_sim.reference`, dt = 1 ms, one-sample delay), 0.10/0.15/0.20 N
impulses at 0.5 s (10 ms), slider commands from the LQR (vibration control),
default :class:`SimOptions` (all sensors on, 0.1 ms RK4 substeps).

1. ``real_time_factor``: the closed loop is run once to record its commands,
   then the *identical* command sequence is replayed on a fresh rig with the
   same seed and timed: only ``Rig.step`` + ``Rig.sample`` are measured
   (the replay reproduces the run bit for bit; checked). Best of ``--repeat``
   runs (every figure). Also
   ``engine_real_time_factor`` (plant integration alone) and
   ``python_binding_real_time_factor`` (the interpreted check path).
2. python-control's ``input_output_response`` on the same non-linear model
   (:func:`maglev_model.dynamics.derivative` with the sim's mechanics options):

   - ``python_control_real_time_factor``: the most favourable use, one call over
     the whole run, closed loop with a continuous LQR on (A_p, B_p)
     (Q_f, R_f of SPEC section 7), output on the same 0.1 ms grid;
   - ``python_control_sampled_real_time_factor``: the identical sampled-data
     experiment (command held 1 ms, one-sample delay): one call per period.

   ``speedup_vs_python_control`` = real_time_factor / python_control_real_time_factor.

Targets (issue #3): real_time_factor >= 50, speedup >= 10.

Entry points: :func:`main` (``python -m maglev_sim.bench``) and
``add_arguments``/``run`` for ``./maglev bench sim``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings

import numpy as np

HELP = "benchmark the simulator: real-time factor and speed-up over python-control"

TARGET_REAL_TIME_FACTOR = 50.0
TARGET_SPEEDUP = 10.0
DT = 1.0e-3


def _closed_loop_commands(params, options, duration: float, seed: int):
    """Run the reference closed loop; return (commands, final state)."""
    from .reference import Command, TruthStateFeedback
    from .rig import Rig
    from maglev_model.dynamics import equilibrium_state

    rig = Rig(params, options, seed)
    ctl = TruthStateFeedback(params, DT)
    rig.reset(equilibrium_state(params), command=Command(params.plant.E1, (0.0, 0.0), True))
    rig.schedule_force("impulse", [0.10, 0.15, 0.20], 0.5, 0.010)
    commands = []
    for _ in range(int(round(duration / DT))):
        cmd = ctl.for_rig(rig)
        commands.append(cmd)
        rig.step(cmd, DT)
    return commands, rig.state.copy(), rig


def _replay(params, options, commands, seed: int):
    from .reference import Command
    from .rig import Rig
    from maglev_model.dynamics import equilibrium_state

    rig = Rig(params, options, seed)
    rig.reset(equilibrium_state(params), command=Command(params.plant.E1, (0.0, 0.0), True))
    rig.schedule_force("impulse", [0.10, 0.15, 0.20], 0.5, 0.010)
    step, sample = rig.step, rig.sample
    t0 = time.perf_counter()
    for cmd in commands:
        step(cmd, DT)
        sample()
    wall = time.perf_counter() - t0
    return wall, rig.state.copy()


def _engine_only(params, options, duration: float):
    from .engine import Engine
    from maglev_model.dynamics import equilibrium_input, equilibrium_state

    eng = Engine(params, options)
    eng.reset(equilibrium_state(params))
    u = equilibrium_input(params)
    n = int(round(duration / DT))
    t0 = time.perf_counter()
    for k in range(n):
        eng.advance(u, k * DT, DT)
    return time.perf_counter() - t0


def _python_control_continuous(params, options, duration: float):
    """One input_output_response call: non-linear plant + continuous LQR, 0.1 ms output grid."""
    import control

    from maglev_model import dynamics, linear, synthesis
    from maglev_model.signals import NL_TO_LINEAR, State

    mech = options.mechanics
    p = params.plant
    K = synthesis.lqr_continuous(linear.state_matrix(params), linear.input_matrix(params),
                                 np.diag([50.0] * 7 + [200.0] * 2), np.diag([1.0, 200.0, 200.0]))[0]
    idx = list(NL_TO_LINEAR)
    u_eq = dynamics.equilibrium_input(params)
    t_imp = (0.5, 0.51)
    f_imp = np.array([0.10, 0.15, 0.20])

    def updfcn(t, x, u, _params):
        xp = x[idx].copy()
        xp[State.I] -= p.I_eq
        up = u_eq - K @ xp
        f = f_imp if t_imp[0] <= t < t_imp[1] else np.zeros(3)
        return dynamics.derivative(t, x, up, params, force=f, options=mech)

    sys_ = control.NonlinearIOSystem(updfcn, None, inputs=1, outputs=11, states=11, name="plant")
    T = np.arange(int(round(duration / options.internal_step)) + 1) * options.internal_step
    x0 = dynamics.equilibrium_state(params)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        resp = control.input_output_response(sys_, T, np.zeros((1, len(T))), X0=x0,
                                             solve_ivp_kwargs={"max_step": 1e-3})
    wall = time.perf_counter() - t0
    return wall, float(np.abs(resp.states[0]).max())


def _python_control_sampled(params, options, commands, duration: float):
    """The identical sampled-data experiment: one input_output_response call per period."""
    import control

    from maglev_model import dynamics

    mech = options.mechanics
    f_imp = np.array([0.10, 0.15, 0.20])

    def updfcn(t, x, u, _params):
        f = f_imp if 0.5 <= t < 0.51 else np.zeros(3)
        return dynamics.derivative(t, x, u, params, force=f, options=mech)

    sys_ = control.NonlinearIOSystem(updfcn, None, inputs=3, outputs=11, states=11, name="plant")
    n = int(round(duration / DT))
    sub = int(round(DT / options.internal_step))
    x = dynamics.equilibrium_state(params)
    applied = dynamics.equilibrium_input(params)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(n):
            T = k * DT + np.arange(sub + 1) * (DT / sub)
            resp = control.input_output_response(sys_, T, np.tile(applied, (sub + 1, 1)).T, X0=x)
            x = resp.states[:, -1]
            c = commands[k]
            applied = np.array([c.coil_voltage, c.slider_velocity[0], c.slider_velocity[1]])
    return time.perf_counter() - t0


def run_benchmark(duration: float = 5.0, python_control_duration: float = 1.0,
                  sampled_duration: float = 0.1, seed: int = 0, repeat: int = 3) -> dict:
    """Run the benchmark; returns the figures (see the module docstring).

    Every timing is the best of ``repeat`` runs (as ``timeit`` does: the least
    disturbed by other load on the machine); ``real_time_factor_median`` is
    the median over the repeats of the engine run.
    """
    from maglev_model.params import load_params

    from .kernel import HAVE_NUMBA
    from .options import SimOptions

    params = load_params()
    options = SimOptions()
    # warm-up (numba compilation or cache load)
    _closed_loop_commands(params, options, 0.05, seed)
    repeat = max(1, int(repeat))
    commands, final, _ = _closed_loop_commands(params, options, duration, seed)
    walls = []
    for _ in range(repeat):
        wall, replayed = _replay(params, options, commands, seed)
        if not np.array_equal(final, replayed):
            raise RuntimeError("the replay did not reproduce the closed-loop run")
        walls.append(wall)
    wall = min(walls)
    out = {
        "duration": duration,
        "internal_step": options.internal_step,
        "period": DT,
        "repeat": repeat,
        "binding": "numba" if (HAVE_NUMBA and options.use_numba) else "python",
        "real_time_factor": duration / wall,
        "real_time_factor_median": duration / float(np.median(walls)),
        "us_per_period": wall / len(commands) * 1e6,
        "engine_real_time_factor": duration / min(_engine_only(params, options, duration)
                                                  for _ in range(repeat)),
    }
    n_py = 50
    wall_py, _ = _replay(params, options.replace(use_numba=False), commands[:n_py], seed)
    out["python_binding_real_time_factor"] = n_py * DT / wall_py
    try:
        runs = [_python_control_continuous(params, options, python_control_duration)
                for _ in range(repeat)]
        wall_pc, peak_x = min(r[0] for r in runs), runs[0][1]
        out["python_control_duration"] = python_control_duration
        out["python_control_real_time_factor"] = python_control_duration / wall_pc
        out["python_control_peak_x"] = peak_x
        wall_pcs = min(_python_control_sampled(params, options, commands, sampled_duration)
                       for _ in range(repeat))
        out["python_control_sampled_duration"] = sampled_duration
        out["python_control_sampled_real_time_factor"] = sampled_duration / wall_pcs
        out["speedup_vs_python_control"] = out["real_time_factor"] / out["python_control_real_time_factor"]
        out["speedup_vs_python_control_sampled"] = (out["real_time_factor"]
                                                    / out["python_control_sampled_real_time_factor"])
    except ImportError as exc:  # python-control missing
        out["python_control_error"] = str(exc)
    out["meets_targets"] = bool(out["real_time_factor"] >= TARGET_REAL_TIME_FACTOR
                                and out.get("speedup_vs_python_control", 0.0) >= TARGET_SPEEDUP)
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``./maglev bench sim`` / ``python -m maglev_sim.bench``."""
    parser.add_argument("--duration", type=float, default=5.0,
                        help="simulated seconds of the engine run (default 5)")
    parser.add_argument("--python-control-duration", type=float, default=1.0,
                        help="simulated seconds of the python-control single call (default 1)")
    parser.add_argument("--sampled-duration", type=float, default=0.1,
                        help="simulated seconds of the per-period python-control run (default 0.1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3, help="best of N runs (default 3)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 when a target (50x real time, 10x python-control) is missed")


def run(args: argparse.Namespace) -> int:
    """Run with parsed arguments; prints the figures; returns the exit status."""
    for name in ("duration", "python_control_duration", "sampled_duration"):
        if not getattr(args, name) > 0:
            print(f"error: --{name.replace('_', '-')} = {getattr(args, name)!r}: expected > 0",
                  file=sys.stderr)
            return 2
    res = run_benchmark(args.duration, args.python_control_duration, args.sampled_duration, args.seed,
                        args.repeat)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"maglev_sim benchmark ({res['binding']}, internal step {res['internal_step'] * 1e3:g} ms, "
              f"period {res['period'] * 1e3:g} ms, {res['duration']:g} s simulated)")
        print(f"  real_time_factor                     {res['real_time_factor']:10.1f}  "
              f"(target >= {TARGET_REAL_TIME_FACTOR:g}; {res['us_per_period']:.1f} us/period; "
              f"median {res['real_time_factor_median']:.1f})")
        print(f"  engine_real_time_factor (plant only) {res['engine_real_time_factor']:10.1f}")
        print(f"  python_binding_real_time_factor      {res['python_binding_real_time_factor']:10.3f}")
        if "python_control_real_time_factor" in res:
            print(f"  python_control_real_time_factor      {res['python_control_real_time_factor']:10.3f}  "
                  "(one call, continuous LQR)")
            print(f"  python_control_sampled_rtf           "
                  f"{res['python_control_sampled_real_time_factor']:10.3f}  (one call per period)")
            print(f"  speedup_vs_python_control            {res['speedup_vs_python_control']:10.1f}  "
                  f"(target >= {TARGET_SPEEDUP:g}; sampled: {res['speedup_vs_python_control_sampled']:.0f})")
        else:
            print(f"  python-control: {res['python_control_error']}")
        print(f"  meets targets: {'yes' if res['meets_targets'] else 'NO'}")
    return 1 if (args.check and not res["meets_targets"]) else 0


def main(argv=None) -> int:
    """``python -m maglev_sim.bench [--json] [--check] ...``."""
    parser = argparse.ArgumentParser(prog="maglev_sim.bench", description=HELP)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
