"""./maglev faults machinery: cases run and report name, expected, observed, passed."""

import json

import pytest

from maglev_bringup import cli
from maglev_bench import faults

KEYS = ("name", "expected", "observed", "passed")


def test_faults_lists_every_case_of_the_issue(capsys):
    assert cli.main(["faults", "--list", "--json"]) == 0
    names = set(json.loads(capsys.readouterr().out)["cases"])
    assert names >= {"kill_estimator", "kill_controller", "kill_recorder", "hall_stuck", "hall_saturated",
                     "hall_open", "current_open", "sample_loss_5pct", "sample_loss_30pct", "late_commands",
                     "board_link_loss", "malformed_packets", "bad_service_inputs", "bad_yaml"}
    assert cli.main(["faults", "--case", "nosuch"]) == 2


def test_faults_malformed_packets_case_has_its_keys():
    res = faults.case_malformed_packets()
    for key in KEYS:
        assert key in res, key


@pytest.mark.graph
def test_faults_bad_yaml_case(ros_env, tmp_path):
    res = faults.case_bad_yaml(tmp_path)
    for key in KEYS:
        assert key in res, key
    assert len(res["trials"]) == 3


@pytest.mark.graph
@pytest.mark.slow
def test_faults_graph_case_reports_outcome(ros_env, capsys):
    cli.main(["faults", "--case", "kill_estimator", "--json", "-q"])
    res = json.loads(capsys.readouterr().out)
    (case,) = res["cases"]
    for key in KEYS + ("touched_pole_face", "data_kept", "diagnostic"):
        assert key in case, (key, case)
    assert res["total"] == 1
