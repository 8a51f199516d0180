"""Identification (SPEC section 11): pure fits, simulated experiments, CLI."""

import copy
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from maglev_analysis import identify as idf
from maglev_analysis import procedures as P


@pytest.fixture(scope="module")
def params():
    from maglev_model.params import default_params

    return default_params()


# ----------------------------------------------------------------------------
# fits on exact data


def test_identify_liftoff_exact(params):
    p = params.plant
    x = np.linspace(0, 4e-3, 9)
    i = math.sqrt(p.m * p.g / p.k) * (p.X + x)
    r = idf.fit_liftoff(x, i, p.m, p.g, p.X1)
    assert r["k"] == pytest.approx(p.k, rel=1e-10)
    assert r["X0"] == pytest.approx(p.X0, rel=1e-9)
    assert r["I1"] == pytest.approx(p.I_eq, rel=1e-10)
    with pytest.raises(ValueError):
        idf.fit_liftoff(x, -i, p.m, p.g, p.X1)


def test_identify_lr_step_and_inductance_exact(params):
    p = params.plant
    xs = np.linspace(0, 10e-3, 11)
    L = p.inductance(xs)
    t = np.arange(0, 0.25, 1e-4)
    for x, Lx in zip(xs[:3], L[:3]):
        i = 0.1 + (0.6 - 0.1) * (1 - np.exp(-t * p.R / Lx))
        r = idf.fit_lr_step(t, i, 0.0, e_before=0.1 * p.R, e_after=0.6 * p.R)
        assert r["L"] == pytest.approx(Lx, rel=1e-8)
        assert r["R"] == pytest.approx(p.R, rel=1e-8)
    r = idf.fit_inductance(xs, L, p.X)
    assert r["Q"] == pytest.approx(p.Q, rel=1e-10)
    assert r["L0"] == pytest.approx(p.L0, rel=1e-10)
    assert r["L1"] == pytest.approx(p.L1, rel=1e-10)


def test_identify_split_steps():
    k = np.arange(1000)
    t = k * 1e-3
    e = np.where((k % 400) < 200, 0.5, 2.5)
    i = e / 4.57
    steps = idf.split_steps(t, e, i)
    assert [round(s["t_step"], 3) for s in steps] == [0.2, 0.4, 0.6, 0.8]
    assert steps[0]["e_before"] == 0.5 and steps[0]["e_after"] == 2.5
    assert steps[1]["e_before"] == 2.5 and steps[1]["e_after"] == 0.5


def test_identify_hall_exact(params):
    from maglev_model.hall import hall_nonlinear

    h, X1, I1 = params.hall, params.plant.X1, params.plant.I_eq
    pts = [(0, 0, 0, i) for i in np.arange(0.1, 1.01, 0.05)]
    pts += [(x, 0, 0, I1) for x in np.arange(-2e-3, 3.01e-3, 0.5e-3)]
    pts += [(0, y, 0, I1) for y in np.arange(-3e-3, 3.01e-3, 0.5e-3) if abs(y) > 1e-9]
    pts += [(0, 0, z, I1) for z in np.arange(-3e-3, 3.01e-3, 0.5e-3) if abs(z) > 1e-9]
    x, y, z, i = (np.array(c, dtype=float) for c in zip(*pts))
    H = hall_nonlinear(x, y, z, i, params).T
    r = idf.fit_hall(x, y, z, i, H, X1)
    norm = h.p / X1 + h.s  # the source's normalisation p/X1 + s = 1 (0.9992 here)
    assert r["a"] == pytest.approx(h.a * norm, rel=1e-9)
    assert r["b"] == pytest.approx(h.b * norm, rel=1e-9)
    assert r["p"] == pytest.approx(h.p / norm, rel=1e-9)
    assert r["s"] == pytest.approx(h.s / norm, rel=1e-9)
    assert r["normalisation"] == pytest.approx(1.0, abs=1e-9)
    r2 = idf.fit_hall(x, y, z, i, H, X1, normalised_intercept=False)
    assert r2["q"] == pytest.approx(h.q / norm, rel=1e-9)
    assert r2["r"] == pytest.approx(h.r / norm, rel=1e-9)
    ps = idf.fit_hall_per_sensor(x, y, z, i, H, X1)
    truth = P._truth_hall_per_sensor(params)
    k = np.asarray(ps["k"])
    for j in range(4):
        for n in range(4):
            assert k[j, n] == pytest.approx(truth[f"k{j + 1}{n + 1}"], rel=1e-8)
    np.testing.assert_allclose(ps["H1"], [truth[f"H1{n}"] for n in range(1, 5)], rtol=1e-10)


