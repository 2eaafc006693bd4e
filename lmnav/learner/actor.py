"""CACLA actor (spec §1.6) and the optax transformations that apply the increments.

The actor moves its output towards the action taken when the CACLA test value
delta' = r + V_t - V_{t-1} (no gamma, as in the authors' code) is positive:
w_A += eta * e_{t-1} * phi(x_{t-1}), with e_{t-1} = u_{t-1} - a_{t-1}.

Increments are treated as negative gradients, so the default transformation ``sgd(eta)`` gives
exactly w += eta * sum(increments). Any optax GradientTransformation can stand in; the learning
rate stays a traced value in the optimizer state (``optax.inject_hyperparams``) so it can be
vmapped over.
"""

import jax.numpy as jnp
import optax


def cacla_value(r, v, v_prev):
    """delta'_t = r + V_t - V_{t-1}."""
    return r + v - v_prev


def increment(delta_prime, e_prev, phi_prev, learn):
    """Actor increment e_{t-1} * phi(x_{t-1}) where delta' > 0 and ``learn``; else zeros."""
    gate = jnp.logical_and(learn, delta_prime > 0.0)
    return jnp.where(gate, e_prev, 0.0) * phi_prev, gate


def make_optimizer(name: str = "sgd", momentum=0.9, b1=0.9, b2=0.999, eps=1e-8) -> optax.GradientTransformation:
    """An optax transformation whose learning rate is injected (traced, vmappable)."""
    if name == "sgd":
        return optax.inject_hyperparams(optax.sgd)(learning_rate=1.0)
    if name == "momentum":
        return optax.inject_hyperparams(optax.sgd)(learning_rate=1.0, momentum=momentum)
    if name == "adam":
        return optax.inject_hyperparams(optax.adam)(learning_rate=1.0, b1=b1, b2=b2, eps=eps)
    if name == "rmsprop":
        return optax.inject_hyperparams(optax.rmsprop)(learning_rate=1.0, eps=eps)
    raise ValueError(f"unknown optimizer {name!r}")


def init_opt_state(tx, weights, learning_rate):
    """Optimizer state for ``weights`` with the (traced) learning rate injected."""
    state = tx.init(weights)
    state.hyperparams["learning_rate"] = jnp.asarray(learning_rate, weights.dtype)
    return state


def apply_increment(tx, weights, opt_state, increment):
    """weights <- weights + tx(increment): the increment enters as the negative gradient."""
    updates, opt_state = tx.update(-increment, opt_state, weights)
    return optax.apply_updates(weights, updates), opt_state
