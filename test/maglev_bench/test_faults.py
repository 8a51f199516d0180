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


def test_faults_malformed_packets_case_passes_on_its_counts():
    count = 2000
    res = faults.case_malformed_packets(count)
    for key in KEYS:
        assert key in res, key
    assert res["passed"] is True and all(res["checks"].values()), res["observed"]
    c = res["counts"]
    rejected = sum(v for k, v in c.items() if k.startswith("rejected_"))
    dropped = c["stale"] + c["duplicates"] + c["out_of_order"]
    assert rejected + c["accepted"] + dropped == count + 2            # each datagram counted once
    assert c["rejected_foreign_source"] == c["foreign"] > 0
    assert c["rejected_bad_type"] >= c["command"] > 0
    assert f"{count} datagrams: {count + 2} accounted" in res["observed"]


@pytest.mark.graph
def test_faults_bad_yaml_case(ros_env, tmp_path):
    res = faults.case_bad_yaml(tmp_path)
    for key in KEYS:
        assert key in res, key
    assert res["passed"] is True, res["observed"]
    syntax, out_of_range, plant = res["trials"]
    for trial in res["trials"]:
        assert trial["exit"] not in (0, None), trial
    assert "bad_syntax.yaml" in syntax["message"]                       # names the file
    assert "loop_period" in out_of_range["message"] and "-1.0" in out_of_range["message"]
    assert "plant.m = -0.0637" in plant["message"] and "> 0" in plant["message"]  # value and rule


@pytest.mark.graph
@pytest.mark.slow
def test_faults_graph_case_reports_outcome(ros_env, capsys):
    cli.main(["faults", "--case", "kill_estimator", "--json", "-q"])
    res = json.loads(capsys.readouterr().out)
    (case,) = res["cases"]
    for key in KEYS + ("touched_pole_face", "data_kept", "diagnostic"):
        assert key in case, (key, case)
    assert res["total"] == 1
    # the estimator killed mid-levitation: the controller lands the ball without touching
    # the pole, says why, and the bag keeps what was recorded
    assert case["passed"] is True, case["observed"]
    assert case["touched_pole_face"] is False and case["data_kept"] is True
    assert case["ball_on_support_at_end"] is True
    assert case["checks"]["outcome"] and case["checks"]["diagnostic"]
    assert "controlled landing" in case["observed"] and "no state_estimate" in case["observed"]
