"""docs/exp4_lockstep.py: reading the rebuilt code's step log (no C++ and no lmnav run here)."""

import numpy as np
from conftest import docs_script


def _mod():
    return docs_script("exp4_lockstep")


def test_log_reading_first_sample_subgoal_and_extrema(tmp_path):
    m = _mod()
    cols = "E,stepnumber,subgoal_xt3,learn_block,sample_in0,sample_in1,sample_in2,subgoal_sample_in3,Vt_old"
    rows = ["0,0,0,0,0,0,0,-1,0", "0,1,0,0,0,0,0,-1,0.5",      # trial 0: a test, nothing stored
            "1,0,4,0,0,0,0,-1,3.0", "1,11,0,1,0.1,1.1,-1.3,0,2.0",  # trial 1: the reset step carries SD 4
            "1,12,1,1,0.2,1.0,-1.2,0,-4.0", "2,0,1,0,0,0,0,-1,"]      # a stopped run's last line
    (tmp_path / "steplog.csv").write_text(cols + "\n" + "\n".join(rows) + "\n")
    log = m.read_log(tmp_path / "steplog.csv")
    assert sorted(log) == [0, 1] and len(log[1]["E"]) == 3
    assert np.allclose(m.first_sample_input(log), [0.1, 1.1, -1.3, 0.0])
    assert m.code_subgoal(log[1]).tolist() == [0, 0, 1]
    # v = V_{t-1} / 100 into the extrema of the target it was seen under, from +-0.01
    vmax, vmin = m.code_extrema(log, 2, 5, 0.01, -0.01)
    assert np.allclose(vmax, [0.02, 0.01, 0.01, 0.01, 0.03]) and np.allclose(vmin, [-0.01, -0.04, -0.01, -0.01, -0.01])
    vmax1, _ = m.code_extrema(log, 1, 5, 0.01, -0.01)  # before trial 1: trial 0 only
    assert np.allclose(vmax1, [0.01, 0.01, 0.01, 0.01, 0.01])
    assert m.parse_trials("2-4") == [2, 3, 4] and m.parse_trials("3,7") == [3, 7]
