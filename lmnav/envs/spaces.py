"""Observation and action spaces in the gymnax shape (``gymnax.environments.spaces.Box``).

Only what :class:`lmnav.envs.nav.NavEnv` needs: a box of float32 values with per-entry bounds
(``inf`` allowed), ``sample(key)`` and ``contains(x)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


class Box:
    """A box [low, high] of the given shape; low/high are scalars or arrays of that shape."""

    def __init__(self, low, high, shape: tuple[int, ...], dtype=jnp.float32):
        self.shape = tuple(shape)
        self.dtype = dtype
        self.low = np.broadcast_to(np.asarray(low, np.float32), self.shape).copy()
        self.high = np.broadcast_to(np.asarray(high, np.float32), self.shape).copy()
        if np.any(self.low > self.high):
            raise ValueError(f"Box: low > high somewhere (low {self.low}, high {self.high})")

    def sample(self, key: jax.Array) -> jax.Array:
        """Uniform in the box; an unbounded side is sampled as if it were 1 away from the other."""
        lo_f, hi_f = np.isfinite(self.low), np.isfinite(self.high)
        lo = np.where(lo_f, self.low, np.where(hi_f, self.high - 1.0, -1.0))
        hi = np.where(hi_f, self.high, np.where(lo_f, self.low + 1.0, 1.0))
        return jax.random.uniform(key, self.shape, self.dtype, jnp.asarray(lo), jnp.asarray(hi))

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        if x.shape != self.shape:
            return jnp.asarray(False)
        return jnp.all(x >= self.low) & jnp.all(x <= self.high)

    def __repr__(self) -> str:
        return f"Box(low={self.low.tolist()}, high={self.high.tolist()}, shape={self.shape})"
