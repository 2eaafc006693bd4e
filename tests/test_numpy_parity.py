"""The NumPy baseline (lmnav.baseline_numpy) against the JAX control step (lmnav.loop.make_step).

Both run free from the same state with the same random draws (the NumPy agent replays the JAX
key as the kernel splits it), and every step must agree: V, a, u, eps, ico, delta, m, r, the
pose, the flags (failure, learn, ICO learned), the pending increments and the weights, within
1e-5 (absolute, plus 1e-5 relative for the accumulated pending sums). The one decision taken at a
rounding tie is the CACLA gate delta' = r + V_t - V_{t-1} > 0 when V barely moves (|delta'| of
one ulp, seen in Exp. 3): there the oracle adopts the kernel's actor increments and counts a tie.
Short phase timeouts and start poses near the first subgoal / a box make trials end (batch
updates, the centre quirk, re-seeding) within the window; random initial weights make V and a
non-trivial from step 1.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lmnav import loop
from lmnav.baseline_numpy import NumpyAgent
from lmnav.config import load_config
from lmnav.params import params_from_config, static_from_config

TOL = 1e-5
SCALARS = ("v", "a", "u", "eps", "ico", "delta", "m", "r")
FLAGS = ("failure", "learn", "ico_learned")
GATE_TIE = 1e-6


def _setup(name, overrides, seed=0, w_scale=0.3, epoch=None):
    cfg = load_config(name, overrides)
    st, p = static_from_config(cfg), params_from_config(cfg)
    body = loop.make_body(st)
    s = loop.init_state(st, body, jax.random.PRNGKey(seed), p)
    w = w_scale * jax.random.normal(jax.random.PRNGKey(1000 + seed), s.agent.w.shape, jnp.float32)
    # sequential replay: the shadow weights start as a copy of the weights (as after a trial start)
    s = s.replace(agent=s.agent.replace(w=w, pend=w if st.sequential_replay else s.agent.pend))
    if epoch is not None:
        s = s.replace(task=s.task.replace(epoch=jnp.int32(epoch)))
    return st, p, body, s


def _run_parity(st, p, body, s, n_steps, pend_atol=TOL):
    step = jax.jit(loop.make_step(st, body))
    ag = NumpyAgent.from_jax_state(st, p, s)
    diff = {k: 0.0 for k in SCALARS + ("pose", "pend", "w", "w1")}
    counts = dict(gate_ties=0, trial_starts=0, batch_updates=0, learned=0, ico_active=0, rewarded=0, punished=0,
                  failures=0)  # batch_updates: steps that changed the weights
    for i in range(n_steps):
        starting = ag.needs_trial_start()
        assert starting == bool(s.task.reset_pending & ~loop.is_done(st, s)), i
        w_before = ag.w.copy()
        s, m = step(s, p)
        mn = ag.step_jax_rng()
        counts["batch_updates"] += int(not np.array_equal(w_before, ag.w))
        mj, pend, w, w1, phi_expl = jax.device_get(
            (m, s.agent.pend, s.agent.w, s.agent.ico.w1, s.agent.expl.phi))
        # the trial-start and phase re-seeds of Phi consume the same draws (jax_draws)
        assert abs(float(phi_expl) - float(ag.phi_expl)) <= TOL, (i, "phi_expl")
        for k in SCALARS:
            d = abs(float(mj[k]) - float(mn[k]))
            diff[k] = max(diff[k], d)
            assert d <= TOL, (i, k, float(mj[k]), float(mn[k]))
        for k in FLAGS:
            assert bool(mj[k]) == bool(mn[k]), (i, k)
        if abs(float(mn["delta_p"])) < GATE_TIE and not np.allclose(pend[1], ag.pend[1], rtol=TOL, atol=TOL):
            # the CACLA gate delta' > 0 at a rounding tie (|delta'| ~ 1 ulp of V): either side is
            # right; take the kernel's choice and go on
            counts["gate_ties"] += 1
            ag.pend[1] = pend[1]
        dpose = float(np.max(np.abs(mj["pose"] - mn["pose"])))
        dpend = np.abs(pend - ag.pend)
        dw = np.abs(w - ag.w)
        diff["pose"] = max(diff["pose"], dpose)
        diff["pend"] = max(diff["pend"], float(dpend.max()))
        diff["w"] = max(diff["w"], float(dw.max()))
        diff["w1"] = max(diff["w1"], abs(float(w1) - float(ag.ico_w1)))
        assert dpose <= TOL, (i, "pose")
        assert np.all(dpend <= pend_atol + TOL * np.abs(pend)), (i, "pend", float(dpend.max()))
        assert np.all(dw <= TOL + TOL * np.abs(w)), (i, "w", float(dw.max()))
        assert diff["w1"] <= TOL, (i, "w1")
        counts["trial_starts"] += int(starting)
        counts["learned"] += int(bool(mj["learn"]))
        counts["ico_active"] += int(float(mj["ico"]) != 0.0)
        counts["rewarded"] += int(float(mj["r"]) > 0)
        counts["punished"] += int(float(mj["r"]) < 0)
        counts["failures"] += int(bool(mj["failure"]))
    # the bookkeeping of the trials that ended
    assert int(s.task.epoch) == ag.epoch and int(s.task.sd) == ag.sd
    assert np.array_equal(np.asarray(s.key), np.asarray(ag.key))
    np.testing.assert_allclose(np.asarray(s.agent.centre0), ag.centre0, atol=TOL)
    np.testing.assert_array_equal(np.asarray(s.task.explore_on), ag.explore_on)
    hi = np.asarray(s.hist.steps)
    for h in ag.history:
        assert hi[h["epoch"] - st.first_epoch] == h["steps"]
        assert np.asarray(s.hist.reached)[h["epoch"] - st.first_epoch] == h["reached"]
    return diff, counts


def _report(name, diff, counts):
    print(f"\n{name}: max |JAX - NumPy| " + " ".join(f"{k}={v:.1e}" for k, v in diff.items()) + f"  events {counts}")


EXP1 = ["reward.phase_timeout=300", "robot.start=[-2, -14.5, 90]"]


@pytest.mark.parametrize("update,steps", [("config", 1000), ("frozen_sum", 700), ("sequential", 700)])
def test_exp1_parity(update, steps):
    # start 3.5 m south of S1 (reward and ICO in the first trial), trials end at 300 phase steps;
    # the config's own update mode (online), and both batch modes (update at each trial start)
    ov = EXP1 if update == "config" else EXP1 + ["reward.phase_timeout=150", "learning.update=batch",
                                                  f"learning.replay={update}"]
    st, p, body, s = _setup("exp1", ov, epoch=0)
    diff, counts = _run_parity(st, p, body, s, steps)
    _report(f"exp1 ({update})", diff, counts)
    assert counts["trial_starts"] >= 2 and counts["rewarded"] > 0 and counts["ico_active"] > 0
    if st.online:
        # every learning step changes the weights, unless its increment is below one ulp of them
        # (a |delta| of 1e-7 against weights ~0.3 happens once in this window)
        assert counts["learned"] - 3 <= counts["batch_updates"] <= counts["learned"] and counts["learned"] > 500
    else:  # weights change at the trial starts only (the first also moves unit 0's centre)
        assert counts["batch_updates"] == counts["trial_starts"]


@pytest.mark.parametrize("lag", ["config", "0"])
def test_exp2_parity_boxes_and_punishment(lag):
    # start 2.5 m south of the long box: ray punishment, ray failure, teleports (each restarting the
    # speed lag from rest; "0": the instant drive)
    ov = ["reward.phase_timeout=250", "robot.start=[27, -9.5, 90]"] + ([] if lag == "config" else [f"robot.speed_lag={lag}"])
    st, p, body, s = _setup("exp2", ov, seed=1, epoch=1)
    assert st.speed_lag == (lag == "config")
    diff, counts = _run_parity(st, p, body, s, 400)
    _report("exp2", diff, counts)
    assert counts["punished"] > 0 and counts["failures"] >= 2 and counts["batch_updates"] >= 1


def test_exp3_parity_amos_previous_reward_blackout():
    # AMOS: 0.65 m from S1 (ICO range at once, reward soon), blackout 40 steps, skip_first_trial
    st, p, body, s = _setup("exp3", ["reward.phase_timeout=150", "robot.start=[5.3, -4.3, 100]"], seed=2)
    diff, counts = _run_parity(st, p, body, s, 600)
    _report("exp3", diff, counts)
    # the first trial end discards its samples (skip_first_trial), the later ones apply them
    assert counts["trial_starts"] >= 2 and counts["batch_updates"] == counts["trial_starts"] - 1
    assert counts["ico_active"] > 0 and counts["rewarded"] > 0 and counts["punished"] > 0


def test_geometry_and_features_match():
    """Ray casting, collisions and sliding (rotated boxes) and dense features against lmnav.envs /
    lmnav.rbf."""
    from lmnav import baseline_numpy as bn
    from lmnav import rbf
    from lmnav.envs import geometry

    st, p, body, s = _setup("exp3", [])
    boxes = bn._obstacle_arrays(st.obstacles)
    lay = st.rays

    @jax.jit
    def ref(x, y, psi, xin, c0):
        o, d = geometry.ray_world((x, y, psi), lay.offsets, lay.angles)
        hits = geometry.cast_rays(st.obstacles, o, d, jnp.asarray(lay.ranges, jnp.float32))
        idx, phi = rbf.window_features(st.grid, xin, c0)
        coll = geometry.collides(st.obstacles, x, y, st.body_radius)
        slid = geometry.slide(st.obstacles, x, y, x + 0.05 * jnp.cos(psi), y + 0.05 * jnp.sin(psi), st.body_radius)
        wx, wy, touch = geometry.inward_normal(st.obstacles, x, y, st.body_radius)
        return o, d, hits, coll, jnp.stack(slid), idx, phi, jnp.stack([wx, wy]), touch

    rng = np.random.default_rng(0)
    centres = [np.asarray(c, np.float32) for c in st.grid.centres]
    for _ in range(40):
        x, y, psi = np.float32(rng.uniform(-0.5, 7.5)), np.float32(rng.uniform(-7, 1)), np.float32(rng.uniform(-4, 4))
        xin = rng.uniform([0, 0, -np.pi, 0], [1.5, 1.5, np.pi, 5]).astype(np.float32)
        c0 = rng.uniform(0, 1, 4).astype(np.float32)
        o, d, hits, coll, slid, idx, phi, normal, touch = jax.device_get(ref(x, y, psi, xin, c0))
        wx, wy, t = bn.inward_normal(boxes, x, y, st.body_radius)
        assert t == bool(touch) and (bool(coll) or not t)  # a centre inside a box has no normal
        np.testing.assert_allclose([wx, wy], normal, atol=1e-6)
        np.testing.assert_allclose(bn.cast_rays(boxes, o, d, np.asarray(lay.ranges, np.float32)), hits, atol=1e-5)
        assert bn.collides(boxes, x, y, st.body_radius) == bool(coll)
        x1, y1 = np.float32(x + 0.05 * np.cos(psi)), np.float32(y + 0.05 * np.sin(psi))
        np.testing.assert_allclose(bn.slide(boxes, x, y, x1, y1, st.body_radius), slid, atol=1e-5)
        dense = np.zeros(st.grid.size, np.float32)
        np.add.at(dense, idx, phi)
        got = bn.rbf_features(centres, st.grid.sigmas, st.grid.threshold, xin, c0)
        np.testing.assert_allclose(got, dense, atol=1e-6)


def test_exp3_parity_wall_contact_turn():
    # AMOS started 0.45 m from the west wall heading 110 deg: it touches the wall and the contact
    # turn (robot.contact_turn_rate) turns it to face the wall, where the rays end the trial
    st, p, body, s = _setup("exp3", ["reward.phase_timeout=400", "robot.start=[-0.05, -5.0, 120]"], seed=3)
    assert st.contact_turn
    diff, counts = _run_parity(st, p, body, s, 500)
    _report("exp3 wall", diff, counts)
    assert counts["failures"] >= 1 and counts["punished"] > 0


@pytest.mark.parametrize("turn_lag", ["config", "0", "contact0"])
def test_exp4_parity_new_keys(turn_lag):
    # Exp. 4: start 2 m west of S1 heading towards the NE tip of box b0 (ICO range and reflex,
    # the -2 punishment, a ray failure), then the reset pose (26, -15) and phase timeouts (S1's
    # ICO range, lock within L and release), 0.1 * d~ inputs, the unclipped actor
    # sample, the extra exploration evaluation in each reset step, Vmax/Vmin from +-0.01, the yaw
    # lag ("0": the instant yaw), the collision disc behind the centre and the rays' ODE rule inside
    # an obstacle ("contact0": a centred disc, rays inside hit at 0)
    off = {"config": [], "0": ["robot.turn_lag=0"], "contact0": ["robot.contact_depth=0", "sensors.ray_inside=zero"]}
    ov = ["reward.phase_timeout=120", "robot.start=[21, -4.5, 200]"] + off[turn_lag]
    st, p, body, s = _setup("exp4", ov, seed=4, w_scale=0.3, epoch=1)
    assert st.reset_step_evaluations == 2 and st.sample_unclipped and st.reset_pose != st.start
    assert st.turn_lag == (turn_lag != "0")
    assert (st.contact_depth, st.ray_inside) == ((0.0, "zero") if turn_lag == "contact0" else (0.05, "exit"))
    # pending sums: 60 steps of -2 punishment add |delta phi| terms of ~2 that partly cancel; the
    # window and the dense sums round differently by ~1e-5 of those magnitudes (max |pend| ~7)
    diff, counts = _run_parity(st, p, body, s, 500, pend_atol=1e-4)
    _report("exp4", diff, counts)
    assert counts["trial_starts"] >= 2 and counts["batch_updates"] >= 2 and counts["ico_active"] > 0
    assert counts["punished"] > 0 and counts["failures"] >= 2
