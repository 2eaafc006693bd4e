"""The learner's hot part as two Pallas kernels: the RBF window and readout, and the window add.

A kinematic control step at a small batch is ~50 tiny XLA kernels on a GPU, each ≈ 1–1.8 µs
(docs/benchmarks_latency.md). The RBF part of it (per-dimension Gaussians, their sums and arg-max,
the window's slices and outer products, the normalisation, the gather of the weights, the
readout's sum, the scatter-add of the increments) is here two kernels per step, each one program
(one warp) per lane (``vmap`` adds the lane axis as the kernel's grid, so a lane's program does
not depend on its batch):

* :func:`features_readout` = :func:`lmnav.rbf.window_features` + ``Agent.readout``:
  x, centre0, w (2, N) -> idx (W,), phi (W,), (V, a);
* :func:`window_add` = ``Agent.accumulate`` for one sample: target (2, N) += masked(scale ·
  (c ⊗ phi)) at idx, in place (the target's buffer is aliased to the output).

The window's W entries are vectors in power-of-two pieces (Triton's rule; 82 = 64 + 16 + 2 for
Exp. 2). On an H100 the indices, the features and the window add are bitwise XLA's
(``python -m experiments.kernel_parity``); the readout is not: its sum is a tree within a piece,
not the chain of :func:`lmnav.rbf.ordered_sum` (a first, scalar version kept the chain but took
16.1 + 6.2 µs a step), so GPU results with the kernels are other runs than the XLA graph's and are
labelled (``runner.describe_devices``). On by default on a GPU, off on the CPU (:func:`enabled`;
on the CPU the kernels would run in Pallas's interpreter, which is for tests).
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plt

F32 = jnp.float32
I32 = jnp.int32
# the Triton backend (not Mosaic GPU: it does not batch a kernel under vmap); one warp per
# program (a lane's window is at most a few hundred values)
_PARAMS = plt.CompilerParams(num_warps=1, num_stages=1)


def enabled() -> bool:
    """Whether the agent's windowed step uses these kernels: ``LMNAV_PALLAS=1`` on, ``=0`` off;
    unset, on where JAX's default backend is a GPU (decided when an ``Agent`` is built)."""
    env = os.environ.get("LMNAV_PALLAS", "").strip().lower()
    if env in ("1", "true", "yes", "on"):
        return True
    if env in ("0", "false", "no", "off"):
        return False
    return jax.default_backend() == "gpu"


def _interpret() -> bool:
    return jax.default_backend() != "gpu"


def _recip(v):
    """1 / v as XLA:GPU computes it: Triton's f32 division (div.full). The correctly rounded
    reciprocal (rcp.rn.f32, tried first) differed from XLA's in 5 of 60 values by 1 ulp (H100)."""
    return F32(1.0) / v


def _pieces(n: int):
    """(offset, size) pieces of power-of-two sizes covering 0..n-1 (Triton's vectors), largest first."""
    out, off = [], 0
    for bit in reversed(range(n.bit_length())):
        size = 1 << bit
        if n & size:
            out.append((off, size))
            off += size
    return out


def _chain(vals):
    acc = vals[0]
    for v in vals[1:]:
        acc = acc + v
    return acc


def _prod(vals):
    acc = vals[0]
    for v in vals[1:]:
        acc = acc * v
    return acc


