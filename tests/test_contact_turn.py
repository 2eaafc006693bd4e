"""experiments.contact_turn: the MJX wall-contact measurement behind robot.contact_turn_rate."""

import json

import pytest

pytest.importorskip("mujoco.mjx")

from experiments import contact_turn  # noqa: E402


def test_mjx_hexapod_turns_into_the_wall_and_the_fit_follows(tmp_path, capsys):
    out = tmp_path / "ct.json"
    assert contact_turn.main(["exp3", "--headings", "150", "--steps", "150", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    run = d["runs"]["150.0"]
    # MJX: the hexapod started at 150 deg ends facing the wall (180 deg); the plain slide keeps 150
    assert run["mjx"][-1][2] > 3.0 and abs(run["slide"][-1][2] - 2.618) < 1e-3
    # the fitted kinematic contact turn also ends near the wall normal, with a positive rate
    assert d["contact_turn_rate"] > 0.0 and run["turn"][-1][2] > 2.9 and d["rms_deg"] < 15.0


def test_bad_headings(capsys):
    assert contact_turn.main(["exp3", "--headings", "45"]) == 2
    assert "--headings" in capsys.readouterr().err
