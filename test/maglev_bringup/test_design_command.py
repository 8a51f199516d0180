"""./maglev design: report content and error handling at the command boundary."""

import argparse
import json
from pathlib import Path

import pytest
import yaml

from maglev_bringup.commands import design as command
from maglev_control.design import design_report
from maglev_control.design import load_controller_weights
from maglev_estimator.design import load_estimator_weights
from maglev_model.params import load_params

REPO = Path(__file__).resolve().parents[2]
PLANT = REPO / "config" / "plant.yaml"


def _args(*argv):
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return parser.parse_args([*argv])


@pytest.fixture(scope="module")
def report():
    return design_report(
        load_params(PLANT),
        load_controller_weights(REPO / "config" / "controller.yaml"),
        load_estimator_weights(REPO / "config" / "estimator.yaml"),
    )


def test_report_structure(report):
    json.dumps(report)  # JSON-serialisable
    c = report["continuous"]
    assert len(c["lqr_poles"]) == 9 and all(len(p) == 2 for p in c["lqr_poles"])
    assert len(c["observer_poles"]) == 9
    assert len(c["lqr_gain"]) == 3 and len(c["lqr_gain"][0]) == 9
    assert len(c["observer_gain"]) == 9 and len(c["observer_gain"][0]) == 7
    assert c["table_4_1"]["lqr_worst_relative_error"] < 1e-2
    assert c["table_4_1"]["observer_worst_relative_error"] < 1e-2
    d = report["discrete"]
    assert d["period"] == 1e-3 and d["delay_samples"] == 1
    assert len(d["lqr_gain"]) == 3 and len(d["lqr_gain"][0]) == 12
    assert len(d["kalman_filter_gain"]) == 9 and len(d["kalman_filter_gain"][0]) == 7
    assert d["predicted_sigma"]["x"] == pytest.approx(31e-6, rel=3e-2)
    der = report["derived"]
    # Table 2.1's derived constants (printed to 3 digits; I_eq from the fitted k, X0)
    for key, value, rel in (("k_x", 172.0, 0.01), ("k_i", -1.63, 0.005), ("k_v", 1.25, 0.005),
                            ("L1", 0.131, 0.005), ("I_eq", 0.764, 0.002), ("w_n", 15.70, 1e-3),
                            ("period", 0.400, 1e-3), ("zeta", 3.99e-3, 0.002)):
        assert der[key] == pytest.approx(value, rel=rel), key
    assert der["E1"] == pytest.approx(4.57 * der["I_eq"], rel=1e-12)      # E1 = R I_eq
    # open loop: the slider lags (-1/T twice), the unstable vertical pair +-sqrt(k_x/m) shifted
    # by the coil, the lightly damped swing -zeta w_n +- j w_n twice
    poles = [complex(*p) for p in der["open_loop_poles"]]
    assert sum(1 for p in poles if abs(p + 1000.0) < 1e-6) == 2
    swing = [p for p in poles if abs(abs(p.imag) - 15.699) < 1e-2]
    assert len(swing) == 4 and all(p.real == pytest.approx(-3.99e-3 * 15.70, rel=0.01) for p in swing)
    assert max(p.real for p in poles) == pytest.approx(der["unstable_pole"])
    assert der["unstable_pole"] == pytest.approx(50.7, rel=3e-3)
    pbh = report["pbh"]
    assert pbh["controllable"] and pbh["observable"]
    assert pbh["controllability"]["rank"] == 9 and pbh["observability"]["rank"] == 9


def test_command_json(capsys):
    assert command.run(_args("--json")) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["discrete"]["period"] == 1e-3
    assert len(out["continuous"]["observer_poles"]) == 9
    # the Table 4.1 observer poles, as printed (1 %)
    re = sorted(p[0] for p in out["continuous"]["observer_poles"])
    table = sorted([-1.50e4, -4.58e3, -4.58e3, -1.00e3, -954.0, -954.0, -76.1, -76.1, -31.6])
    assert re == pytest.approx(table, rel=0.01)
    # the discrete LQR at 1 kHz is stable, its poles inside the unit circle
    assert 0.9 < out["discrete"]["lqr_max_abs_pole"] < 1.0


def test_command_period_and_table(capsys):
    assert command.run(_args("--period", "0.0005")) == 0
    text = capsys.readouterr().out
    assert "period 0.0005 s" in text and "Table 4.1" in text and "PBH" in text


def _bad_plant(tmp_path, mutate):
    data = yaml.safe_load(PLANT.read_text())
    mutate(data)
    path = tmp_path / "plant.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d["plant"].__setitem__("m", -1), "error: plant.m = -1: expected a finite value > 0 (kg)"),
        (lambda d: d["plant"].pop("R"), "error: plant.R = <missing>"),
        (lambda d: d["plant"].__setitem__("k", "big"), "error: plant.k = 'big'"),
    ],
)
def test_command_rejects_bad_plant(tmp_path, capsys, mutate, message):
    assert command.run(_args("--config", str(_bad_plant(tmp_path, mutate)))) == 2
    err = capsys.readouterr().err
    assert err.startswith(message), err


def test_command_rejects_bad_period(capsys):
    assert command.run(_args("--period", "0")) == 2
    assert "error: period = 0.0" in capsys.readouterr().err


def test_command_rejects_missing_file(tmp_path, capsys):
    assert command.run(_args("--config", str(tmp_path / "none.yaml"))) == 2
    assert "error: plant_file" in capsys.readouterr().err


def test_help_line():
    assert isinstance(command.HELP, str) and command.HELP
