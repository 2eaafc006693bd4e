"""experiments.layout_check: a lane's state does not depend on the batch width (CPU)."""

import json

import pytest

from experiments import layout_check


def test_lane_state_same_at_other_widths_on_cpu(tmp_path, capsys):
    out = tmp_path / "layout.json"
    rc = layout_check.main(["exp2", "--steps", "400", "--widths", "2,5", "--json", str(out)])
    assert rc == 0
    got = json.loads(out.read_text())
    assert got["w2_p1"] is True and got["w5_p4"] is True and got["steps"] == 400
    assert "width 5 position 4: same" in capsys.readouterr().out


@pytest.mark.parametrize("argv,msg", [(["exp2", "--widths", "2,x"], "--widths"),
                                      (["exp2", "--steps", "0"], "--steps"),
                                      (["exp2", "--lane", "99", "--widths", "2"], "--lane")])
def test_bad_arguments_exit_2(argv, msg, capsys):
    with pytest.raises(SystemExit) as e:
        raise SystemExit(layout_check.main(argv))
    assert e.value.code == 2
    assert msg in capsys.readouterr().err
