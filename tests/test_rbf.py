"""RBF layout, features and the exact window evaluation (spec §1.4, §2.3, §3.3, §4.3)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lmnav import rbf
from lmnav.config import load_config
from lmnav.params import static_from_config


def test_exp1_grid_centres_and_widths():
    g = static_from_config(load_config("exp1")).grid
    assert g.shape == (5, 5, 5, 5) and g.size == 625
    np.testing.assert_allclose(g.centres[0], [-2.513, -1.257, 0.0, 1.257, 2.513], atol=1e-3)
    assert g.sigmas[0] == pytest.approx(0.628, abs=1e-3)
    np.testing.assert_allclose(g.centres[3], [0.2, 0.6, 1.0, 1.4, 1.8], atol=1e-9)
    assert g.sigmas[3] == pytest.approx(0.2)


def test_exp2_exp3_grids():
    g2 = static_from_config(load_config("exp2")).grid
    assert g2.size == 875
    np.testing.assert_allclose(g2.centres[0], [0.25, 0.75, 1.25, 1.75, 2.25])
    np.testing.assert_allclose(g2.centres[2], [-2.673, -1.337, 0.0, 1.337, 2.673], atol=1e-3)
    assert g2.sigmas[2] == pytest.approx(0.668, abs=1e-3)
    np.testing.assert_allclose(g2.centres[3], [0.357, 1.071, 1.786, 2.5, 3.214, 3.929, 4.643], atol=1e-3)
    g3 = static_from_config(load_config("exp3")).grid
    assert g3.size == 1512
    assert g3.centres[0][0] == pytest.approx(0.125) and g3.sigmas[0] == pytest.approx(0.125)
    assert g3.centres[2][0] == pytest.approx(-2.618, abs=1e-3) and g3.sigmas[2] == pytest.approx(0.524, abs=1e-3)


def _manual(grid, x):
    """phi by the textbook formula over all units (no separability)."""
    n = grid.size
    a = np.empty(n)
    for i in range(n):
        c = grid.centre_of(i)
        a[i] = math.exp(-0.5 * sum(((x[d] - c[d]) / grid.sigmas[d]) ** 2 for d in range(grid.dims)))
    phi = a / a.sum()
    phi[phi < grid.threshold] = 0.0
    return phi


def test_features_match_textbook_formula_and_threshold():
    g = rbf.make_grid([(0.0, 1.0), (0.0, 2.0)], [2, 3])
    # centres: (0.25, 0.75) and (1/3, 1, 5/3); sigma = 0.25 and 1/3
    np.testing.assert_allclose(g.centres[0], [0.25, 0.75])
    np.testing.assert_allclose(g.centres[1], [1 / 3, 1.0, 5 / 3])
    x = np.array([0.3, 1.2])
    phi = np.asarray(rbf.features(g, jnp.asarray(x, jnp.float32)))
    np.testing.assert_allclose(phi, _manual(g, x), rtol=1e-5, atol=1e-7)
    # hand check of one unit: unit (0, 1) = centre (0.25, 1.0)
    a01 = math.exp(-0.5 * ((0.05 / 0.25) ** 2 + (0.2 / (1 / 3)) ** 2))
    assert phi.sum() <= 1.0 + 1e-6
    assert a01 > 0
    # threshold: far from everything but one unit -> the small ones are zeroed, no renormalisation
    phi2 = np.asarray(rbf.features(g, jnp.asarray([0.25, 1 / 3], jnp.float32)))
    assert (phi2[(phi2 > 0)] >= 0.01).all() and phi2.sum() < 1.0


def test_zero_sum_returns_raw_activations():
    g = rbf.make_grid([(0.0, 1.0)], [2])
    phi = rbf.features(g, jnp.asarray([1e4], jnp.float32))
    assert np.all(np.asarray(phi) == 0.0)


@pytest.mark.parametrize("name", ["exp1", "exp2", "exp3"])
def test_window_features_equal_dense(name):
    g = static_from_config(load_config(name)).grid
    assert rbf.window_supported(g)
    key = jax.random.PRNGKey(0)
    lo = np.array([c[0] - 2 * s for c, s in zip(g.centres, g.sigmas)])
    hi = np.array([c[-1] + 2 * s for c, s in zip(g.centres, g.sigmas)])
    xs = jax.random.uniform(key, (400, g.dims), minval=lo, maxval=hi)
    dense = jax.vmap(lambda x: rbf.features(g, x))(xs)
    idx, vals = jax.vmap(lambda x: rbf.window_features(g, x))(xs)
    rec = jax.vmap(lambda i, v: jnp.zeros(g.size).at[i].add(v))(idx, vals)
    np.testing.assert_allclose(np.asarray(rec), np.asarray(dense), atol=2e-6)
    # with a moved unit-0 centre (the library quirk)
    c0 = jnp.asarray(g.centre_of(g.size // 2)) + 0.1
    dense = jax.vmap(lambda x: rbf.features(g, x, c0))(xs)
    idx, vals = jax.vmap(lambda x: rbf.window_features(g, x, c0))(xs)
    rec = jax.vmap(lambda i, v: jnp.zeros(g.size).at[i].add(v))(idx, vals)
    np.testing.assert_allclose(np.asarray(rec), np.asarray(dense), atol=2e-6)


def test_paper_width_is_four_times_wider_and_not_windowed():
    g = rbf.make_grid([(-math.pi, math.pi)], [5], width="twice_spacing", threshold=0.0)
    assert g.sigmas[0] == pytest.approx(4 * math.pi / 5, abs=1e-6)  # 4 x half-spacing = 2 x spacing
    assert not rbf.window_supported(g)


def test_ordered_sum_adds_first_element_first_at_any_batch_width():
    # float32: 1e8 + 1 rounds to 1e8, so only the left-to-right order gives ((1e8 + 1) - 1e8) + 1 = 1
    v = jnp.asarray([1e8, 1.0, -1e8, 1.0], jnp.float32)
    assert float(rbf.ordered_sum(v)) == 1.0
    m = jnp.stack([v, v[::-1]], axis=1)  # sum over axis 0: columns [.., ..]
    np.testing.assert_array_equal(np.asarray(rbf.ordered_sum(m, axis=0)), [1.0, 0.0])
    for width in (1, 2, 17, 64):
        out = jax.jit(jax.vmap(rbf.ordered_sum))(jnp.tile(v, (width, 1)))
        assert np.all(np.asarray(out) == 1.0)
    # lane_sum is jnp.sum on the CPU (the CPU figures keep their bits), ordered_sum elsewhere
    if jax.default_backend() == "cpu":
        np.testing.assert_array_equal(np.asarray(rbf.lane_sum(m, axis=0)), np.asarray(jnp.sum(m, axis=0)))
