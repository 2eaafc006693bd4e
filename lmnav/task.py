"""Sequential-subgoal bookkeeping shared by the learner loop and the brax adapter (spec §1.8, §1.9).

:func:`reward_step` is the reward part of one control step: obstacle punishment, else the subgoal
counter (code: +1 on each of A+1 steps inside D_r, the phase switch on the next step; paper: +1
once, switching at once). :func:`failure` is the trial-termination test.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

F32, I32 = jnp.float32, jnp.int32


@struct.dataclass
class RewardOut:
    r: jnp.ndarray  # reward of this step (-punishment, 0 or +1)
    inside: jnp.ndarray  # a +1 step
    punish: jnp.ndarray  # a -1 step
    advance: jnp.ndarray  # the phase switched on this step
    above: jnp.ndarray  # a ray low-pass is above the punishment threshold
    sd: jnp.ndarray  # subgoal index after the step
    counter: jnp.ndarray  # rewarded steps in the current phase after the step
    final: jnp.ndarray  # the final goal has been reached


def reward_step(static, p, d_seq, rays, sd, counter, final, above_prev) -> RewardOut:
    """d_seq: (n_phases,) distances to the subgoals in order; rays: low-passed ray side sums."""
    nph = static.n_phases
    cur = jnp.minimum(sd, nph - 1)
    above = jnp.any(rays > p.punish_threshold)
    punish = above & ~above_prev if static.punish_on_entry else above
    if static.reward_once:
        inside = ~above & ~final & (d_seq[cur] < p.reward_radius)
        advance = inside
    else:
        advance = ~above & (counter > static.reward_steps) & ~final
        inside = ~above & ~advance & ~final & (d_seq[cur] < p.reward_radius)
    # reward.punishment (Exp. 4: 2); -p.punishment is -1.0 exactly by default
    r = jnp.where(punish, -p.punishment, jnp.where(inside, 1.0, 0.0)).astype(F32)
    counter = jnp.where(advance, 0, counter + inside.astype(I32))
    sd = sd + advance.astype(I32)
    final = final | (advance & (sd >= nph))
    return RewardOut(r=r, inside=inside, punish=punish, advance=advance, above=above, sd=sd,
                     counter=counter, final=final)


def failure(static, p, d_seq, rays, final, phase_steps, trial_steps):
    """Trial ends: final goal, phase timeout, ray failure (unless a target is within the exempt
    radius), or the total step cap."""
    exempt = jnp.any(d_seq < p.failure_exempt_radius)
    ray_fail = jnp.any(rays > p.failure_threshold) & ~exempt
    return final | (phase_steps > static.phase_timeout) | ray_fail | (trial_steps > static.trial_step_cap)
