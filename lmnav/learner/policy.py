"""The final output unit: the paper's Algorithm 1 as the authors' code does it (spec §1.6).

* test trial (E mod test_every == 0) or exploration off for the current phase: u = a;
* else, if the explore-only parity holds or ICO is active: u = ico if active, else
  clip(eps, explore_only_clip);
* else: u = a + clip(eps, explore_add_clip);
* finally u = clip(u, final_clip).

Parity "code": even E explores only, odd E adds exploration to the actor. Parity "paper"
(Algorithm 1 as printed): even E adds, odd E explores only.
"""

from typing import ClassVar

import jax.numpy as jnp
from flax import struct

from lmnav import traced

INF = float("inf")


@struct.dataclass
class Params:
    """The final output unit's traced parameters (``params.bind``; config section ``bind``)."""

    section: ClassVar[str] = "bind"
    final_clip: jnp.ndarray = traced.field(none=INF)
    explore_only_clip: jnp.ndarray = traced.field(none=INF)
    explore_add_clip: jnp.ndarray = traced.field(none=INF)


def bind(a, eps, ico, ico_active, test, explore_off, epoch, p, *, parity: str = "code"):
    """Final action u (scalar). p: :class:`Params` (explore_only_clip, explore_add_clip, final_clip)."""
    u = bind_unclipped(a, eps, ico, ico_active, test, explore_off, epoch, p, parity=parity)
    return jnp.clip(u, -p.final_clip, p.final_clip)


def bind_unclipped(a, eps, ico, ico_active, test, explore_off, epoch, p, *, parity: str = "code"):
    """Algorithm 1 before the final clip (Exp. 4's actor sample is formed from it, spec exp4 §4.4)."""
    even = (epoch % 2) == 0
    explore_only = even if parity == "code" else ~even
    u_explore = jnp.where(ico_active, ico, jnp.clip(eps, -p.explore_only_clip, p.explore_only_clip))
    u_add = a + jnp.clip(eps, -p.explore_add_clip, p.explore_add_clip)
    u = jnp.where(jnp.logical_or(explore_only, ico_active), u_explore, u_add)
    return jnp.where(jnp.logical_or(test, explore_off), a, u)
