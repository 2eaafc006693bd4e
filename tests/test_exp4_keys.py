"""The config keys added for Exp. 4 (issue 22), each against hand-computed cases, and the
consistency checks of lmnav.config.validate.

Keys: robot.reset, robot.sim_step (dt check), inputs[i].scale, reward.punishment,
exploration.vmax_init / vmin_init, exploration.reset_step_evaluations, learning.sample_clip,
ico.lock_release = index_or_out. Their defaults leave Exp. 1-3 bitwise unchanged
(tests/test_pinned_lanes.py); the NumPy mirror is checked in tests/test_numpy_parity.py.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lmnav import loop, task
from lmnav.config import ConfigError, config_from_dict, config_to_dict, load_config
from lmnav.learner import exploration, ico
from lmnav.params import params_from_config, static_from_config


def _err(name, **edits) -> str:
    d = config_to_dict(load_config(name))
    for path, v in edits.items():
        node = d
        keys = path.split("__")
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        node[keys[-1]] = v
    with pytest.raises(ConfigError) as e:
        config_from_dict(d)
    return str(e.value)


def _setup(name="exp4", over=()):
    cfg = load_config(name, list(over))
    st, p = static_from_config(cfg), params_from_config(cfg)
    body = loop.make_body(st)
    return cfg, st, p, body, loop._Kernel(st, body), loop.init_state(st, body, jax.random.PRNGKey(0), p)


# --------------------------------------------------------------------------------------------
# the config itself
# --------------------------------------------------------------------------------------------


def test_exp4_config_loads_round_trips_and_has_the_spec_numbers():
    cfg = load_config("exp4")
    assert config_from_dict(config_to_dict(cfg)) == cfg
    st = static_from_config(cfg)
    assert st.grid.size == 5 * 5 * 5 * 12 == 1500 and st.n_phases == 11 and len(st.lm_xy) == 14
    assert st.dt == 0.04 and st.control_interval == 4
    assert st.start == (27.0, -15.0, 90.0) and st.reset_pose == (26.0, -15.0, 90.0)
    # Delta z 3.2 (r 0.5 spheres at 3.5 m) and 3.7 (goal at 4.0 m) above the 0.3 m body centre
    assert st.lm_dz[:10] == (3.2,) * 10 and st.lm_dz[10] == pytest.approx(3.7)
    np.testing.assert_allclose(st.grid.centres[0], [0.13, 0.39, 0.65, 0.91, 1.17])
    assert st.grid.sigmas[0] == pytest.approx(0.13) and st.grid.sigmas[3] == pytest.approx(11 / 24)
    assert st.input_scale == (0.1, 0.1, 1.0, 1.0)


def test_defaults_of_the_new_keys_in_exp1_to_3():
    for name in ("exp1", "exp2", "exp3"):
        cfg = load_config(name)
        st, p = static_from_config(cfg), params_from_config(cfg)
        assert st.reset_pose == st.start and st.input_scale == (1.0,) * len(cfg.inputs)
        assert not st.sample_unclipped and st.reset_step_evaluations == 1
        assert float(p.env.punishment) == 1.0 and float(p.exploration.vmax_init) == np.float32(0.001)
        assert float(p.exploration.vmin_init) == np.float32(-0.001) and math.isinf(float(p.learning.sample_clip))


# --------------------------------------------------------------------------------------------
# validation: configs that cannot be right
# --------------------------------------------------------------------------------------------


def test_dt_must_match_control_interval_times_sim_step():
    assert _err("exp4", robot__dt=0.02).startswith(
        "robot.dt: 0.02 s is not robot.control_interval (4) x robot.sim_step (0.01 s) = 0.04 s")
    assert _err("exp2", robot__control_interval=1).startswith("robot.dt: 0.02 s is not robot.control_interval (1)")
    # a different physics step is consistent again
    cfg = load_config("exp4", ["robot.sim_step=0.02", "robot.control_interval=2"])
    assert cfg.robot.dt == 0.04


def test_reset_pose_is_checked_like_the_start():
    assert _err("exp4", robot__reset=[-50, -4, 0]).startswith(
        "robot.reset: (-50.0, -4.0) is inside or touching arena.boxes[5]")
    assert "robot.reset" in _err("exp4", robot__reset=[40, 0, 0]) and "not inside the arena" in _err(
        "exp4", robot__reset=[40, 0, 0])


def test_other_impossible_combinations():
    assert _err("exp4", reward__phase_timeout=71).startswith("reward.phase_timeout: 71 steps cannot hold the 71")
    assert _err("exp4", exploration__vmax_init=-0.02).startswith("exploration.vmax_init: must be > exploration.vmin_init")
    assert _err("exp4", ico__lock_range=0.07).startswith("ico.lock_range: 0.07 must be < ico.predictive_range")
    assert _err("exp4", ico__reflex_range=0.08).startswith("ico.reflex_range: 0.08 must be <= ico.predictive_range")
    assert _err("exp4", inputs__3__range=[0, 9]).startswith("inputs[3].range: the subgoal input takes the values 0..10")
    assert _err("exp4", inputs__0__scale=0).startswith("inputs[0].scale: must not be 0")
    assert _err("exp4", ico__lock_release="never").startswith("ico.lock_release: must be one of")
    assert _err("exp4", exploration__reset_step_evaluations=3).startswith(
        "exploration.reset_step_evaluations: must be <= 2")
    assert _err("exp4", learning__sample_clip=0).startswith("learning.sample_clip: must be > 0")


# --------------------------------------------------------------------------------------------
# the keys, hand-computed
# --------------------------------------------------------------------------------------------


def test_reward_punishment_size():
    cfg, st, p, *_ = _setup()
    d = jnp.full((11,), 1.0, jnp.float32)
    z = jnp.zeros((), jnp.int32)
    out = task.reward_step(st, p.env, d, jnp.asarray([0.51, 0.0]), z, z, jnp.asarray(False), jnp.asarray(False))
    assert float(out.r) == -2.0 and bool(out.punish) and not bool(out.inside)
    out = task.reward_step(st, p.env, d, jnp.asarray([0.49, 0.3]), z, z, jnp.asarray(False), jnp.asarray(False))
    assert float(out.r) == 0.0
    p3 = params_from_config(load_config("exp4", ["reward.punishment=0.5"]))
    out = task.reward_step(st, p3.env, d, jnp.asarray([0.0, 0.7]), z, z, jnp.asarray(False), jnp.asarray(False))
    assert float(out.r) == -0.5


def test_input_scale_multiplies_the_signal():
    cfg, st, p, body, k, s = _setup()
    from lmnav.envs.sensors import Observation

    n = 14
    obs = Observation(theta=jnp.arange(n, dtype=jnp.float32) / 10, theta_raw=jnp.zeros(n), d=jnp.ones(n),
                      d_f=jnp.arange(n, dtype=jnp.float32) + 0.5, rays=jnp.zeros(2))
    x = np.asarray(loop.build_input(st, obs, jnp.int32(7)))
    # 0.1 * d~(T1 = 11), 0.1 * d~(T2 = 12), theta~(T3 = 13), SD
    np.testing.assert_allclose(x, [1.15, 1.25, 1.3, 7.0], rtol=1e-6)


def test_initial_extrema_and_first_amplitude():
    cfg, st, p, body, k, s = _setup()
    np.testing.assert_array_equal(np.asarray(s.agent.expl.vmax), np.full(11, 0.01, np.float32))
    np.testing.assert_array_equal(np.asarray(s.agent.expl.vmin), np.full(11, -0.01, np.float32))
    # V_{t-1}/100 = 0.002: V1 = 0.01 / 2, V0 = -0.01 / 2, m = (0.005 - 0.002) / 0.01 = 0.3
    eps, phi, vmx, vmn, m = exploration.step(jnp.float32(0.5), jnp.float32(1.0), jnp.float32(0.002),
                                             s.agent.expl.vmax[0], s.agent.expl.vmin[0], p.exploration, form="eq7", update_before=True)
    assert float(m) == pytest.approx(0.3, rel=1e-6)
    assert float(phi) == pytest.approx(0.008 * 1.0 + 0.992 * 0.5, rel=1e-6)
    assert float(eps) == pytest.approx(0.15 * 0.3 * float(phi), rel=1e-6)


def _ico_run(lock_release, steps):
    """Feed (distances of two targets, bearings) through ico.step; returns the output per step."""
    cfg = load_config("exp4")
    p = params_from_config(cfg)
    s = ico.init()
    outs = []
    on = jnp.ones((2,), bool)
    for d in steps:
        th = jnp.asarray([0.1, -0.1], jnp.float32)
        o, _, s = ico.step(s, jnp.asarray(d, jnp.float32), th, th, jnp.int32(0), on, jnp.asarray(False),
                           jnp.asarray(True), p.ico, sign=1.0, lock_release=lock_release, old_input="previous_input",
                           learn_in_test=True, rule="abs")
        outs.append(bool(s.locked))
    return outs


def test_ico_lock_release_index_or_out():
    # target 0 within L (0.004) locks; then it stays nearest within P (0.07) -> locked; then nothing
    # within P: index_or_out releases, index_change keeps the lock; out_of_range releases
    far, near0, in0 = [1.0, 1.0], [0.003, 1.0], [0.05, 1.0]
    seq = [in0, near0, in0, far, in0]
    assert _ico_run("index_or_out", seq) == [False, True, True, False, False]
    assert _ico_run("index_change", seq) == [False, True, True, True, True]
    assert _ico_run("out_of_range", seq) == [False, True, True, False, False]
    # a switch to target 1 while both are within P: index_or_out and index_change release,
    # out_of_range keeps the lock
    seq = [in0, near0, [0.05, 0.06], [0.06, 0.05], [0.06, 0.05]]
    assert _ico_run("index_or_out", seq) == [False, True, True, False, False]
    assert _ico_run("index_change", seq) == [False, True, True, False, False]
    assert _ico_run("out_of_range", seq) == [False, True, True, True, True]


def test_reset_pose_after_a_failure():
    cfg, st, p, body, k, s = _setup()
    r = body.reset(s.body)
    assert (float(r.x), float(r.y)) == (26.0, -15.0) and float(r.psi) == np.float32(math.radians(90))
    assert (float(s.body.x), float(s.body.y)) == (27.0, -15.0)  # trial #0 starts at robot.start
    # a phase timeout of the first trial teleports to the reset pose
    cfg, st, p, body, k, s = _setup(over=["reward.phase_timeout=80"])
    step = jax.jit(loop.make_step(st, body))
    for _ in range(81):
        s, m = step(s, p)
    assert bool(m["failure"]) and bool(s.task.reset_pending)
    assert (float(s.body.x), float(s.body.y)) == (26.0, -15.0)
    # the default (no robot.reset) teleports to the start
    cfg, st, p, body, k, s = _setup(over=["reward.phase_timeout=80", "robot.reset=null"])
    assert st.reset_pose == st.start
    step = jax.jit(loop.make_step(st, body))
    for _ in range(81):
        s, m = step(s, p)
    assert (float(s.body.x), float(s.body.y)) == (27.0, -15.0)


def test_sample_clip_uses_the_unclipped_output():
    # test trial E = 0: u = a. Actor weights 1.6 everywhere: a = 1.6 * sum(phi) > 1, so the final
    # clip gives u = 1. Default sample: e = u - a = 1 - a; sample_clip 1: e = clip(a - a) = 0
    for over, expect_zero in (([], True), (["learning.sample_clip=null"], False)):
        cfg, st, p, body, k, s = _setup(over=over)
        s = s.replace(agent=s.agent.replace(w=s.agent.w.at[1].set(1.6)))
        s2, m = jax.jit(k.control)(s, p)
        a = float(m["a"])
        assert a > 1.0 and float(m["u"]) == 1.0
        assert float(s2.agent.e_prev) == (0.0 if expect_zero else pytest.approx(1.0 - a, abs=1e-6))
    # an explore-only step (E even) with eps: u_raw = eps, e = clip(eps - a, +-1)
    cfg, st, p, body, k, s = _setup(over=["learning.sample_clip=0.5"])
    s = s.replace(agent=s.agent.replace(w=s.agent.w.at[1].set(0.3)), task=s.task.replace(epoch=jnp.int32(2)))
    s2, m = jax.jit(k.control)(s, p)
    assert float(s2.agent.e_prev) == pytest.approx(float(np.clip(float(m["u"]) - float(m["a"]), -0.5, 0.5)), abs=1e-6)
    assert float(s2.agent.e_prev) == -0.5 or abs(float(m["u"]) - float(m["a"])) < 0.5


def test_reset_step_evaluates_exploration_twice():
    # trial start: Phi <- s0 g1 (k_seed), then the extra evaluation Phi <- 0.008 g2 + 0.992 Phi
    # (k_extra, the next split), with phase 0's extrema updated by the kept V_{t-1}/100
    for n_eval in (1, 2):
        cfg, st, p, body, k, s = _setup(over=[f"exploration.reset_step_evaluations={n_eval}"])
        s = s.replace(agent=s.agent.replace(v_prev=jnp.float32(3.0)),
                      task=s.task.replace(reset_pending=jnp.asarray(True), epoch=jnp.int32(3)))
        s1 = jax.jit(k.trial_start)(s, p)
        key, k_seed = jax.random.split(s.key)
        f, gauss = np.float32, jax.jit(exploration.gaussian12)  # jitted: the sum's order as in the kernel
        phi = f(0.4) * f(gauss(k_seed))
        if n_eval == 2:  # in float32 as the kernel: 1 - 0.992f = 0.00800002
            key, k_extra = jax.random.split(key)
            phi = (f(1) - f(0.992)) * f(gauss(k_extra)) + f(0.992) * phi
            assert float(s1.agent.expl.vmax[0]) == pytest.approx(0.03)  # 3.0 / 100 > 0.01
        else:
            assert float(s1.agent.expl.vmax[0]) == np.float32(0.01)
        assert float(s1.agent.expl.phi) == pytest.approx(phi, rel=1e-6, abs=1e-7)
        assert np.array_equal(np.asarray(s1.key), np.asarray(key))
