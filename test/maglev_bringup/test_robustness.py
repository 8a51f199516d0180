"""Plant-error studies (maglev_bringup.robustness, ``./maglev robustness``).

The criteria are judged on constructed runs (a record whose every figure is
known), the sweep's bisection on a synthetic pass/fail function, and a few
short draws through a Dask LocalCluster against the same draws run locally.
"""

import json
import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from maglev_control.levitation import LAWS

from maglev_bringup import robustness as R
from maglev_bringup.offline import Event
from maglev_bringup.truth_plant import HALL_PARAMETERS, PARAMETERS, PLANT_PARAMETERS

pytest.importorskip("maglev_control.levitation", reason="the controller core is not there yet")

X1 = 5.0e-3


# ----------------------------------------------------------------------------
# draws


def test_same_seed_same_factors_within_the_spread():
    a = R.draw_factors(30, 0.10, 0.02, seed=7)
    assert a == R.draw_factors(30, 0.10, 0.02, seed=7)
    assert a != R.draw_factors(30, 0.10, 0.02, seed=8)
    # draw i does not depend on how many are drawn
    assert R.draw_factors(3, 0.10, 0.02, seed=7) == a[:3]
    assert R.draw_factors(2, 0.10, 0.02, seed=7, start=5) == a[5:7]
    f = np.array([[d[n] for n in PLANT_PARAMETERS] for d in a])
    h = np.array([[d[n] for n in HALL_PARAMETERS] for d in a])
    assert set(a[0]) == set(PARAMETERS)
    assert f.min() >= 0.90 and f.max() <= 1.10 and h.min() >= 0.98 and h.max() <= 1.02
    # independent and spread over the interval (510 plant factors: the extremes come near the ends)
    assert f.min() < 0.91 and f.max() > 1.09
    assert abs(np.corrcoef(f[:, 0], f[:, 1])[0, 1]) < 0.5


# ----------------------------------------------------------------------------
# criteria on constructed runs


def _run(**change):
    """A constructed record of the default scenario's timeline (10 ms samples): levitate at
    0.2 s, off the support at 1.0 s, LEVITATE at 1.5 s, impulses at 3.5 and 7.0 s, a move at
    10.5 s, land at 15.0 s, IDLE on the support from 16.1 s; the gap at the reference."""
    t = np.round(np.arange(0.0, 17.5 + 1e-9, 0.01), 6)
    n = t.size
    truth = np.zeros((n, 11))
    mode = np.zeros(n, dtype=np.int8)
    mode[(t >= 0.2)] = 1
    mode[(t >= 1.5)] = 2
    mode[(t >= 15.0)] = 3
    mode[(t >= 16.1)] = 0
    flags = np.zeros(n, dtype=np.uint32)
    flags[(t < 1.0) | (t >= 16.0)] = 4
    truth[(t < 1.0) | (t >= 16.0), 0] = 1.5e-3
    events = [Event(0.2, "levitate"), Event(3.5, "force", {"force": (0.1, 0.15, 0.2)}),
              Event(7.0, "force", {"force": (0.1, 0.15, 0.2)}), Event(10.5, "move", {}),
              Event(15.0, "land")]
    metrics = {"max_abs_x_m": 0.6e-3, "touched_pole_face": False,
               "residual_swing_m": {"y": 0.05e-3, "z": 0.01e-3}, "final_position_error_m": 0.01e-3}
    res = SimpleNamespace(t=t, truth=truth, mode=mode, flags=flags, events=events, dt=0.01,
                          requests=[(0.2, "levitate", True, ""), (15.0, "land", True, "")], metrics=metrics)
    for key, fn in change.items():
        fn(res)
    return res


def _set(array, sel, value):
    array[sel] = value


def test_a_nominal_record_passes_every_criterion():
    j = R.judge(_run(), "lqg", X1)
    assert j["passed"] and j["failed"] is None and j["failures"] == []
    assert j["lift_off_time_s"] == pytest.approx(1.3)  # LEVITATE at 1.5 s, requested at 0.2 s
    assert j["offset_m"] == 0.0 and j["pole_margin_m"] == pytest.approx(X1)
    assert R.judge(_run(), "lqi", X1)["passed"]


def test_pole_face_touch_fails_with_that_criterion():
    def touch(r):
        r.flags[(r.t >= 5.0) & (r.t < 5.02)] |= 2
    j = R.judge(_run(touch=touch), "lqg", X1)
    assert not j["passed"] and j["failed"] == "pole_face_never_touched" and j["failures"] == [j["failed"]]
    # the engine's count alone (a contact between samples) fails too
    j = R.judge(_run(m=lambda r: r.metrics.update(touched_pole_face=True)), "lqg", X1)
    assert j["failed"] == "pole_face_never_touched"