def test_identify_free_vibration_exact(params):
    p = params.plant
    w_n, zeta = p.w_n, p.zeta
    t = np.arange(0, 40, 5e-3)
    y = idf.damped_sinusoid(t, 2e-3, zeta * w_n, w_n * math.sqrt(1 - zeta**2), 0.3, 1e-4)
    for method in ("windowed", "global"):
        r = idf.fit_free_vibration(t, y, p.m, method=method)
        assert r["k_y"] == pytest.approx(p.k_y, rel=1e-4), method
        assert r["c_y"] == pytest.approx(p.c_y, rel=1e-3), method
    ld = idf.log_decrement(t, y)
    assert ld["zeta"] == pytest.approx(zeta, rel=0.02)
    # amplitude-dependent damping dA/dt = -sigma A - beta A^3 (as the coupling causes)
    sigma, beta = zeta * w_n, -4900.0
    tc = np.linspace(0.8, 39, 25)
    A0 = 2.5e-3
    u = (A0**-2 + beta / sigma) * np.exp(2 * sigma * tc) - beta / sigma
    env = idf.fit_envelope(tc, 1 / np.sqrt(u))
    assert env["decay"] == pytest.approx(sigma, rel=1e-6)
    assert env["beta"] == pytest.approx(beta, rel=1e-4)


def test_identify_slider_exact():
    T, dt = 1.0e-3, 1e-4
    w = 2 * np.pi * np.array([5, 50, 100, 160, 200])
    r = idf.fit_slider_time_constant(w, idf.slider_position_response(T, w, dt), dt=dt, T0=3e-3)
    assert r["T"] == pytest.approx(T, rel=1e-8)
    r = idf.fit_slider_time_constant(w, idf.slider_position_response(T, w, dt), dt=dt, part="both")
    assert r["T"] == pytest.approx(T, rel=1e-8)
    r = idf.fit_slider_time_constant(w, 1 / (1j * w * T + 1), dt=None)
    assert r["T"] == pytest.approx(T, rel=1e-8)
    # the sine regression recovers amplitude and phase
    t = np.arange(0, 1, dt)
    c = idf.sine_response(t, 0.3 * np.cos(2 * np.pi * 7 * t - 0.4) + 0.01 * t, 2 * np.pi * 7, trend=True)
    assert abs(c) == pytest.approx(0.3, rel=1e-6)
    assert np.angle(c) == pytest.approx(-0.4, abs=1e-6)


# ----------------------------------------------------------------------------
# simulated experiments on the rig: the identified values within 2 %


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("procedure", ["force", "inductance", "hall", "hall-per-sensor", "horizontal", "slider"])
def test_identify_simulated_within_2_percent(params, procedure, seed):
    res = P.run(procedure, params, simulate=True, seed=seed)
    assert res["relative_error"], res
    worst = max(res["relative_error"].items(), key=lambda kv: kv[1])
    assert worst[1] < 0.02, (procedure, seed, worst, res["values"], res["truth"])
    needed = {"force": {"k", "X0"}, "inductance": {"Q", "L0"}, "hall": set("abpsqr"),
              "horizontal": {"k_y", "c_y"}, "slider": {"T"}}.get(procedure, set())
    assert needed <= set(res["relative_error"])


def test_identify_csv_roundtrip(params, tmp_path):
    res = P.run("force", params, simulate=True, seed=5)
    path = tmp_path / "force.csv"
    P.write_columns(path, res["data"], comment="lift-off\ncurrents")
    data = P.read_columns(path)
    again = P.run("force", params, data=data)
    assert again["values"] == pytest.approx(res["values"], rel=1e-12)
    with pytest.raises(ValueError, match="missing columns"):
        P.run("force", params, data={"x": data["x"]})


