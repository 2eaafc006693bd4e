"""Greedy rollouts of learned policies: one test trial (u = a, no exploration, no ICO).

``greedy_rollout(static, weights, centre0, params, key, max_steps)`` drives a fresh robot from the
start pose with the actor alone (the state of a test trial with every phase's exploration off),
records the pose every control step and stops at the first trial end (final goal, phase
timeout or ray failure). Weights are not changed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from lmnav import loop
from lmnav.params import Params, Static


def _start(static: Static, body, weights, centre0, params: Params, key):
    """The state of a test trial: a fresh robot at the start, these weights, exploration off."""
    s = loop.init_state(static, body, key, params)
    test_epoch = ((static.first_epoch + static.test_every - 1) // static.test_every) * static.test_every
    return s.replace(
        agent=s.agent.replace(w=jnp.asarray(weights, jnp.float32), centre0=jnp.asarray(centre0, jnp.float32)),
        task=s.task.replace(epoch=jnp.asarray(max(test_epoch, static.test_every), jnp.int32),
                            explore_on=jnp.zeros((static.n_phases,), bool)))


def _scan(static: Static, body, params: Params, max_steps: int, record=None):
    """s0 -> per-step records of a greedy trial (pose, u, sd, alive, and record(body state))."""
    k = loop._Kernel(static, body)

    def f(c, _):
        st, alive = c
        st2, m = k.control(st, params)
        rec = dict(pose=m["pose"], u=m["u"], sd=st.task.sd, alive=alive)
        if record is not None:
            rec["body"] = record(st.body)
        return (st2, alive & ~st2.task.reset_pending), rec

    return lambda s0: jax.lax.scan(f, (s0, jnp.asarray(True)), None, length=max_steps)[1]


def _cut(rec: dict) -> dict:
    n = int(rec["alive"].sum())
    sd = rec["sd"][:n]
    out = dict(pose=rec["pose"][:n], u=rec["u"][:n], sd=sd, steps=n, reached=int(sd.max()) if n else 0)
    if "body" in rec:
        out["body"] = jax.tree_util.tree_map(lambda a: a[:n], rec["body"])
    return out


def greedy_rollout(static: Static, weights, centre0, params: Params, key, max_steps: int | None = None, body=None,
                   record=None):
    """Return dict(pose (T, 3), u (T,), sd (T,), reached int, steps int) of one greedy trial.

    ``record(body_state)`` (optional) picks what to keep of the body state at every control step
    (e.g. the MJX qpos, for a video); it is returned under ``body``."""
    body = body or loop.make_body(static)
    max_steps = max_steps or static.n_phases * (static.phase_timeout + 1) + 2
    s = _start(static, body, weights, centre0, params, key)
    rec = jax.jit(_scan(static, body, params, max_steps, record))(s)
    return _cut(jax.tree_util.tree_map(np.asarray, rec))


def greedy_rollouts(static: Static, weights, centre0, params: Params, key, max_steps: int | None = None,
                    body=None) -> list[dict]:
    """:func:`greedy_rollout` of several weight sets at once (one vmapped, jitted call):
    ``weights`` (K, 2, N), ``centre0`` (K, ...) ; the same params and noise key for each."""
    body = body or loop.make_body(static)
    max_steps = max_steps or static.n_phases * (static.phase_timeout + 1) + 2
    w = jnp.asarray(weights, jnp.float32)
    c0 = jnp.asarray(centre0, jnp.float32)
    starts = jax.vmap(lambda wi, ci: _start(static, body, wi, ci, params, key))(w, c0)
    rec = jax.tree_util.tree_map(np.asarray, jax.jit(jax.vmap(_scan(static, body, params, max_steps)))(starts))
    return [_cut(jax.tree_util.tree_map(lambda a: a[i], rec)) for i in range(w.shape[0])]
