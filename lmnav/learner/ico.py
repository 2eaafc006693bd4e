"""ICO (input-correlation) exploration unit (spec §1.7).

Among the subgoal/goal landmarks with distance d < P (predictive range), the nearest one is
chosen; its low-passed bearing theta gives p = r0 = |theta|. Output (before the clip)
ico = s * sign(theta) * (w1 |theta| + w0 |theta| [d < R]), s = +1 for bearings positive to the
right (NIMM) and -1 for bearings positive to the left (AMOS), so ICO always steers towards the
landmark. A lock disables ICO near a landmark: it is set when the nearest d < L and released
when no landmark is within P (NIMM Exp. 1, 2), when the nearest-landmark index changes (AMOS), or
(``index_or_out``, NIMM Exp. 4) when the nearest index changes or none is within P.

Learning (code rule "abs"): w1 += mu * | |theta_t| - |theta_old| | * |theta_t| while d < R,
|theta| > theta_min, index >= current subgoal, that phase still explores, not locked, and (unless
``learn_in_test``) not a test trial. The paper's rule ("signed") uses mu * p * d r0/dt.
``gate="current_phase"`` also requires the current phase to explore: where it exploits, bind
ignores the ICO output (u = a), and the spec's gate still lets w1 learn (docs/fidelity.md).
"""

from typing import ClassVar

import jax
import jax.numpy as jnp
from flax import struct

from lmnav import traced


@struct.dataclass
class Params:
    """The ICO unit's traced parameters (``params.ico``; config section ``ico``)."""

    section: ClassVar[str] = "ico"
    enabled: jnp.ndarray = traced.field()  # 1.0 / 0.0
    mu: jnp.ndarray = traced.field(alias="mu")  # learning rate of w1
    predictive_range: jnp.ndarray = traced.field()  # P
    reflex_range: jnp.ndarray = traced.field()  # R
    lock_range: jnp.ndarray = traced.field()  # L
    theta_min: jnp.ndarray = traced.field()
    w0: jnp.ndarray = traced.field()  # fixed reflex weight
    clip: jnp.ndarray = traced.field()


@struct.dataclass
class ICOState:
    w1: jnp.ndarray  # shared plastic weight, never reset
    locked: jnp.ndarray  # bool
    index: jnp.ndarray  # int32, nearest landmark of the last evaluation
    old_input: jnp.ndarray  # |theta| of the last ICO input (for old_input="previous_input")
    out: jnp.ndarray  # last output (held during the AMOS blackout)


def init(dtype=jnp.float32) -> ICOState:
    z = jnp.zeros((), dtype)
    return ICOState(w1=z, locked=jnp.zeros((), bool), index=jnp.zeros((), jnp.int32), old_input=z, out=z)


def step(s: ICOState, d, theta, theta_prev, sd, explore_on, test, evaluate, p, *,
         sign: float, lock_release: str, old_input: str, learn_in_test: bool, rule: str,
         gate: str = "landmark_phase"):
    """One ICO evaluation.

    d, theta, theta_prev: (n_targets,) distances (sensor units), ICO bearings now and one step
    earlier. sd: current subgoal index; explore_on: (n_targets,) bool; test: test trial;
    evaluate: False holds the previous output and state (AMOS blackout). p: :class:`Params`.
    Returns (ico, learned: bool, new state).
    """
    enabled = p.enabled > 0.5
    in_p = d < p.predictive_range
    any_in = jnp.logical_and(jnp.any(in_p), enabled)
    dm = jnp.where(in_p, d, jnp.inf)
    idx = jnp.argmin(dm).astype(jnp.int32)
    dn = dm[idx]
    th = theta[idx]
    ath = jnp.abs(th)
    near = jnp.logical_and(any_in, dn < p.lock_range)
    if lock_release == "out_of_range":
        locked = jnp.logical_and(jnp.logical_or(s.locked, near), any_in)
    elif lock_release == "index_change":
        changed = jnp.logical_and(any_in, idx != s.index)
        locked = jnp.logical_or(jnp.logical_and(s.locked, ~changed), near)
    else:  # index_or_out (Exp. 4): the nearest index changed, "none within P" counting as a change
        changed = jnp.logical_or(~any_in, idx != s.index)
        locked = jnp.logical_and(jnp.logical_or(jnp.logical_and(s.locked, ~changed), near), any_in)
    active = jnp.logical_and(any_in, ~locked)
    reflex = (dn < p.reflex_range).astype(th.dtype)
    out = sign * jnp.sign(th) * (s.w1 * ath + p.w0 * ath * reflex)
    out = jnp.where(active, jnp.clip(out, -p.clip, p.clip), 0.0)

    old = jnp.abs(theta_prev[idx]) if old_input == "same_landmark" else s.old_input
    learn = (active & (dn < p.reflex_range) & (ath > p.theta_min) & (idx >= sd) & explore_on[idx])
    if not learn_in_test:
        learn = learn & ~test
    if gate == "current_phase":
        learn = learn & explore_on[jnp.minimum(sd, explore_on.shape[0] - 1)]
    if rule == "abs":
        dw = p.mu * jnp.abs(ath - old) * ath
    else:
        dw = p.mu * ath * (ath - old)
    w1 = s.w1 + jnp.where(learn, dw, 0.0)
    new = ICOState(w1=w1, locked=locked, index=jnp.where(any_in, idx, s.index),
                   old_input=jnp.where(any_in, ath, s.old_input), out=out)
    new = jax.tree_util.tree_map(lambda x, y: jnp.where(evaluate, x, y), new, s)
    learn = jnp.logical_and(learn, evaluate)
    return new.out, learn, new

