"""maglev_sim.bench runs end to end and reports its figures (speed is reported, not asserted)."""

import json

import pytest

from maglev_sim import bench

pytestmark = pytest.mark.slow


def test_bench_reports_every_figure(capsys):
    pytest.importorskip("control")
    assert bench.main(["--duration", "0.2", "--python-control-duration", "0.02", "--repeat", "1",
                       "--sampled-duration", "0.005", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    for key in ("real_time_factor", "engine_real_time_factor", "python_binding_real_time_factor",
                "python_control_real_time_factor", "python_control_sampled_real_time_factor",
                "speedup_vs_python_control", "meets_targets"):
        assert key in res, key
    assert res["real_time_factor"] > 0 and res["speedup_vs_python_control"] > 1.0
    assert res["internal_step"] == 1e-4


def test_bench_rejects_bad_durations(capsys):
    assert bench.main(["--duration", "0"]) == 2
    assert "--duration" in capsys.readouterr().err