def test_identify_horizontal_from_bag(params, tmp_path):
    """The free vibration recorded as ground_truth in a bag gives the same k_y, c_y."""
    from maglev_analysis import bagio
    from maglev_analysis.bagwriter import SplitBagWriter

    d = P.PROCEDURES["horizontal"].simulate(params, seed=2)
    store = bagio.typestore()
    T = store.types
    w = SplitBagWriter(tmp_path / "vib", store)
    h = w.add_topic("/rig/ground_truth", "maglev_msgs/msg/GroundTruth")
    for k, (t, y) in enumerate(zip(d["t"], d["y"])):
        sec = int(t)
        st = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))
        state = np.zeros(11)
        state[2] = y
        m = T["maglev_msgs/msg/GroundTruth"](header=T["std_msgs/msg/Header"](stamp=st, frame_id=""), seq=k,
                                             state=state, disturbance_force=np.zeros(3), hall_drift=np.zeros(4),
                                             resistance=4.57, pole_contact=False, on_support=False)
        w.write(h, int(1.7e18 + t * 1e9), store.serialize_cdr(m, "maglev_msgs/msg/GroundTruth"))
    w.close()
    cols = P.load_data(tmp_path / "vib", "horizontal")
    r_bag = P.run("horizontal", params, data=cols)
    r_csv = P.run("horizontal", params, data=d)
    assert r_bag["values"]["k_y"] == pytest.approx(r_csv["values"]["k_y"], rel=1e-6)
    assert r_bag["values"]["c_y"] == pytest.approx(r_csv["values"]["c_y"], rel=1e-4)


def test_identify_sine_segments():
    dt = 1e-3
    parts, fs = [], []
    for f in (2.0, 7.0, 31.0):
        t = np.arange(0, 2.0, dt)
        parts.append(np.sin(2 * np.pi * f * t + 0.1))
        fs.append(f)
    u = np.concatenate(parts)
    t = np.arange(u.size) * dt
    seg = P.sine_segments(t, u)
    found = sorted({float(v) for v in seg if v > 0})
    np.testing.assert_allclose(found, fs, rtol=1e-4)


def _deep_merge(dst, src):
    for k, v in src.items():
        if isinstance(v, dict):
            _deep_merge(dst.setdefault(k, {}), v)
        else:
            dst[k] = v


@pytest.mark.slow
def test_identify_cli_all_writes_plant_yaml_snippet(params, config_dir, tmp_path, ros_env):
    out_yaml = tmp_path / "identified.yaml"
    proc = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "identify", "all", "--simulate",
                           "--seed", "4", "--json", "--output", str(out_yaml), "--tolerance", "0.02",
                           "--save-data", str(tmp_path / "data.csv")],
                          env=ros_env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    names = [p["procedure"] for p in rep["procedures"]]
    assert names == ["force", "inductance", "hall", "hall-per-sensor", "horizontal", "slider"]
    for p in rep["procedures"]:
        assert max(p["relative_error"].values()) < 0.02, p["procedure"]
    snippet = yaml.safe_load(out_yaml.read_text())
    assert set(snippet["plant"]) == {"k", "X0", "Q", "L0", "k_y", "c_y", "k_z", "c_z", "T"}
    assert set(snippet["hall"]) == {"a", "b", "p", "s", "q", "r", "per_sensor"}
    # the snippet merged into config/plant.yaml is a valid parameter file
    from maglev_model.params import params_from_dict

    base = yaml.safe_load((config_dir / "plant.yaml").read_text())
    merged = copy.deepcopy(base)
    _deep_merge(merged, snippet)
    new = params_from_dict(merged)
    assert new.plant.k == pytest.approx(params.plant.k, rel=0.02)
    assert new.hall.per_sensor_k_array.shape == (4, 4)
    # the saved data reproduces the result with --data
    again = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "identify", "slider", "--data",
                            str(tmp_path / "data_slider.csv"), "--json"], env=ros_env, capture_output=True,
                           text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    t_again = json.loads(again.stdout)["procedures"][0]["values"]["T"]
    assert t_again == pytest.approx(snippet["plant"]["T"], rel=1e-6)
    bad = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "identify", "all", "--data", "x.csv"],
                         env=ros_env, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
