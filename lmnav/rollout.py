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


def greedy_rollout(static: Static, weights, centre0, params: Params, key, max_steps: int | None = None, body=None):
    """Return dict(pose (T, 3), u (T,), sd (T,), reached int, steps int) of one greedy trial."""
    body = body or loop.make_body(static)
    k = loop._Kernel(static, body)
    max_steps = max_steps or static.n_phases * (static.phase_timeout + 1) + 2
    s = loop.init_state(static, body, key, params)
    test_epoch = ((static.first_epoch + static.test_every - 1) // static.test_every) * static.test_every
    s = s.replace(
        agent=s.agent.replace(w=jnp.asarray(weights, jnp.float32), centre0=jnp.asarray(centre0, jnp.float32)),
        task=s.task.replace(epoch=jnp.asarray(max(test_epoch, static.test_every), jnp.int32),
                            explore_on=jnp.zeros((static.n_phases,), bool)))

    def f(c, _):
        st, alive = c
        st2, m = k.control(st, params)
        rec = dict(pose=m["pose"], u=m["u"], sd=st.task.sd, alive=alive)
        return (st2, alive & ~st2.task.reset_pending), rec

    (_, _), rec = jax.jit(lambda s0: jax.lax.scan(f, (s0, jnp.asarray(True)), None, length=max_steps))(s)
    rec = jax.tree_util.tree_map(np.asarray, rec)
    n = int(rec["alive"].sum())
    sd = rec["sd"][:n]
    return dict(pose=rec["pose"][:n], u=rec["u"][:n], sd=sd, steps=n, reached=int(sd.max()) if n else 0)
