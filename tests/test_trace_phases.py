"""experiments.trace_phases: the per-(trial, phase) summary (hand-built records, no simulation)."""

import numpy as np

from experiments import calibrate_mjx, trace_phases
from lmnav.config import load_config
from lmnav.params import static_from_config


def _records(parts):
    """Per-step records from (trial, sd_before, sd_after, n_steps, psi_deg, motor_u) runs."""
    cols = {k: [] for k in ("epoch", "sd_before", "sd", "psi", "motor_u")}
    for trial, k, k_after, n, psi, mu in parts:
        cols["epoch"] += [trial] * n
        cols["sd_before"] += [k] * n
        cols["sd"] += [k] * (n - 1) + [k_after]
        cols["psi"] += list(np.radians(psi + np.arange(n, dtype=float)))  # +1 deg per step
        cols["motor_u"] += [mu] * n
    t = len(cols["epoch"])
    recs = {k: np.asarray(v) for k, v in cols.items()}
    recs["x"], recs["y"] = np.full(t, 26.0), np.linspace(-15.0, 0.0, t)
    z = np.zeros(t)
    recs.update(eps=z, m=z, ico=z, a=z, u=z, r=z, w1=z, wa=z, ico_learned=z.astype(int),
                gated=z.astype(bool), learn=np.ones(t, bool))
    return recs


def test_phase_ends_start_pose_and_warmup_heading():
    cfg = load_config("exp4")
    st = static_from_config(cfg)
    assert st.phase_timeout == 500 and st.motor_hold_steps == 11
    recs = _records([
        (0, 0, 0, 501, 90.0, 0.0),    # test trial 0: phase 0 runs out (501 steps > 500)
        (1, 0, 1, 40, 90.0, 0.2),     # trial 1: phase 0 switches after 40 steps, warm-up holds u = 0.2
        (1, 1, 1, 30, 112.0, 0.01),   # ... phase 1 ends by the IR failure after 30 steps
    ])
    rows, tests, _ = trace_phases.summarise(cfg, st, recs)
    by = {(r["trial"], r["phase"]): r for r in rows}
    assert by[(0, 0)]["end"] == "timeout" and by[(0, 0)]["steps"] == 501
    assert by[(1, 0)]["end"] == "switched" and by[(1, 1)]["end"] == "failure"
    assert abs(by[(1, 1)]["psi0"] - 112.0) < 1e-9 and abs(by[(1, 0)]["psi0"] - 90.0) < 1e-9
    # the heading after the 11 held steps: 90 + 11 deg; the held command of the phase's first step
    assert abs(by[(1, 0)]["psi_hold"] - 101.0) < 1e-9 and by[(1, 0)]["u_held"] == 0.2
    assert by[(1, 0)]["x0"] == 26.0 and by[(1, 0)]["y0"] == recs["y"][501] and by[(1, 1)]["y0"] == recs["y"][541]
    assert [t["trial"] for t in tests] == [0] and tests[0]["reached"] == 0


def test_lanes_option_rejects_bad_lists(tmp_path, capsys):
    assert trace_phases.main(["exp4", "--lanes", "a,b", "--out", str(tmp_path / "o")]) == 2
    assert "--lanes" in capsys.readouterr().err


def test_calibrate_lag_bounds(capsys):
    assert calibrate_mjx.main(["--config", "exp4", "--lag", "5000"]) == 2
    assert "--lag" in capsys.readouterr().err
