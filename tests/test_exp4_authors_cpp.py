"""docs/exp4_authors_cpp.py reads the rebuilt C++ runs' output files (no simulation)."""

import numpy as np
from conftest import docs_script


def _mod():
    return docs_script("exp4_authors_cpp")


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


def test_yaw_fit_recovers_a_known_lag(tmp_path):
    """A synthetic step log whose heading follows u through a first-order lag (tau 0.03 s, k 4.0):
    the fit finds tau and k, and the instant model fits worse."""
    m = _mod()
    assert np.allclose(m.lag_impulse(0.0), np.eye(m.NK)[0]) and abs(m.lag_impulse(0.03).sum() - 1) < 1e-3
    rng = np.random.default_rng(0)
    d = tmp_path / "seed1"
    d.mkdir()
    lines = ["E,stepnumber,u_clipped,robot_heading"]
    tau, k, dt, fine = 0.03, 4.0, m.DT, 400
    for e in range(3):
        u = np.repeat(rng.uniform(-0.2, 0.2, 30), 10)  # held 10 steps, then a jump
        om, psi = 0.0, 0.5
        for t, ut in enumerate(u):
            lines.append(f"{e},{t},{ut:.9f},{np.angle(np.exp(1j * psi)):.9f}")
            for _ in range(fine):  # exact enough: 0.1 ms substeps
                om += (-k * ut - om) * (dt / fine) / tau
                psi += om * dt / fine
    lines.append("3,0,0.1,")  # a truncated last line (a stopped run) is skipped
    (d / "steplog.csv").write_text("\n".join(lines) + "\n")
    trials = m.read_steplog(d / "steplog.csv")
    assert len(trials) == 3 and len(trials[0]["u"]) == 300
    y, X = m.yaw_design(trials)
    f = m.yaw_fits(y, X)
    t_fit, k_fit, rms = f["lag"]
    assert abs(t_fit - tau) <= 0.0015 and abs(-k_fit - k) < 0.02 * k and rms < 0.2 * f["instant"][1]
    jr, n = m.jump_response(trials)
    assert n > 40 and abs(jr[-1]) < 0.01 * k and -1.01 * k < jr[5] < -0.97 * k and jr[0] > -0.6 * k  # slow at first, then k


def test_first_test_past_reads_the_programs_goal_lines(tmp_path):
    m = _mod()
    goals = [0] + [1] * 9 + [1] + [2] * 9 + [3] + [4] * 9 + [5]  # tests 10: 1, 20: 3, 30: 5
    assert m.first_test_past(goals, 2) == 20 and m.first_test_past(goals, 5) == 30 and m.first_test_past(goals, 6) is None
    assert m.first_test_past([0, 4, 4], 2) is None  # trial 1 is no test
    d = tmp_path / "seed3"
    d.mkdir()
    (d / "stdout.log").write_text("test trial :)\nepoch_number1 - \n" + "".join(f"1-\ncurrent goal = {g}\n" for g in goals))
    assert m.cpp_tests(tmp_path) == {3: goals}
    lm = tmp_path / "tests.csv"
    lm.write_text("seed,condition,trial,reached,steps\n0,with_ico,0,0,501\n0,with_ico,10,2,900\n1,with_ico,0,0,501\n1,with_ico,10,1,700\n")
    out = tmp_path / "t.txt"
    assert m.main(["tests", str(tmp_path), "--lmnav", str(lm), "--out", str(out)]) == 0
    txt = out.read_text()
    assert "rebuilt: first test past S2: 1 of 1 seeds; mean 20.0" in txt
    assert "tests.csv: first test past S2: 1 of 2 seeds; mean 10.0" in txt


def test_start_lag_fit_recovers_a_known_lag():
    """Trial starts whose path follows a first-order drive lag (tau 0.2 s, 1.1 m/s): the fit finds tau."""
    m = _mod()
    t = np.arange(80) * m.DT
    xy = []
    for k in range(5):
        s = 1.1 * (t - 0.2 * (1 - np.exp(-t / 0.2)))
        xy.append((27.0 + 0 * s, -15.0 + s))  # driving north
    xy.append((np.zeros(30), np.zeros(30)))  # a short trial is left out
    path, v = m.start_paths(xy)
    assert abs(v - 1.1) < 1e-5 and path.shape == (80,)  # 1.1 (1 - e^-16) at the last steps
    assert abs(m.fit_start_lag(path, v) - 0.2) <= 0.001
    assert np.allclose(m.lag_path(0.0, 1.0, 3), [0, m.DT, 2 * m.DT])
