"""Loop margins at the plant input (maglev_control.margins): LQR, LQG, LTR, LQI, delay included."""

import json
from pathlib import Path

import numpy as np
import pytest

from maglev_control import margins as MG
from maglev_control.design import design_discrete_lqr, load_controller_weights
from maglev_estimator.observer import ObserverConfig
from maglev_model.params import load_params, load_ros_parameters

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def setup():
    params = load_params(REPO / "config" / "plant.yaml")
    weights = load_controller_weights(REPO / "config" / "controller.yaml")
    est = ObserverConfig.from_mapping(load_ros_parameters(REPO / "config" / "estimator.yaml", "e"))
    return params, weights, est


@pytest.fixture(scope="module")
def table(setup):
    params, weights, est = setup
    return MG.margin_table(params, weights, est, n_grid=1500)


def row(table, design, loop):
    (r,) = [r for r in table if r["design"] == design and r["loop"] == loop]
    return r


def test_entries_side_by_side(table):
    designs = {r["design"] for r in table}
    assert {"lqr", "lqg", "lqg_qi100", "ltr", "lqg_configured", "lqi"} <= designs
    for r in table:
        assert {"design", "loop", "gain_margin_db", "phase_margin_deg", "sensitivity_peak"} <= set(r)
        assert r["loop"] in ("e", "uy", "uz")
    json.dumps(table, allow_nan=False)  # strict JSON
    print("\n" + MG.format_margin_table(table))


def test_default_design_is_in_zone_a_on_every_loop(table):
    for design in ("lqr", "ltr", "lqg_configured", "lqi"):
        for loop in ("e", "uy", "uz"):
            r = row(table, design, loop)
            assert r["sensitivity_peak"] < 3.0 and r["zone_a"], r
            assert r["gain_margin_db"] > 6.0 and r["phase_margin_deg"] > 30.0, r


def test_ltr_recovers_the_lqr_loop(table):
    lqr = row(table, "lqr", "e")
    plain = row(table, "lqg", "e")
    qi = row(table, "lqg_qi100", "e")
    ltr = row(table, "ltr", "e")
    # raising q_i, then lowering q_x, brings the LQG loop to the LQR's (Figs 4.5, 4.6)
    d = [abs(r["sensitivity_peak"] - lqr["sensitivity_peak"]) for r in (plain, qi, ltr)]
    assert d[0] > d[1] > d[2]
    assert d[2] < 0.05
    assert abs(ltr["phase_margin_deg"] - lqr["phase_margin_deg"]) < abs(plain["phase_margin_deg"]
                                                                       - lqr["phase_margin_deg"])
    assert abs(ltr["phase_margin_deg"] - lqr["phase_margin_deg"]) < 2.0
    assert plain["sensitivity_peak"] > 3.0  # the un-recovered LQG is not in zone A


def test_lqi_costs_little_margin(table):
    lqg, lqi = row(table, "lqg_configured", "e"), row(table, "lqi", "e")
    assert lqi["phase_margin_deg"] <= lqg["phase_margin_deg"] + 0.5
    assert abs(lqi["sensitivity_peak"] - lqg["sensitivity_peak"]) < 0.05


def test_loop_matches_a_direct_evaluation(setup):
    """The state-space loop of the LQR e-channel equals the transfer function written out."""
    params, weights, _ = setup
    d = design_discrete_lqr(params, weights, 1e-3)
    w = np.array([3.0, 50.0, 300.0])
    ctrl = MG.controller_state_feedback(d.Kx, d.Ku, 1e-3)
    L = MG.loop_response(MG.loop_state_space(d.Ad, d.Bd, np.eye(9), ctrl, 0), w, 1e-3)
    # direct: with uy, uz closed and decoupled from e, L_e = (Kx_e (zI-Ad)^-1 Bd_e) z^-1 / (1 + Ku_ee z^-1)
    for om, Lv in zip(w, L):
        z = np.exp(1j * om * 1e-3)
        G = np.linalg.solve(z * np.eye(9) - d.Ad, d.Bd[:, 0])
        direct = (d.Kx[0] @ G) / z / (1 + d.Ku[0, 0] / z)
        assert Lv == pytest.approx(direct, rel=1e-6)


def test_plots(setup, tmp_path):
    params, weights, est = setup
    loops = MG.design_loops(params, weights, est, n_grid=300)
    paths = MG.plot_loops(loops, tmp_path)
    assert len(paths) == 6 and all(Path(p).stat().st_size > 1000 for p in paths)
