"""TD(0) critic (spec §1.5 step 8, §1.6): delta = r + gamma V_t - V_{t-1}."""

import jax.numpy as jnp


def td_error(r, v, v_prev, gamma):
    """TD error delta_t = r + gamma * V_t - V_{t-1} (scalars)."""
    return r + gamma * v - v_prev


def increment(delta, phi_prev, learn):
    """Critic increment delta * phi(x_{t-1}) (shape of phi), zero where ``learn`` is False.

    The learning rate lambda is applied by the optimizer at trial end (batch) or at once (online).
    """
    return jnp.where(learn, delta, 0.0) * phi_prev
