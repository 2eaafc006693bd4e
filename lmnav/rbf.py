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

import jax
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


def window_size(grid: Grid) -> int:
    """Number of entries returned by :func:`window_features` (3 per dimension, +1 for unit 0)."""
    return int(np.prod([min(3, n) for n in grid.shape])) + 1


def ordered_sum(v, axis=-1):
    """Sum over a (static, short) axis as a chain of adds, first element first.

    Unlike ``jnp.sum``, whose reduction order XLA's GPU backend may pick by the batch shape, the
    order is part of the graph, so a vmapped lane gets the same bits at any batch width.
    """
    v = jnp.moveaxis(v, axis, 0)
    acc = v[0]
    for i in range(1, v.shape[0]):
        acc = acc + v[i]
    return acc


def lane_sum(v, axis=-1):
    """The sums of the control step: :func:`ordered_sum` off the CPU, ``jnp.sum`` on it.

    On the CPU the loop is compiled so that XLA's reductions already give a lane the same bits at
    any batch width (``lmnav._xla_cpu``), and ``jnp.sum`` keeps the bits of every CPU figure; on
    a GPU the reduction order of ``jnp.sum`` depends on the batch shape (measured on an H100:
    the RBF normalisation differed by 1 ulp between batch widths), so the order is fixed in the
    graph there. Decided when the function is traced, by ``jax.default_backend()``.
    """
    if jax.default_backend() == "cpu":
        return jnp.sum(v, axis=axis)
    return ordered_sum(v, axis)


def window_features(grid: Grid, x, centre0=None):
    """The non-zero part of phi(x) as (indices, values), exact for the thresholded network.

    With sigma = half the centre spacing, a normalised per-dimension factor more than 1.5
    spacings from x is below exp(-4.5) / (1 + ...) < 0.01, and phi_i <= every factor of unit i,
    so every unit with phi_i >= 0.01 lies in the 3 consecutive centres around x in each
    dimension. This returns those 3^D products (normalised by the full sum, thresholded) and,
    as one extra entry, unit 0 evaluated at its (possibly moved) centre ``centre0``; unit 0's
    slot inside the window is zeroed so that it is counted once. Requires the half-spacing
    width and a threshold >= 0.01 (use :func:`features` otherwise).
    Returns idx (window_size,) int32 and phi (window_size,) with sum_j phi_j w[idx_j] = w . phi(x).
    """
    shape = grid.shape
    dims = len(shape)
    strides = [int(np.prod(shape[d + 1:])) for d in range(dims)]
    gs, sums, idxs, vals = [], [], [], []
    for d in range(dims):
        c = jnp.asarray(grid.centres[d], x.dtype)
        g = jnp.exp(-0.5 * jnp.square((x[d] - c) / grid.sigmas[d]))
        gs.append(g)
        sums.append(lane_sum(g))
        n = shape[d]
        w = min(3, n)
        k0 = jnp.clip(jnp.argmax(g).astype(jnp.int32) - 1, 0, n - w)
        idxs.append(k0 + jnp.arange(w, dtype=jnp.int32))
        vals.append(jax.lax.dynamic_slice(g, (k0,), (w,)))
    a, ix = vals[0], idxs[0] * strides[0]
    for d in range(1, dims):
        a = (a[:, None] * vals[d][None, :]).reshape(-1)
        ix = (ix[:, None] + idxs[d][None, :] * strides[d]).reshape(-1)
    total = sums[0]
    for s in sums[1:]:
        total = total * s
    a0 = gs[0][0]
    for g in gs[1:]:
        a0 = a0 * g[0]
    if centre0 is not None:
        sig = jnp.asarray(grid.sigmas, x.dtype)
        a0_new = jnp.exp(-0.5 * lane_sum(jnp.square((x - centre0) / sig)))
        total = total - a0 + a0_new
    else:
        a0_new = a0
    a = jnp.where(ix == 0, 0.0, a)
    a = jnp.concatenate([a, a0_new[None]])
    ix = jnp.concatenate([ix, jnp.zeros((1,), jnp.int32)])
    phi = jnp.where(total > 0, a / jnp.where(total > 0, total, 1.0), a)
    if grid.threshold > 0:
        phi = jnp.where(phi < grid.threshold, 0.0, phi)
    return ix, phi


def window_supported(grid: Grid) -> bool:
    """True when :func:`window_features` is exact for this grid (half-spacing widths, threshold >= 0.01)."""
    if grid.threshold < 0.01:
        return False
    for c, s in zip(grid.centres, grid.sigmas):
        if len(c) > 1 and abs((c[1] - c[0]) - 2 * s) > 1e-9 * max(1.0, abs(s)):
            return False
    return True
