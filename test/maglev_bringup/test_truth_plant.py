"""The simulated rig's own plant (maglev_bringup.truth_plant): --plant / --perturb of simulate.

The physical check is the static force balance (2.31) of the levitated ball,
``m g = k (i / (X + x))^2``: the rig's current per equivalent gap at rest
shows the mass (or k) the rig really has, whatever the controller does.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from maglev_bringup import offline, truth_plant as TP
from maglev_model.params import load_params
from maglev_model.validation import ParameterError

pytest.importorskip("maglev_control.levitation", reason="the controller core is not there yet")

SCENARIO = "impulse_vibration_control"  # starts levitated; 1 s before its first impulse


def _simulate(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "simulate", *args],
                          capture_output=True, text=True, timeout=timeout)


#: relative tolerance of a graph run's hold current per gap. Where the window falls depends on
#: when the client's requests reach the lockstep graph, and the mean of ``i / (X + x)`` over
#: 0.8 s of a hold scatters by 2e-4 (1 sigma; offline, 66 windows of a 30 s hold with
#: impulses, up to 1.3e-3 in an impulse's ring-down). 1e-3 is still a tenth of the 1.0 %
#: that the 2 % lighter ball makes.
GRAPH_HOLD_REL = 1e-3


def _current_per_gap(t, state, params, window=0.3):
    """Mean ``i / (X + x)`` (A/m) over the last ``window`` s of a levitated record."""
    sel = t >= t[-1] - window
    return float(np.mean(state[sel, 6] / (params.plant.X + state[sel, 0])))


@pytest.mark.parametrize("item, words", [
    ("zz=1.0", ["zz", "expected NAME one of m, k, X0"]),
    ("m=0", ["m = 0.0", "> 0"]),
    ("m=-1.5", ["m = -1.5", "> 0"]),
    ("m=abc", ["'abc'", "factor > 0"]),
    ("m=nan", ["m = nan", "finite value > 0"]),
    ("m", ["'m'", "NAME=FACTOR"]),
    ("X1=1.1", ["X1", "expected NAME one of"]),
])
def test_perturbation_parsing_names_the_value_and_the_rule(item, words):
    with pytest.raises(ParameterError) as err:
        TP.parse_perturbations([item])
    for w in words:
        assert w in str(err.value)


def test_duplicate_perturbation_is_refused():
    with pytest.raises(ParameterError, match=r"m = '1.2': expected each name once \(already m = 1.1\)"):
        TP.parse_perturbations(["m=1.1", "m=1.2"])


def test_simulate_exits_2_on_a_bad_perturbation():
    for args, words in ((["--perturb", "zz=2"], "zz"), (["--perturb", "m=0"], "m = 0.0"),
                        (["--perturb", "k=x"], "'x'"), (["--perturb", "m=1.1", "--perturb", "m=1.2"], "once"),
                        (["--plant", "/no/such/plant.yaml"], "/no/such/plant.yaml")):
        r = _simulate("--scenario", SCENARIO, "-q", "--duration", "0.1", *args)
        assert r.returncode == 2, (args, r.stderr)
        assert words in r.stderr and "expected" in r.stderr, r.stderr


def test_perturb_scales_plant_and_hall_parameters_only():
    design = load_params()
    tp = TP.truth_plant(None, ["m=1.02", "a=0.9", "R=1.1"], design=design)
    assert tp.truth.plant.m == pytest.approx(1.02 * design.plant.m, rel=1e-15)
    assert tp.truth.hall.a == pytest.approx(0.9 * design.hall.a, rel=1e-15)
    assert tp.truth.plant.R == pytest.approx(1.1 * design.plant.R, rel=1e-15)
    assert tp.truth.plant.k == design.plant.k and tp.truth.hall.p == design.hall.p
    d = tp.as_dict()["differences"]
    assert set(d) == {"m", "a", "R", "I_eq"}
    # (2.31): I_eq = X sqrt(m g / k) rises with sqrt(m)
    assert d["I_eq"]["factor"] == pytest.approx(math.sqrt(1.02), rel=1e-12)
    assert tp.differs and not TP.truth_plant(None, [], design=design).differs


def test_written_truth_plant_file_loads_back(tmp_path):
    tp = TP.truth_plant(None, ["k=1.05", "q=0.97"])
    path = tp.file_for(tmp_path)
    assert load_params(path) == tp.truth
    assert TP.truth_plant(path, []).truth == tp.truth
    assert TP.truth_plant(None, []).file_for(tmp_path) == ""  # nothing to write: the design plant


def test_offline_rig_runs_the_truth_plant_designs_keep_the_design(monkeypatch):
    design = load_params()
    tp = TP.truth_plant(None, ["m=0.98"], design=design)
    seen = {}
    for name in ("make_observer", "make_controller"):
        original = getattr(offline, name)

        def spy(params, dt, overrides=None, _name=name, _original=original):
            seen[_name] = params
            return _original(params, dt, overrides)

        monkeypatch.setattr(offline, name, spy)
    res = offline.run(SCENARIO, duration=0.9, params=design, truth=tp.truth)
    assert seen["make_observer"] is design and seen["make_controller"] is design
    assert not res.metrics["touched_pole_face"]
    # the ball is held, so its current per gap is the truth's sqrt(m g / k), not the design's
    got = _current_per_gap(res.t, res.truth, design)
    assert got == pytest.approx(math.sqrt(0.98 * design.plant.m * design.plant.g / design.plant.k), rel=2e-4)
    nominal = offline.run(SCENARIO, duration=0.9)
    assert got / _current_per_gap(nominal.t, nominal.truth, design) == pytest.approx(math.sqrt(0.98), rel=3e-4)


def test_simulate_json_names_the_truth_plant():
    r = _simulate("--scenario", SCENARIO, "--json", "--duration", "0.9", "-q", "--histories",
                  "--perturb", "m=0.98")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    tp = out["truth_plant"]
    assert tp["perturb"] == {"m": 0.98} and tp["plant_file"] is None
    assert set(tp["differences"]) == {"m", "I_eq"}
    assert tp["differences"]["m"]["truth"] == pytest.approx(0.98 * tp["differences"]["m"]["design"], rel=1e-12)
    design = load_params()
    h = out["histories"]
    got = _current_per_gap(np.asarray(h["t"]), np.asarray(h["truth"]), design)
    assert got == pytest.approx(math.sqrt(0.98 * design.plant.m * design.plant.g / design.plant.k), rel=2e-4)
    plain = json.loads(_simulate("--scenario", SCENARIO, "--json", "--duration", "0.1", "-q").stdout)
    assert "truth_plant" not in plain


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_graph_sim_node_runs_the_truth_plant(repo_root, ros_env, tmp_path, graph_nodes):
    from maglev_bringup import graph_scenarios as GS

    design = load_params()
    tp = TP.truth_plant(None, ["m=0.98"], design=design)
    # lift-off from the support (a scenario without forces: the lockstep graph runs ahead of
    # the client, which must schedule forces before their time); levitating from 1.5 s
    res = GS.run("liftoff_landing", duration=3.5, root=repo_root, env=ros_env, log_dir=tmp_path / "run",
                 timeout=600.0, truth_plant=tp)
    # the sim node read the written truth plant, the estimator/controller their own
    written = tmp_path / "run" / "truth_plant.yaml"
    assert load_params(written).plant.m == pytest.approx(0.98 * design.plant.m, rel=1e-12)
    assert not res.metrics["touched_pole_face"]
    gt = res.truth  # columns: t, seq, state (11), ...
    got = _current_per_gap(gt[:, 0], gt[:, 2:13], design, window=0.8)
    assert got == pytest.approx(math.sqrt(0.98 * design.plant.m * design.plant.g / design.plant.k),
                            rel=GRAPH_HOLD_REL)


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_demo_perturb_reaches_the_sim_node(repo_root, ros_env, tmp_path, graph_nodes):
    """``./maglev demo --perturb m=0.98``: the bagged ground truth holds the lighter ball."""
    import os

    from maglev_analysis import bagio

    bag = tmp_path / "bag"
    r = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "demo", "--perturb", "m=0.98", "--no-move",
                        "--json", "--ns", f"perturb_{os.getpid()}", "--bag", str(bag),
                        "--log-dir", str(tmp_path / "logs"), "--timeout", "1000"],
                       env=ros_env, capture_output=True, text=True, timeout=1150)
    assert r.returncode in (0, 1), r.stderr[-3000:]
    summary = json.loads(r.stdout)
    assert summary["truth_plant"]["perturb"] == {"m": 0.98}
    assert (tmp_path / "logs" / "truth_plant.yaml").is_file()
    topic = next(n for n in bagio.topic_counts(bag) if n.endswith("ground_truth"))
    stamp = lambda m: m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec  # noqa: E731 - sim time
    rows = np.array([(stamp(msg), *msg.state) for _t, _recv, msg in bagio.read_messages(bag, [topic])])
    end = summary["metrics"]["levitating_until_s"]
    rows = rows[(rows[:, 0] > end - 1.3) & (rows[:, 0] < end - 0.5)]
    design = load_params()
    got = _current_per_gap(rows[:, 0], rows[:, 1:12], design, window=0.8)
    assert got == pytest.approx(math.sqrt(0.98 * design.plant.m * design.plant.g / design.plant.k),
                            rel=GRAPH_HOLD_REL)
