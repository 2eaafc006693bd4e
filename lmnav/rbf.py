"""Normalized Gaussian RBF network on a tensor grid (spec §1.4).

For an input range [lo, hi] with n bases: half-spacing b = (hi - lo) / (2 n), centres
c_k = lo + b + 2 b k (k = 0..n-1), width sigma = b ("half_spacing", the authors' code) or
sigma = 4 b ("twice_spacing": twice the distance to the nearest neighbour, the paper's text).

Activation a_i = exp(-1/2 sum_d ((x_d - c_{i,d}) / sigma_d)^2) over the full tensor grid
(unit index in C order: dimension 0 varies slowest), normalised phi_i = a_i / sum_j a_j, then
every phi_i below the activation threshold (0.01) is set to 0 without renormalising. If
sum_j a_j = 0, phi = a. V = w_V . phi and a = w_A . phi.

Because a_i is a product over dimensions, the unnormalised activations are an outer product of
per-dimension Gaussians; :func:`features` builds them that way (D small vectors, one outer
product). The authors' library overwrote unit 0's centre with the first stored sample's input
(``centre0``); pass it to reproduce that quirk.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

__all__ = ["Grid", "make_grid", "features", "readout"]


@dataclass(frozen=True)
class Grid:
    """Static RBF layout: per-dimension centres and widths (tuples, so the grid is hashable)."""

    centres: tuple[tuple[float, ...], ...]
    sigmas: tuple[float, ...]
    threshold: float = 0.01

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(c) for c in self.centres)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def dims(self) -> int:
        return len(self.centres)

    def centre_of(self, index: int) -> np.ndarray:
        idx = np.unravel_index(index, self.shape)
        return np.array([self.centres[d][k] for d, k in enumerate(idx)], dtype=np.float32)


def make_grid(ranges, bases, width: str = "half_spacing", threshold: float = 0.01) -> Grid:
    """Grid from per-dimension (lo, hi) ranges and base counts."""
    centres, sigmas = [], []
    for (lo, hi), n in zip(ranges, bases):
        b = (hi - lo) / (2.0 * n)
        centres.append(tuple(float(lo + b + 2.0 * b * k) for k in range(n)))
        sigmas.append(float(b if width == "half_spacing" else 4.0 * b))
    return Grid(tuple(centres), tuple(sigmas), float(threshold))


def _dim_gaussians(grid: Grid, x):
    return [
        jnp.exp(-0.5 * jnp.square((x[d] - jnp.asarray(c, x.dtype)) / s))
        for d, (c, s) in enumerate(zip(grid.centres, grid.sigmas))
    ]


def features(grid: Grid, x, centre0=None):
    """phi(x), shape (grid.size,), for one input x of shape (grid.dims,).

    centre0: optional (dims,) replacement centre of unit 0 (the library quirk); None keeps it.
    """
    gs = _dim_gaussians(grid, x)
    a = gs[0]
    for g in gs[1:]:
        a = (a[:, None] * g[None, :]).reshape(-1)
    if centre0 is not None:
        sig = jnp.asarray(grid.sigmas, x.dtype)
        a0 = jnp.exp(-0.5 * jnp.sum(jnp.square((x - centre0) / sig)))
        a = a.at[0].set(a0)
    s = jnp.sum(a)
    phi = jnp.where(s > 0, a / jnp.where(s > 0, s, 1.0), a)
    if grid.threshold > 0:
        phi = jnp.where(phi < grid.threshold, 0.0, phi)
    return phi


def readout(w, phi):
    """Network outputs w @ phi; w has shape (..., grid.size)."""
    return w @ phi
