"""Exploration signal epsilon_t (spec §1.6; Eq. 7 / Eq. 10 of the paper as the code does them).

Phi is a low-pass-filtered Gaussian: Phi_t = (1 - k) g_t + k Phi_{t-1}, g = sum of 12 U(0,1) - 6,
re-seeded to s0 * g at every trial start and every new phase. The amplitude factor is
m = clip((V1 - v) / (V1 - V0), 0, 1) with v = value_scale * V_{t-1}, V1 = v1_scale * Vmax,
V0 = v0_scale * Vmin, where Vmax/Vmin are per-phase running extrema of v (start +-0.001,
never reset). Eq. 7: eps = zeta m Phi; Eq. 10: eps = zeta m^2 Phi, with (Exp. 2) a
state-dependent gain k = clip(gain * m, gain_min, 1). eps is clipped to +-clip.
"""

from typing import ClassVar

import jax
import jax.numpy as jnp
from flax import struct

from lmnav import traced


@struct.dataclass
class Params:
    """The exploration unit's traced parameters (``params.exploration``; config section ``exploration``)."""

    section: ClassVar[str] = "exploration"
    zeta: jnp.ndarray = traced.field(alias="zeta")  # amplitude
    gain: jnp.ndarray = traced.field()  # low-pass gain k of Phi
    gain_min: jnp.ndarray = traced.field(none=-1.0)  # state-dependent gain's floor; < 0: fixed gain
    s0: jnp.ndarray = traced.field()  # Phi's re-seed scale
    v1_scale: jnp.ndarray = traced.field()
    v0_scale: jnp.ndarray = traced.field()
    value_scale: jnp.ndarray = traced.field()  # v = value_scale * V_{t-1}
    clip: jnp.ndarray = traced.field()  # |eps| <= clip
    vmax_init: jnp.ndarray = traced.field()  # initial running extrema of the scaled V, per phase
    vmin_init: jnp.ndarray = traced.field()


@struct.dataclass
class State:
    """The exploration unit's state (``AgentState.expl``): Phi and the per-phase running extrema
    of the scaled value."""

    phi: jnp.ndarray  # the low-pass state Phi
    vmax: jnp.ndarray  # (n_phases,)
    vmin: jnp.ndarray  # (n_phases,)


def init(key, n_phases, p: Params) -> State:
    """Phi_0 = s0 * gaussian12(key); the extrema at vmax_init / vmin_init."""
    vmax, vmin = init_extrema(n_phases, vmax=p.vmax_init, vmin=p.vmin_init)
    return State(phi=p.s0 * gaussian12(key), vmax=vmax, vmin=vmin)


def gaussian12(key, shape=()):
    """The authors' Gaussian: sum of 12 U(0,1) minus 6 (mean 0, variance 1)."""
    return jnp.sum(jax.random.uniform(key, shape + (12,)), axis=-1) - 6.0


def init_extrema(n_phases, dtype=jnp.float32, vmax=0.001, vmin=-0.001):
    """Per-phase running (Vmax, Vmin) of the scaled value, initialised at vmax / vmin (Exp. 1-3:
    +-0.001; Exp. 4: +-0.01, ``exploration.vmax_init`` / ``vmin_init``)."""
    return jnp.full((n_phases,), vmax, dtype), jnp.full((n_phases,), vmin, dtype)


def amplitude(v, vmax, vmin, v1_scale, v0_scale):
    """m = clip((V1 - v) / (V1 - V0), 0, 1)."""
    v1, v0 = v1_scale * vmax, v0_scale * vmin
    den = v1 - v0
    den = jnp.where(jnp.abs(den) > 1e-12, den, 1e-12)
    return jnp.clip((v1 - v) / den, 0.0, 1.0)


def step(phi_prev, g, v, vmax_p, vmin_p, p, *, form: str, update_before: bool, white: bool = False):
    """One exploration step for the current phase.

    Args: Phi_{t-1}, a fresh Gaussian g, v = value_scale * V_{t-1}, the phase's Vmax/Vmin, and
    ``p`` (:class:`Params`: zeta, gain, gain_min, v1_scale, v0_scale, clip).
    Returns (eps, Phi_t, Vmax', Vmin', m).
    """
    nmax, nmin = jnp.maximum(vmax_p, v), jnp.minimum(vmin_p, v)
    if update_before:
        m = amplitude(v, nmax, nmin, p.v1_scale, p.v0_scale)
    else:
        m = amplitude(v, vmax_p, vmin_p, p.v1_scale, p.v0_scale)
    k = jnp.where(p.gain_min >= 0.0, jnp.clip(p.gain * m, p.gain_min, 1.0), p.gain)
    phi = g if white else (1.0 - k) * g + k * phi_prev
    amp = m * m if form == "eq10" else m
    eps = jnp.clip(p.zeta * amp * phi, -p.clip, p.clip)
    return eps, phi, nmax, nmin, m
