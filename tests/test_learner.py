"""Hand-computed cases for each learning unit (spec §1.6, §1.7)."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lmnav.config import load_config
from lmnav.learner import actor, critic, exploration, ico, policy
from lmnav.params import params_from_config

INF = float("inf")


def test_td_error_and_critic_increment():
    d = critic.td_error(1.0, 2.0, 0.5, 0.9)
    assert float(d) == pytest.approx(1.0 + 0.9 * 2.0 - 0.5)
    phi = jnp.array([0.0, 0.25, 0.75])
    np.testing.assert_allclose(critic.increment(d, phi, True), np.asarray(d) * np.array([0, 0.25, 0.75]), rtol=1e-6)
    np.testing.assert_allclose(critic.increment(d, phi, False), 0.0)


def test_cacla_gate_uses_no_gamma():
    # delta' = r + V_t - V_{t-1} : 0 + 1.0 - 1.0 = 0 -> not > 0 -> no update, although gamma*V - V < 0
    dp = actor.cacla_value(0.0, 1.0, 1.0)
    inc, gate = actor.increment(dp, 0.3, jnp.array([0.5, 0.5]), True)
    assert not bool(gate) and np.all(np.asarray(inc) == 0)
    inc, gate = actor.increment(actor.cacla_value(0.0, 1.1, 1.0), 0.3, jnp.array([0.5, 0.25]), True)
    assert bool(gate)
    np.testing.assert_allclose(inc, [0.15, 0.075], rtol=1e-6)
    inc, gate = actor.increment(1.0, 0.3, jnp.array([0.5, 0.25]), False)
    assert not bool(gate)


def test_sgd_transformation_applies_lr_times_increment_and_lr_is_traced():
    tx = actor.make_optimizer("sgd")
    w = jnp.zeros(3)
    st = actor.init_opt_state(tx, w, 0.05)
    w2, _ = actor.apply_increment(tx, w, st, jnp.array([1.0, -2.0, 0.0]))
    np.testing.assert_allclose(w2, [0.05, -0.1, 0.0], rtol=1e-6)

    def f(lr):
        s = actor.init_opt_state(tx, w, lr)
        return actor.apply_increment(tx, w, s, jnp.ones(3))[0]

    out = jax.vmap(f)(jnp.array([0.1, 0.2]))
    np.testing.assert_allclose(out, [[0.1] * 3, [0.2] * 3], rtol=1e-6)
    # any optax transformation can stand in
    tx2 = actor.make_optimizer("adam")
    s2 = actor.init_opt_state(tx2, w, 0.01)
    w3, _ = actor.apply_increment(tx2, w, s2, jnp.array([1.0, -1.0, 0.0]))
    assert float(w3[0]) > 0 > float(w3[1])


def _group(name, values):
    """A unit's params: these hand values over Exp. 1's (so a new traced field gets its default)."""
    g = getattr(params_from_config(load_config("exp1")), name)
    return g.replace(**{k: jnp.float32(v) for k, v in values.items()})


def _ep(**kw):
    base = dict(zeta=0.5, gain=0.996, gain_min=-1.0, v1_scale=1.0, v0_scale=0.0, clip=0.4)
    base.update(kw)
    return _group("exploration", base)


def test_exploration_amplitude_eq7_exp1():
    # V1 = Vmax = 0.5, V0 = 0 : m = (0.5 - 0.2) / 0.5 = 0.6
    assert float(exploration.amplitude(0.2, 0.5, -0.1, 1.0, 0.0)) == pytest.approx(0.6)
    assert float(exploration.amplitude(-1.0, 0.5, -0.1, 1.0, 0.0)) == 1.0  # clipped
    p = _ep()
    eps, phi, vmx, vmn, m = exploration.step(0.1, 2.0, 0.2, 0.5, -0.001, p, form="eq7", update_before=True)
    assert float(phi) == pytest.approx(0.004 * 2.0 + 0.996 * 0.1)
    assert float(m) == pytest.approx(0.6)
    assert float(eps) == pytest.approx(0.5 * 0.6 * float(phi), rel=1e-5)
    # update before use: a new maximum raises V1 first -> m = 0
    eps, phi, vmx, vmn, m = exploration.step(0.1, 2.0, 0.9, 0.5, -0.001, p, form="eq7", update_before=True)
    assert float(vmx) == pytest.approx(0.9) and float(m) == 0.0


def test_exploration_eq10_state_dependent_gain_and_clip():
    p = _ep(zeta=23.0, gain=0.98, gain_min=0.95, v1_scale=0.8, v0_scale=0.8)
    # Vmax 1, Vmin -1 -> V1 0.8, V0 -0.8 ; v = 0 -> m = 0.5 ; k = clip(0.49, 0.95, 1) = 0.95
    eps, phi, vmx, vmn, m = exploration.step(0.0, 1.0, 0.0, 1.0, -1.0, p, form="eq10", update_before=False)
    assert float(m) == pytest.approx(0.5)
    assert float(phi) == pytest.approx(0.05)
    assert float(eps) == pytest.approx(min(23 * 0.25 * 0.05, 0.4))
    eps, *_ = exploration.step(1.0, 1.0, 0.0, 1.0, -1.0, p, form="eq10", update_before=False)
    assert float(eps) == pytest.approx(0.4)  # 23 * 0.25 * 1.0 clipped


def test_gaussian12_moments():
    g = exploration.gaussian12(jax.random.PRNGKey(0), (20000,))
    assert abs(float(g.mean())) < 0.03 and abs(float(g.std()) - 1.0) < 0.03
    assert float(jnp.abs(g).max()) <= 6.0


def _ip(**kw):
    base = dict(enabled=1.0, mu=0.4, predictive_range=0.06, reflex_range=0.023, lock_range=0.008, theta_min=0.05, w0=1.0,
                clip=0.4)
    base.update(kw)
    return _group("ico", base)


def _ico(s, d, th, thp, sd=0, on=(True, True, True), test=False, **kw):
    opts = dict(sign=1.0, lock_release="out_of_range", old_input="same_landmark", learn_in_test=True, rule="abs")
    opts.update(kw.pop("opts", {}))
    return ico.step(s, jnp.asarray(d, jnp.float32), jnp.asarray(th, jnp.float32), jnp.asarray(thp, jnp.float32),
                    jnp.int32(sd), jnp.asarray(on), jnp.asarray(test), jnp.asarray(True), _ip(**kw), **opts)


def test_ico_nearest_in_range_output_and_learning():
    s = ico.init().replace(w1=jnp.float32(0.2))
    # landmark 1 nearest within P, inside R: out = sign(th) (w1|th| + w0|th|) = -(0.2*0.3 + 0.3)
    out, learned, s2 = _ico(s, [0.05, 0.02, 0.5], [0.1, -0.3, 0.0], [0.1, -0.2, 0.0])
    assert float(out) == pytest.approx(-0.36)
    assert bool(learned)
    assert float(s2.w1) == pytest.approx(0.2 + 0.4 * abs(0.3 - 0.2) * 0.3)
    # outside R (but within P): predictive part only, no learning
    out, learned, s3 = _ico(s, [0.05, 0.03, 0.5], [0.1, 0.3, 0.0], [0.1, 0.2, 0.0])
    assert float(out) == pytest.approx(0.2 * 0.3)  # nearest is landmark 1 (d 0.03 < 0.05)
    assert not bool(learned)
    # nothing within P -> inactive
    out, learned, _ = _ico(s, [0.1, 0.2, 0.3], [0.5, 0.5, 0.5], [0.0, 0.0, 0.0])
    assert float(out) == 0.0 and not bool(learned)
    # clip to +-0.4
    out, _, _ = _ico(s.replace(w1=jnp.float32(5.0)), [0.05, 0.02, 0.5], [0.1, 0.3, 0.0], [0.1, 0.2, 0.0])
    assert float(out) == pytest.approx(0.4)


def test_ico_learning_gates():
    s = ico.init().replace(w1=jnp.float32(0.1))
    args = ([0.5, 0.02, 0.5], [0.0, 0.3, 0.0], [0.0, 0.2, 0.0])
    assert bool(_ico(s, *args)[1])
    assert not bool(_ico(s, *args, sd=2)[1])  # landmark index below the current subgoal
    assert not bool(_ico(s, *args, on=(True, False, True))[1])  # its phase no longer explores
    # the current phase (0) exploits: the spec's gate still learns, the current-phase gate does not
    assert bool(_ico(s, *args, on=(False, True, True))[1])
    assert not bool(_ico(s, *args, on=(False, True, True), opts=dict(gate="current_phase"))[1])
    assert bool(_ico(s, *args, sd=1, opts=dict(gate="current_phase"))[1])
    assert not bool(_ico(s, *args, test=True, opts=dict(learn_in_test=False))[1])
    assert bool(_ico(s, *args, test=True, opts=dict(learn_in_test=True))[1])
    assert not bool(_ico(s, [0.5, 0.02, 0.5], [0.0, 0.04, 0.0], [0.0, 0.01, 0.0])[1])  # |theta| < theta_min
    # signed (paper) rule can decrease w1
    _, _, s2 = _ico(s, [0.5, 0.02, 0.5], [0.0, 0.2, 0.0], [0.0, 0.3, 0.0], opts=dict(rule="signed"))
    assert float(s2.w1) < 0.1
    _, _, s3 = _ico(s, [0.5, 0.02, 0.5], [0.0, 0.2, 0.0], [0.0, 0.3, 0.0])
    assert float(s3.w1) > 0.1


def test_ico_lock_nimm_and_amos():
    s = ico.init()
    out, _, s = _ico(s, [0.5, 0.005, 0.5], [0.0, 0.3, 0.0], [0.0, 0.3, 0.0])  # d < L -> lock
    assert bool(s.locked) and float(out) == 0.0
    out, _, s = _ico(s, [0.5, 0.02, 0.5], [0.0, 0.3, 0.0], [0.0, 0.3, 0.0])  # still within P -> locked
    assert bool(s.locked) and float(out) == 0.0
    out, _, s = _ico(s, [0.5, 0.07, 0.5], [0.0, 0.3, 0.0], [0.0, 0.3, 0.0])  # out of P -> released
    assert not bool(s.locked)
    # AMOS: released when the nearest index changes; bearing positive LEFT -> output sign flipped
    o = dict(sign=-1.0, lock_release="index_change")
    s = ico.init()
    _, _, s = _ico(s, [0.03, 0.5], [0.3, 0.0], [0.3, 0.0], on=(True, True), opts=o, lock_range=0.04, reflex_range=0.07,
                    predictive_range=0.13)
    assert bool(s.locked)
    out, _, s = _ico(s, [0.5, 0.06], [0.0, 0.3], [0.0, 0.3], on=(True, True), opts=o, lock_range=0.04,
                      reflex_range=0.07, predictive_range=0.13)
    assert not bool(s.locked) and float(out) == pytest.approx(-0.3)  # landmark on the left -> u < 0 -> turn left


def _bp(**kw):
    base = dict(explore_only_clip=INF, explore_add_clip=INF, final_clip=0.4)
    base.update(kw)
    return _group("bind", base)


@pytest.mark.parametrize("epoch,test,off,ico_on,expected", [
    (10, True, False, False, 0.1),      # test trial -> actor
    (3, False, True, False, 0.1),       # phase exploration off -> actor
    (4, False, False, False, 0.2),      # even -> exploration only
    (3, False, False, False, 0.3),      # odd -> actor + exploration
    (3, False, False, True, -0.25),     # ICO active -> ico
    (4, False, False, True, -0.25),
    (10, True, False, True, 0.1),       # test trial ignores ICO
])
def test_bind_branches_code_parity(epoch, test, off, ico_on, expected):
    u = policy.bind(jnp.float32(0.1), jnp.float32(0.2), jnp.float32(-0.25), jnp.asarray(ico_on), jnp.asarray(test),
                    jnp.asarray(off), jnp.int32(epoch), _bp())
    assert float(u) == pytest.approx(expected)


def test_bind_exp2_clips_and_paper_parity():
    p = _bp(explore_only_clip=0.04, explore_add_clip=0.01)
    a, eps = jnp.float32(0.03), jnp.float32(0.3)
    f = lambda e, par="code": float(policy.bind(a, eps, 0.0, jnp.asarray(False), jnp.asarray(False), jnp.asarray(False),
                                                jnp.int32(e), p, parity=par))
    assert f(2) == pytest.approx(0.04)
    assert f(3) == pytest.approx(0.04)  # 0.03 + clip(0.3, 0.01)
    assert f(2, "paper") == pytest.approx(0.04) and f(3, "paper") == pytest.approx(0.04)
    q = _bp()
    g = lambda e, par: float(policy.bind(jnp.float32(0.1), jnp.float32(0.2), 0.0, jnp.asarray(False), jnp.asarray(False),
                                         jnp.asarray(False), jnp.int32(e), q, parity=par))
    assert g(2, "code") == pytest.approx(0.2) and g(3, "code") == pytest.approx(0.3)
    assert g(2, "paper") == pytest.approx(0.3) and g(3, "paper") == pytest.approx(0.2)
    # final clip
    assert float(policy.bind(jnp.float32(0.5), 0.0, 0.0, jnp.asarray(False), jnp.asarray(True), jnp.asarray(False),
                             jnp.int32(0), q)) == pytest.approx(0.4)