def _features_kernel(grid, quirk, x_ref, c0_ref, w_ref, idx_ref, phi_ref, out_ref):
    shape = grid.shape
    dims = len(shape)
    strides = [int(np.prod(shape[d + 1:])) for d in range(dims)]
    xs = [x_ref[d] for d in range(dims)]
    gs, sums, k0s, vals = [], [], [], []
    for d in range(dims):
        inv_sig = np.float32(1.0) / np.float32(grid.sigmas[d])  # XLA's rewrite of x / const
        g = []
        for c in grid.centres[d]:
            z = (xs[d] - F32(c)) * inv_sig
            g.append(jnp.exp(F32(-0.5) * (z * z)))
        gs.append(g)
        sums.append(_chain(g))
        n, w = shape[d], min(3, shape[d])
        # arg-max, first index among equals (jnp.argmax), then clip(argmax - 1, 0, n - w)
        best, arg = g[0], jnp.asarray(0, I32)
        for k in range(1, n):
            better = g[k] > best
            best = jnp.where(better, g[k], best)
            arg = jnp.where(better, jnp.asarray(k, I32), arg)
        k0 = jnp.clip(arg - 1, 0, n - w)
        k0s.append(k0)
        # the w values g[k0 .. k0 + w - 1] as selects (k0 is a traced scalar)
        vd = []
        for j in range(w):
            v = g[j]
            for k in range(j + 1, n - w + j + 1):
                v = jnp.where(k0 + j == k, g[k], v)
            vd.append(v)
        vals.append(vd)
    total = _prod(sums)
    a0 = _prod([g[0] for g in gs])
    if quirk:
        zs = []
        for d in range(dims):
            z = (xs[d] - c0_ref[d]) * (np.float32(1.0) / np.float32(grid.sigmas[d]))
            zs.append(z * z)
        a0_new = jnp.exp(F32(-0.5) * _chain(zs))
        total = total - a0 + a0_new
    else:
        a0_new = a0
    pos = total > 0
    inv = _recip(jnp.where(pos, total, F32(1.0)))  # XLA's rewrite of a / broadcast(t): a * (1 / t)
    thr = F32(grid.threshold)
    blk = [min(3, n) for n in shape]

    def norm(a):
        phi = jnp.where(pos, a * inv, a)
        return jnp.where(phi < thr, F32(0.0), phi) if grid.threshold > 0 else phi

    # the window as vectors of power-of-two pieces (slot i: digits of i in base 3 per dimension;
    # the last slot is unit 0): features, the weights' gather, the readout
    nb = int(np.prod(blk))
    bstr = [int(np.prod(blk[d + 1:])) for d in range(dims)]
    acc_v = acc_a = None
    for off, size in _pieces(nb + 1):
        slot = off + jax.lax.iota(I32, size)
        a, ix = None, None
        for d in range(dims):
            digit = (slot // bstr[d]) % blk[d]
            v = vals[d][0]
            for j in range(1, blk[d]):
                v = jnp.where(digit == j, vals[d][j], v)
            a = v if a is None else a * v
            t = (k0s[d] + digit) * strides[d]
            ix = t if ix is None else ix + t
        last = slot == nb
        a = jnp.where(last, a0_new, jnp.where(ix == 0, F32(0.0), a))
        ix = jnp.where(last, 0, ix).astype(I32)
        phi = norm(a)
        pv, pa = jnp.sum(w_ref[0, ix] * phi), jnp.sum(w_ref[1, ix] * phi)
        acc_v = pv if acc_v is None else acc_v + pv
        acc_a = pa if acc_a is None else acc_a + pa
        idx_ref[pl.ds(off, size)] = ix
        phi_ref[pl.ds(off, size)] = phi
    out_ref[0] = acc_v
    out_ref[1] = acc_a


def features_readout(grid, x, w, centre0=None):
    """-> (idx (W,) int32, phi (W,), out (2,) = (V, a)): the window of :func:`lmnav.rbf.window_features`
    and ``sum_j w[:, idx_j] phi_j`` in one kernel (one lane; vmap it). ``centre0`` None: no quirk."""
    from lmnav import rbf

    nw = rbf.window_size(grid)
    quirk = centre0 is not None
    c0 = centre0 if quirk else jnp.zeros((grid.dims,), F32)
    return pl.pallas_call(
        functools.partial(_features_kernel, grid, quirk),
        out_shape=(jax.ShapeDtypeStruct((nw,), I32), jax.ShapeDtypeStruct((nw,), F32),
                   jax.ShapeDtypeStruct((2,), F32)),
        interpret=_interpret(),
        compiler_params=_PARAMS,
        name="lmnav_rbf_window_readout",
    )(x.astype(F32), c0.astype(F32), w)


def _add_kernel(nb, scaled, gated, t_ref, idx_ref, phi_ref, c_ref, s_ref, g_ref, o_ref):
    del t_ref  # aliased to o_ref
    rows = 2
    cs = [c_ref[r] for r in range(rows)]
    ss = [s_ref[r] for r in range(rows)] if scaled else None
    on = g_ref[0] != 0 if gated else None
    # window slots whose unit is 0 carry phi 0 and would write unit 0 twice: they are masked
    # (unit 0 gets its increment from the last slot), the values a scatter-add gives; the other
    # units are distinct, so each piece is one gather, add and scatter per row
    for off, size in _pieces(nb + 1):
        slot = off + jax.lax.iota(I32, size)
        ix = idx_ref[pl.ds(off, size)]
        phi = phi_ref[pl.ds(off, size)]
        keep = (ix != 0) | (slot == nb)
        for r in range(rows):
            row = jnp.asarray(r, I32)
            inc = cs[r] * phi
            if scaled:
                inc = ss[r] * inc
            if gated:
                inc = jnp.where(on, inc, F32(-0.0))
            new = o_ref[row, ix] + inc
            plt.store(o_ref.at[row, ix], new, mask=keep)


def window_add(target, idx, phi, coef, scale=None, gate=None):
    """target (2, N) with ``target[:, idx] += where(gate, scale * (coef[:, None] * phi), -0.0)``:
    ``Agent.accumulate`` of one sample's increments (one lane; vmap it). ``idx``/``phi``: a
    window of :func:`features_readout` (unit 0 last, its in-window slot at phi 0)."""
    nb = idx.shape[0] - 1
    scaled, gated = scale is not None, gate is not None
    s = scale if scaled else jnp.ones((2,), F32)
    g = jnp.asarray(gate, I32).reshape((1,)) if gated else jnp.ones((1,), I32)
    return pl.pallas_call(
        functools.partial(_add_kernel, nb, scaled, gated),
        out_shape=jax.ShapeDtypeStruct(target.shape, target.dtype),
        input_output_aliases={0: 0},
        interpret=_interpret(),
        compiler_params=_PARAMS,
        name="lmnav_rbf_window_add",
    )(target, idx, phi, coef.astype(F32), s.astype(F32), g)
