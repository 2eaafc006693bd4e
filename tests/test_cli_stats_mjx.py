"""experiments.stats with --physics mjx end to end in a real process (issue 20): a 2-seed Exp. 1
study with an epoch cap of 2 (MuJoCo MJX NIMM robot), checking exit 0, the report and the written
stats.json / trials.csv / tests.csv. About 1.5 min on 2 loaded CPU cores, most of it compiling."""

from __future__ import annotations

import csv
import json

from conftest import run_module


def test_stats_exp1_mjx_two_seeds_end_to_end(env, tmp_path):
    out = tmp_path / "o"
    r = run_module(env, "experiments.stats", "exp1", "--physics", "mjx", "--seeds", "2", "--set",
                   "learning.epoch_cap=2", "--quiet", "--no-figures", "--out", out, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    assert "hit the epoch cap" in r.stdout or "converged 2/2" in r.stdout
    payload = json.loads((out / "stats.json").read_text())
    assert payload["physics"] == "mjx"
    assert payload["config"]["learning"]["epoch_cap"] == 2
    assert payload["wall_s"] > 0 and payload["compile_s"] > 0 and payload["device"]
    # MJX lanes' last bits depend on the batch width: a physics body stays on one device unless asked
    assert " x" not in payload["device"], payload["device"]
    conds = payload["conditions"]
    assert sorted(conds) == ["with_ico", "without_ico"]
    with (out / "trials.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted((r_["condition"], int(r_["seed"])) for r_ in rows) == [
        ("with_ico", 0), ("with_ico", 1), ("without_ico", 0), ("without_ico", 1)]
    for row in rows:
        assert row["status"] in ("converged", "epoch_cap"), row  # nothing diverged
        assert 1 <= int(row["epochs"]) <= 2, row  # the cap is honoured
        assert (row["status"] == "converged") == (row["converged"] == "1"), row
    for name, s in conds.items():
        assert s["n"] == 2 and s["diverged"] == 0, (name, s)
        assert s["converged"] == sum(r_["status"] == "converged" for r_ in rows if r_["condition"] == name)
    assert (out / "tests.csv").read_text().startswith("seed,condition,trial,reached,steps")
