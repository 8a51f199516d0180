"""maglev_analysis.fidelity: the row rules, the scenario expect: blocks, and a subset of rows for real."""

from __future__ import annotations

import json
import math

import pytest

from maglev_analysis import fidelity as F
from maglev_bringup import offline
from maglev_model.params import load_params
from maglev_model.validation import ParameterError
from maglev_sim.scenarios import list_scenarios, load_scenario


def row(**kw):
    base = dict(source="Fig. X", quantity="q", unit="m", thesis=1.0, thesis_conditions="c",
                predicted=1.0, measured=1.0, rel_tol=0.05)
    base.update(kw)
    return F.Row(**base)


def test_row_is_judged_measured_against_predicted():
    assert row(predicted=2.0, measured=2.09, thesis=2.0).passed            # 4.5 % < 5 %
    assert not row(predicted=2.0, measured=2.11, thesis=2.0).passed        # 5.5 %
    assert row(predicted=1e-9, measured=1.5e-6, abs_tol=2e-6, thesis=None,
               tolerance_reason="~0 swing").passed                          # the absolute part
    assert not row(measured=math.nan).passed                                 # not measured: fails
    d = row(predicted=2.0, measured=2.09, thesis=2.0).as_dict()
    assert set(d) >= {"source", "quantity", "thesis", "predicted", "measured", "tolerance", "passed",
                      "deviation_from_thesis", "law"}
    assert d["tolerance"]["value"] == pytest.approx(0.1) and d["passed"] is True
    assert d["deviation_from_thesis"]["relative"] == pytest.approx(0.045)
    json.dumps(row(measured=math.nan).as_dict(), allow_nan=False)            # strict JSON


def test_rows_need_reasons():
    # a deviation from the thesis above 10 % must name its cause: without, the row fails
    bare = row(thesis=1.0, predicted=1.2, measured=1.2)
    assert not bare.passed and "deviation_reason" in bare.problems()[0]
    assert bare.as_dict()["problems"] and "RULE BROKEN" in F.format_table([bare])
    assert row(thesis=1.0, predicted=1.2, measured=1.2, deviation_reason="1 kHz against 10 kHz").passed
    assert row(thesis=1.0, predicted=1.09, measured=1.09).passed             # 9 %: no reason needed
    # a tolerance wider than 15 % must say why
    assert "tolerance_reason" in row(rel_tol=0.2).problems()[0] and not row(rel_tol=0.2).passed
    assert not row(predicted=1e-6, measured=1e-6, abs_tol=1e-6, thesis=None).passed
    assert row(rel_tol=0.2, tolerance_reason="noise").tolerance == pytest.approx(0.2)
    assert row(rel_tol=0.15).passed                                          # 15 % is allowed


def test_expect_blocks_parse_and_check():
    specs = F.parse_expect({"max_abs_x_m": {"predicted": 0.55e-3, "rel_tol": 0.1, "thesis": 0.23e-3,
                                            "deviation_reason": "1 kHz LQG against the 10 kHz LQR"},
                            "moves.0.max_speed": {"predicted": 0.1874, "rel_tol": 0.001}}, "demo")
    result = {"metrics": {"max_abs_x_m": 0.58e-3}, "moves": [{"max_speed": 0.18745}], "through": "offline"}
    rows = F.expect_checks(specs, result, "lqg", "Fig. 4.10")
    assert [r.passed for r in rows] == [True, True] and rows[0].law == "lqg"
    result["metrics"]["max_abs_x_m"] = 0.7e-3
    assert not F.expect_checks(specs, result)[0].passed
    # a quantity the run lacks fails the check
    (missing,) = F.expect_checks(F.parse_expect({"residual_swing_m.y": {"predicted": 1e-3, "rel_tol": 0.1}},
                                                "demo"), {"metrics": {}})
    assert not missing.passed and math.isnan(missing.measured)
    # a deviation nobody explained fails too
    (unexplained,) = F.expect_checks(F.parse_expect({"max_abs_x_m": {"predicted": 0.55e-3, "rel_tol": 0.1,
                                                                     "thesis": 0.23e-3}}, "demo"),
                                     {"metrics": {"max_abs_x_m": 0.55e-3}})
    assert not unexplained.passed and "deviation_reason" in unexplained.problems()[0]
    for bad, words in (({"peak_x": 0.23e-3}, "expected a mapping"),
                       ({"peak_x": {"predicted": "a", "rel_tol": 0.1}}, "predicted"),
                       ({"peak_x": {"predicted": 1.0}}, "rel_tol"),
                       ({"peak_x": {"predicted": 1.0, "rel_tol": 0.1, "colour": 1}}, "unknown field"),
                       ({"peak_x": {"predicted": 1.0, "rel_tol": 0.5}}, "tolerance_reason")):
        with pytest.raises(ParameterError, match=words):
            F.parse_expect(bad, "demo")