def test_late_or_missing_lift_off_fails():
    def late(r):  # off the support only at 3.4 s: 3.2 s after the request
        on = r.t < 3.4
        r.flags[on & (r.t >= 1.0) & (r.t < 16.0)] = 4
    j = R.judge(_run(late=late), "lqg", X1)
    assert j["lift_off_time_s"] == pytest.approx(3.2) and j["failures"] == ["lift_off"]

    def stays(r):  # the controller levitates, the ball never leaves the support
        r.flags[:] = 4
        r.truth[:, 0] = 1.5e-3
    j = R.judge(_run(stays=stays), "lqg", X1)
    assert j["failed"] == "lift_off" and "levitating_after_events" in j["failures"]
    assert j["lift_off_time_s"] is None or not math.isfinite(j["lift_off_time_s"])


def test_drop_after_an_event_names_the_event():
    def drop(r):  # back on the support after the second impulse
        sel = (r.t >= 7.3) & (r.t < 16.0)
        r.flags[sel] = 4
        r.truth[sel, 0] = 1.5e-3
    j = R.judge(_run(drop=drop), "lqg", X1)
    assert j["failed"] == "levitating_after_events" and j["not_levitating_after"] == "force at 7 s"


def test_landing_must_end_idle_on_the_support():
    def estop(r):
        r.mode[r.t >= 15.5] = 4
    assert R.judge(_run(estop=estop), "lqg", X1)["failed"] == "controlled_landing"

    def hangs(r):  # still held at the end
        r.flags[r.t >= 16.0] = 0
    assert R.judge(_run(hangs=hangs), "lqg", X1)["failed"] == "controlled_landing"


def test_levitation_point_for_a_point_law_margin_for_constant_current():
    def high(r):  # 60 um above the reference over the last second before landing
        r.truth[(r.t >= 14.0) & (r.t < 15.0), 0] = -60e-6
    j = R.judge(_run(high=high), "lqg", X1)
    assert j["failed"] == "levitation_point" and j["offset_m"] == pytest.approx(-60e-6)
    ok = R.judge(_run(high=high), "lqi", X1)
    assert ok["passed"] and ok["offset_m"] == pytest.approx(-60e-6)  # reported, not judged

    def near(r):  # a constant-current law 4.2 mm from the reference: 0.8 mm from the pole face
        r.truth[(r.t >= 1.5) & (r.t < 15.0), 0] = -4.2e-3
    j = R.judge(_run(near=near), "lqi", X1)
    assert j["failed"] == "pole_face_margin" and j["pole_margin_m"] == pytest.approx(0.8e-3)


def test_move_swing_and_final_error_limits():
    j = R.judge(_run(m=lambda r: r.metrics.update(residual_swing_m={"y": 0.21e-3, "z": 0.0})), "lqg", X1)
    assert j["failed"] == "residual_swing" and j["residual_swing_m"] == pytest.approx(0.21e-3)
    j = R.judge(_run(m=lambda r: r.metrics.update(final_position_error_m=0.11e-3)), "lqg", X1)
    assert j["failed"] == "final_error"
    j = R.judge(_run(m=lambda r: r.metrics.update(final_position_error_m=None)), "lqg", X1)
    assert j["failed"] == "final_error"  # not computed is not a pass
    edge = R.judge(_run(m=lambda r: r.metrics.update(residual_swing_m={"y": 0.2e-3, "z": 0.0},
                                                      final_position_error_m=0.1e-3)), "lqg", X1)
    assert edge["passed"]


def test_worst_puts_failures_first_then_the_closest_to_a_limit():
    draws = [{"index": 0, "passed": True, "law": "lqg", "offset_m": 10e-6, "residual_swing_m": 0.05e-3,
              "final_error_m": 0.01e-3},
             {"index": 1, "passed": False, "failed": "lift_off"},
             {"index": 2, "passed": True, "law": "lqg", "offset_m": -40e-6, "residual_swing_m": 0.05e-3,
              "final_error_m": 0.01e-3}]
    w = R.worst(draws, 3)
    assert [d["index"] for d in w] == [1, 2, 0]
    assert w[1]["severity"] == pytest.approx(0.8)  # 40 um of 50 um


# ----------------------------------------------------------------------------
# sweep


def test_bisection_converges_within_one_percent():
    lo_true, hi_true = 0.7313, 1.3771

    def passes(f):
        return lo_true <= f <= hi_true

    for bound, true in ((0.5, lo_true), (2.0, hi_true)):
        b = R.Bisection(1.0, bound)
        steps = 0
        while not b.done:
            f = b.next()
            b.update(passes(f), None if passes(f) else "x")
            steps += 1
        assert passes(b.limit) and abs(b.failing - b.limit) <= 0.01 * b.limit
        assert abs(b.limit - true) <= 0.01 * true
        assert steps <= 9


