"""./maglev soak machinery: a short soak reports memory, drift and deadline keys (no timing asserted)."""

import json

import pytest

from maglev_bringup import cli

pytestmark = [pytest.mark.graph, pytest.mark.slow]


def test_soak_reports_memory_drift_and_deadlines(ros_env, capsys):
    cli.main(["soak", "--minutes", "0.1", "--window", "2", "--json", "-q"])
    res = json.loads(capsys.readouterr().out)
    assert res.get("ok"), res
    mem = res["memory"]
    assert set(mem["rss_start_bytes"]) == set(mem["rss_end_bytes"]) and mem["growth_percent"]
    assert len(res["estimate"]["drift_m"]) == 3
    for key in ("missing_commands", "late_commands", "estimator_seq_gaps", "steps"):
        assert key in res["deadlines"], key
    assert "levitating_at_end" in res and "touched_pole_face" in res


def test_soak_rejects_bad_arguments(capsys):
    assert cli.main(["soak", "--minutes", "0"]) == 2
    assert cli.main(["soak", "--window", "0"]) == 2
