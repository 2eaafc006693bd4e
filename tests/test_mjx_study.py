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


def test_checkpointed_study_stops_on_budget_and_resumes_to_the_uninterrupted_result(tmp_path):
    base = ["exp1", "--physics", "kinematic", "--seeds", "2", "--epoch-cap", "4", "--chunk-steps", "3000"]
    ck = tmp_path / "ck"
    a, b, u = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "u.json"
    assert mjx_study.main(base + ["--budget-s", "0", "--checkpoint-dir", str(ck), "--json", str(a)]) == 0
    first = json.loads(a.read_text())
    assert first["stopped_early"] is True and first["total_steps"] == [3000, 3000]
    assert mjx_study.main(base + ["--budget-s", "1e9", "--checkpoint-dir", str(ck), "--resume", "--json", str(b)]) == 0
    assert mjx_study.main(base + ["--budget-s", "1e9", "--json", str(u)]) == 0
    done, ref = json.loads(b.read_text()), json.loads(u.read_text())
    assert done["resumed_from_chunk"] == 0 and done["stopped_early"] is False
    for k in ("epochs", "total_steps", "trials", "test_phases_reached", "w1", "converged"):
        assert done[k] == ref[k], k
    assert mjx_study.main(base + ["--resume"]) == 2  # --resume needs --checkpoint-dir