def test_sweep_rounds_on_a_synthetic_study():
    window = {"m": (0.83, 1.04), "k": (0.5, 2.0), "R": (0.95, 1.7)}
    calls = []

    def fake(tasks):
        calls.append(len(tasks))
        out = []
        for _study, factors, loops in tasks:
            assert loops is False
            ok = all(window[n][0] <= f <= window[n][1] for n, f in factors.items())
            out.append({"passed": ok, "failed": None if ok else "lift_off"})
        return out

    lim = R.sweep(R.Study(), names=list(window), run=fake)
    assert calls[0] == 1 and calls[1] == 6  # the nominal, then both ends of every parameter at once
    assert lim["k"] == {"low": 0.5, "high": 2.0, "low_failed": None, "high_failed": None}
    for n in ("m", "R"):
        lo, hi = window[n]
        assert lo <= lim[n]["low"] <= lo * 1.01 and hi / 1.01 <= lim[n]["high"] <= hi
    assert lim["m"]["high_failed"] == "lift_off"
    assert sum(calls) <= R.sweep_evaluations(len(window))
    # a nominal plant that fails has no limits
    bad = R.sweep(R.Study(), names=["m"], run=lambda tasks: [{"passed": False, "failed": "lift_off"}] * len(tasks))
    assert bad == {"m": {"low": None, "high": None, "nominal_failed": "lift_off"}}


# ----------------------------------------------------------------------------
# runs: loop check, local and Dask execution


def _strip(results):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in results]


@pytest.mark.timeout(600)
def test_draws_on_a_dask_local_cluster_equal_the_local_ones():
    distributed = pytest.importorskip("dask.distributed")
    study = R.Study(duration=1.0)
    factors = R.draw_factors(2, 0.10, 0.02, seed=4)
    tasks = [(study, f) for f in factors]
    local = R.execute(R.run_task, tasks, workers=1)
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=2,
                                  dashboard_address=None) as cluster:
        ticks = []
        remote = R.execute(R.run_task, tasks, scheduler=cluster.scheduler_address,
                           progress=lambda: ticks.append(1))
    assert len(ticks) == 2
    assert _strip(remote) == _strip(local)
    for r, f in zip(local, factors):
        assert r["factors"] == f and r["law"] in LAWS
        loop = r["loop"]
        assert set(loop["sensitivity_peak"]) == {"e", "uy", "uz"}
        assert loop["stable"] == (loop["spectral_radius"] < 1.0)


def test_loop_check_of_the_design_plant_is_the_design_tables():
    """On the design plant the loop is the design's: stable, and the same peaks as
    ``./maglev design``'s margin table (maglev_control.margins) for the law in use."""
    from maglev_bringup import offline
    from maglev_control.margins import margin_table
    from maglev_model.params import load_params

    p = load_params()
    ctl = offline.make_controller(p, 1e-3)
    obs = offline.make_observer(p, 1e-3)
    loop = R.loop_check(obs, ctl, p, n_grid=4000)
    assert loop["stable"]
    design = {"lqg": "lqg_configured"}.get(ctl.law, ctl.law)
    rows = {r["loop"]: r["sensitivity_peak"] for r in
            margin_table(p, ctl.config.weights, obs.config, 1e-3, q_integral=ctl.config.q_integral,
                         gap_q_integral=ctl.config.gap_q_integral)
            if r["design"] == design}
    assert rows, design
    for name, peak in loop["sensitivity_peak"].items():
        assert peak == pytest.approx(rows[name], rel=1e-6)


def _robustness(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "robustness", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args, words", [
    (["--draws", "0"], "no --sweep"),
    (["--draws", "2", "--spread", "1.5"], "spread = 1.5"),
    (["--draws", "2", "--hall-spread", "-0.1"], "hall_spread = -0.1"),
    (["--sweep", "--parameters", "m,X1"], "'X1'"),
    (["--draws", "2", "--controller", "levitation_law=foo"], "'foo'"),
    (["--draws", "2", "--scenario", "no_such_scenario"], "no_such_scenario"),
])
def test_bad_arguments_exit_2(args, words):
    r = _robustness(*args)
    assert r.returncode == 2 and words in r.stderr and "expected" in r.stderr, r.stderr


@pytest.mark.timeout(600)
def test_json_report_of_a_short_study():
    r = _robustness("--draws", "2", "--seed", "3", "--spread", "0.05", "--duration", "1.0",
                    "--json", "--workers", "2")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["n_draws"] == 2 and [d["factors"] for d in out["draws"]] == R.draw_factors(2, 0.05, 0.02, 3)
    # 1 s of the scenario: the ball is still lifting off (LEVITATE at 1.5 s), nothing passes
    assert out["success_fraction"] == 0.0
    assert all(not d["passed"] and d["failed"] == "lift_off" for d in out["draws"])
    assert {w["index"] for w in out["worst"]} == {0, 1}
    assert out["single_parameter_limits"] is None and out["criteria"] == R.LIMITS
    assert out["law"] == out["draws"][0]["law"]
    assert "draws" in r.stderr  # tqdm's progress
