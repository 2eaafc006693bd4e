"""experiments.mjx_study: a budgeted reduced study reports per-lane progress and the step cost."""

import json

from experiments import mjx_study


def test_budgeted_study_stops_after_the_budget_and_reports_progress(tmp_path, capsys):
    out = tmp_path / "s.json"
    rc = mjx_study.main(["exp1", "--physics", "kinematic", "--seeds", "2", "--epoch-cap", "5",
                         "--budget-s", "0", "--chunk-steps", "6000", "--json", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["seeds"] == 2 and d["stopped_early"] is True  # a zero budget stops after one chunk
    assert d["total_steps"] == [6000, 6000]
    assert d["epochs"][0] >= 1 and len(d["test_phases_reached"]) == 2
    # E = 0 is a test trial in Exp. 1: it has ended, so every seed has one test record
    assert all(len(t) >= 1 for t in d["test_phases_reached"])
    assert d["us_per_control_step"] > 0 and d["converged"] == 0
    assert "ms per control step" in capsys.readouterr().out


def test_bad_arguments_exit_2(capsys):
    assert mjx_study.main(["exp1", "--physics", "kinematic", "--seeds", "0"]) == 2
    assert mjx_study.main(["exp1", "--physics", "kinematic", "--condition", "nope"]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "nope" in err
