"""Per-unit traced params under the config's names: the derived key table, get / replace, and
the grid helper (hand-checkable values)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lmnav.config import ConfigError, load_config
from lmnav.learner import exploration
from lmnav.params import ALIASES, TRACED, get, grid, params_from_config, replace


def _cfg_value(cfg, key):
    v = cfg
    for part in key.split("."):
        v = getattr(v, part)
    return v


def test_every_traced_key_reads_its_config_value():
    cfg = load_config("exp1")
    p = params_from_config(cfg)
    assert len(TRACED) == len(jax.tree_util.tree_leaves(p))  # one key per leaf, no leaf left out
    for key, path in TRACED.items():
        v = _cfg_value(cfg, key)  # the key exists in the config schema
        got = float(get(p, key))
        if v is None:  # a None in the config has the unit's declared stand-in
            assert got in (math.inf, 0.0, -1.0), key
        else:
            assert got == np.float32(float(v)), key
    assert TRACED["exploration.zeta"] == "exploration.zeta" and TRACED["reward.radius"] == "env.reward_radius"
    assert float(p.ico.predictive_range) == np.float32(cfg.ico.predictive_range)
    assert ALIASES == {"eta": "learning.actor_lr", "lambda": "learning.critic_lr", "zeta": "exploration.zeta",
                       "mu": "ico.mu"}


def test_replace_by_config_key_and_alias():
    p = params_from_config(load_config("exp1"))
    q = replace(p, {"zeta": 0.25, "ico.predictive_range": 0.1, "reward.radius": 0.02})
    assert float(q.exploration.zeta) == np.float32(0.25)
    assert float(q.ico.predictive_range) == np.float32(0.1) and float(q.env.reward_radius) == np.float32(0.02)
    assert float(q.ico.mu) == float(p.ico.mu)  # the rest unchanged
    with pytest.raises(ConfigError, match="learning.epoch_cap: not a traced parameter"):
        replace(p, {"learning.epoch_cap": 3})


def test_grid_points_coordinates_and_a_traced_leaf():
    cfg = load_config("exp1")
    p = params_from_config(cfg)
    pg, coords = grid(p, {"zeta": [0.1, 0.5], "ico.mu": [0.2, 0.4, 0.8]})
    # 2 x 3 points, the last key fastest; coordinates under the canonical keys
    np.testing.assert_array_equal(coords["exploration.zeta"], np.float32([0.1, 0.1, 0.1, 0.5, 0.5, 0.5]))
    np.testing.assert_array_equal(coords["ico.mu"], np.float32([0.2, 0.4, 0.8, 0.2, 0.4, 0.8]))
    np.testing.assert_array_equal(pg.exploration.zeta, coords["exploration.zeta"])
    np.testing.assert_array_equal(pg.ico.mu, coords["ico.mu"])
    # every other leaf: the config's value on each of the 6 points
    assert all(x.shape == (6,) for x in jax.tree_util.tree_leaves(pg))
    np.testing.assert_array_equal(pg.learning.actor_lr, np.full(6, cfg.learning.actor_lr, np.float32))
    # vmapped over the grid, a unit sees its own point: eps = zeta * m * Phi, with m = 1 (v below
    # V0 = 0) and white noise Phi = g = 2, clipped at the exploration clip (0.4 in Exp. 1)
    eps = jax.vmap(lambda e: exploration.step(0.0, 2.0, -1.0, 1.0, 0.0, e, form="eq7", update_before=False,
                                              white=True)[0])(pg.exploration)
    np.testing.assert_allclose(eps, np.minimum(2.0 * coords["exploration.zeta"], float(cfg.exploration.clip)))
    # grid x seeds: repeat each point for its seeds (lane g * seeds + i)
    lanes = jax.tree_util.tree_map(lambda x: jnp.repeat(x, 3, axis=0), pg)
    np.testing.assert_array_equal(lanes.ico.mu[:6], np.float32([0.2, 0.2, 0.2, 0.4, 0.4, 0.4]))


@pytest.mark.parametrize("axes,msg", [
    ({}, "grid: no axes"),
    ({"exploration.zeta": []}, "exploration.zeta: no values"),
    ({"zeta": [0.1], "exploration.zeta": [0.2]}, "appears twice"),
    ({"robot.kind": [1.0]}, "robot.kind: not a traced parameter"),
])
def test_grid_refuses_bad_axes(axes, msg):
    p = params_from_config(load_config("exp1"))
    with pytest.raises(ConfigError, match=msg):
        grid(p, axes)
