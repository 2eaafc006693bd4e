"""The AMOS II SO(2) CPG and its tripod leg mapping (spec §4.2)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lmnav.envs import cpg

TC = slice(0, None, 3)  # TC entries of the flat 18-vector
CTR = slice(1, None, 3)
FTI = slice(2, None, 3)
IDX = {name: i for i, name in enumerate(cpg.LEGS)}


def _trajectory(n=1200):
    def f(o, _):
        o = cpg.cpg_step(o)
        return o, o

    return np.asarray(jax.lax.scan(f, cpg.cpg_init(), None, length=n)[1], np.float64)


def _upward_crossings(x):
    """Fractional indices where x crosses 0 upward (linear interpolation)."""
    i = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    return i + (-x[i]) / (x[i + 1] - x[i])


def test_cpg_matches_the_equations():
    o = jnp.asarray([0.3, -0.7], jnp.float32)
    o1, o2 = 0.3, -0.7
    want = np.tanh([1.5 * o1 + 0.4 * o2 + 0.01, 1.5 * o2 - 0.4 * o1 + 0.01])
    np.testing.assert_allclose(np.asarray(cpg.cpg_step(o)), want, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(cpg.cpg_init()), [0.001, 0.001])


@pytest.mark.parametrize("channel", [0, 1])
def test_cpg_period_and_amplitude(channel):
    x = _trajectory()[200:, channel]  # settled limit cycle
    period = np.diff(_upward_crossings(x)).mean()  # control steps of 0.1 s
    assert abs(period - 31.7) <= 1.0, period
    assert abs(period * 0.1 - 3.17) <= 0.1
    assert abs(x.max() - 0.93) <= 0.02 and abs(-x.min() - 0.93) <= 0.02, (x.max(), x.min())


def test_cpg_starts_small_and_oscillates_within_a_few_seconds():
    h = _trajectory(60)
    assert np.all(np.abs(h[0]) < 0.02)
    assert np.abs(h[30:60]).max() > 0.9


def test_o1_leads_o2_so_lift_happens_during_forward_swing():
    """For the +1 tripod (TC = 0.3 o2, CTr = -0.3 o1; CTr > 0 = leg up) the leg lifts off with
    the foot at the rear (o1 crosses 0 downward while o2 < 0), touches down at the front (o1
    crosses 0 upward while o2 > 0) and TC rises on average while the leg is up."""
    h = _trajectory()[200:]
    o1, o2 = h[:, 0], h[:, 1]
    down = np.nonzero((o1[:-1] > 0) & (o1[1:] <= 0))[0]
    up = np.nonzero((o1[:-1] < 0) & (o1[1:] >= 0))[0]
    assert len(down) > 20 and len(up) > 20
    assert np.all(o2[down] < -0.5) and np.all(o2[up] > 0.5)
    rate = o2[2:] - o2[:-2]
    assert rate[o1[1:-1] < 0].mean() > 0.05 and rate[o1[1:-1] > 0].mean() < -0.05


def test_tripod_sign_pattern():
    h = _trajectory()[200:260]
    for o in h:
        t = np.asarray(cpg.leg_targets(jnp.asarray(o, jnp.float32), 0.0))
        a = t[TC][[IDX["R0"], IDX["L1"], IDX["R2"]]]
        b = t[TC][[IDX["L0"], IDX["R1"], IDX["L2"]]]
        np.testing.assert_allclose(a, 0.3 * o[1], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(b, -0.3 * o[1], rtol=1e-5, atol=1e-7)
        if abs(o[1]) > 0.05:
            assert np.all(np.sign(a) == np.sign(o[1])) and np.all(np.sign(b) == -np.sign(o[1]))
        ca = t[CTR][[IDX["R0"], IDX["L1"], IDX["R2"]]]
        cb = t[CTR][[IDX["L0"], IDX["R1"], IDX["L2"]]]
        np.testing.assert_allclose(ca, -0.3 * o[0], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(cb, 0.3 * o[0], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(t[FTI], 0.0)


@pytest.mark.parametrize("u", [0.25, 0.6, 1.0, 1.7])
def test_steering_scales_one_side(u):
    o = jnp.asarray([0.8, -0.6], jnp.float32)
    base = np.asarray(cpg.leg_targets(o, 0.0))
    right = [IDX[n] for n in ("R0", "R1", "R2")]
    left = [IDX[n] for n in ("L0", "L1", "L2")]
    s = 1.0 - min(u, 1.0)  # u clipped to 1
    for sl in (TC, CTR):
        # u > 0: right side amplitude 1 - u, left untouched
        t = np.asarray(cpg.leg_targets(o, u))
        np.testing.assert_allclose(t[sl][right], s * base[sl][right], atol=1e-6)
        np.testing.assert_allclose(t[sl][left], base[sl][left], atol=1e-6)
        # u < 0: left side amplitude 1 + u, right untouched
        t = np.asarray(cpg.leg_targets(o, -u))
        np.testing.assert_allclose(t[sl][left], s * base[sl][left], atol=1e-6)
        np.testing.assert_allclose(t[sl][right], base[sl][right], atol=1e-6)
    s_r, s_l = cpg.side_scales(u)
    assert float(s_r) == pytest.approx(s) and float(s_l) == 1.0


def test_leg_targets_jit_and_vmap():
    o = jnp.asarray([[0.5, 0.5], [-0.9, 0.1]], jnp.float32)
    u = jnp.asarray([0.3, -0.5], jnp.float32)
    t = jax.jit(jax.vmap(cpg.leg_targets))(o, u)
    assert t.shape == (2, 18)
    np.testing.assert_allclose(np.asarray(t[1]), np.asarray(cpg.leg_targets(o[1], u[1])), atol=1e-7)