@pytest.fixture(scope="module")
def ctx():
    return F.FidelityContext(load_params(), offline._node_parameters("controller", {}),
                             offline._node_parameters("estimator", offline.SIMULATED_RIG_ESTIMATOR),
                             offline.run, offline.load_scenario, offline.sim_options)


def test_every_scenario_expect_block_parses_and_thesis_scenarios_name_their_law():
    for name in list_scenarios():
        sc = load_scenario(name)
        F.parse_expect(sc.expect, name)
        if sc.expect:
            assert sc.controller.get("levitation_law") in ("lqg", "lqi", "lqr"), name


def test_expect_blocks_are_the_live_linear_predictions(ctx):
    """The numbers recorded in the scenario files are what the linear loop predicts now."""
    for name in ("impulse_vibration_control", "impulse_no_vibration_control"):
        m = F.predict_impulses(ctx, name)["metrics"]
        exp = load_scenario(name).expect
        assert m["max_abs_x_m"] == pytest.approx(exp["max_abs_x_m"]["predicted"], rel=0.01)
        for ax in ("y", "z"):
            key = f"ring_down.0.peak_{ax}_m"
            assert m["ring_down"][0][f"peak_{ax}_m"] == pytest.approx(exp[key]["predicted"], rel=0.01)
    for name, mode in (("conveyance_period_0p3_open", "none"), ("conveyance_period_0p5_open", "none"),
                       ("conveyance_2dof_period_0p3", "2dof"), ("conveyance_2dof_period_0p4", "2dof"),
                       ("conveyance_2dof_period_0p5", "2dof")):
        pred = F.predict_servo_move(ctx, name, mode)["residual_swing"]
        assert pred == pytest.approx(load_scenario(name).expect["residual_swing_m.y"]["predicted"], rel=0.01)


def test_linear_impulse_prediction_is_the_lqg_at_1khz(ctx):
    """The impulse peak of the discrete LQG loop: 0.55 mm, not the 10 kHz LQR's 0.23 mm."""
    m = F.predict_impulses(ctx, "impulse_vibration_control")["metrics"]
    assert 0.53e-3 < m["max_abs_x_m"] < 0.57e-3
    assert m["ring_down_time_s"]["y"] == pytest.approx(0.97, abs=0.02)


@pytest.mark.slow
def test_design_rows_and_the_free_swing_pass_for_real(ctx):
    rows = F.build_rows(ctx, ["table_2_1", "table_4_1", "free_swing"])
    assert len(rows) >= 19
    failed = [(r.source, r.quantity, r.predicted, r.measured, r.problems()) for r in rows if not r.passed]
    assert not failed
    by = {r.quantity: r for r in rows}
    assert by["k_x = 2 k I^2 / X^3"].predicted == pytest.approx(172.0, rel=0.01)
    assert by["natural period T_y = 2 pi sqrt(m / k_y)"].measured == pytest.approx(0.400, rel=0.02)
    for r in rows:
        dev = r.deviation
        assert dev is None or abs(dev) <= F.THESIS_DEVIATION_LIMIT or r.deviation_reason


def test_fidelity_command_json_and_bad_group(capsys):
    from maglev_bringup import cli

    assert cli.main(["fidelity", "--group", "table_2_1", "--json", "-q"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["total"] == len(out["rows"]) == 5 and out["passed"] == 5 and out["failed"] == []
    assert {r["source"] for r in out["rows"]} == {"Table 2.1"}
    assert cli.main(["fidelity", "--group", "nosuch"]) == 2
    assert "expected one of" in capsys.readouterr().err
