"""docs/exp4_authors_cpp.py reads the rebuilt C++ runs' output files (no simulation)."""

import importlib.util
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _mod():
    spec = importlib.util.spec_from_file_location("exp4_authors_cpp", ROOT / "docs" / "exp4_authors_cpp.py")
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    return m


def test_read_runs_tells_converged_capped_and_unfinished(tmp_path):
    m = _mod()
    for seed, text in ((1, "Epochs Number = 371\n"), (2, "Epochs Number = 61\n"),
                       (10, "Fail to lean!!!! 1000 iterations \n" * 3), (3, None), (4, "")):
        d = tmp_path / f"seed{seed}"
        d.mkdir()
        if text is not None:
            (d / "Results_ENV1_22_10.txt").write_text(text)
    (tmp_path / "seedling").mkdir()  # not a seed directory
    assert m.read_runs(tmp_path) == [(1, "converged", 371), (2, "converged", 61), (3, "unfinished", None),
                                     (4, "unfinished", None), (10, "capped", None)]
    assert m.main(["table", str(tmp_path), "--csv", str(tmp_path / "t.csv")]) == 0
    assert (tmp_path / "t.csv").read_text().splitlines()[1] == "1,converged,371"
    assert m.main(["table", str(tmp_path / "missing")]) == 2


def test_phase0_changes_take_the_subgoal_0_units():
    m = _mod()
    w = np.zeros((3, 24))
    w[1, 0], w[1, 12], w[1, 1] = 0.5, -0.25, 9.0  # units 0 and 12 are phase 0, unit 1 is not
    w[2, 0] = 0.5
    assert m.phase0_changes(w, 2) == [0.75, 0.25, None]
    assert m._weights("1 2\n3 4\n").tolist() == [[0, 0], [1, 2], [3, 4]]
