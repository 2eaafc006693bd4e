"""The learner's hot part as two Pallas kernels: the RBF window and readout, and the window add.

A kinematic control step at a small batch is ~50 tiny XLA kernels on a GPU, each ≈ 1–1.8 µs
(docs/benchmarks_latency.md); the RBF part of it (per-dimension Gaussians, their sums and arg-max,
the window's slices and outer products, the normalisation, the gather of the weights, the
readout's sum, the scatter-add of the increments) is split by XLA into several of them. Here it is
two kernels per step, each one program per lane (``vmap`` adds the lane axis as the kernel's grid):

* :func:`features_readout` = :func:`lmnav.rbf.window_features` + ``Agent.readout``:
  x, centre0, w (2, N) -> idx (W,), phi (W,), (V, a);
* :func:`window_add` = ``Agent.accumulate`` for one sample: target (2, N) += masked(scale ·
  (c ⊗ phi)) at idx, in place (the target's buffer is aliased to the output).

Both are written as scalar code (one value per window entry, a chain of adds), so every sum has
the order of :func:`lmnav.rbf.ordered_sum` (the GPU graph's) and no vector needs a power-of-two
size (the Triton lowering's rule). Whether the bits equal the XLA graph's depends on the GPU
compilers (FMA contraction, ``exp``); ``experiments.latency``'s ``pallas`` variant compares the
final state bit for bit. Off by default; ``LMNAV_PALLAS=1`` (read when a step is traced, GPU
only: on the CPU the kernels run in Pallas's interpreter, which is for tests).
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
# the Triton backend (not Mosaic GPU: it does not batch a kernel under vmap), one warp: the
# kernels are scalar code, one program per lane
_PARAMS = plt.CompilerParams(num_warps=1, num_stages=1)


def enabled() -> bool:
    """``LMNAV_PALLAS=1``: the agent's windowed step uses these kernels (read at trace time)."""
    return os.environ.get("LMNAV_PALLAS", "").strip().lower() in ("1", "true", "yes", "on")


def _interpret() -> bool:
    return jax.default_backend() != "gpu"


def _recip(v):
    """1 / v, IEEE-rounded (XLA's divide; Triton's ``/`` on f32 is the approximate div.full)."""
    if _interpret():
        return F32(1.0) / v
    # rcp.rn.f32: the correctly rounded reciprocal, i.e. div.rn.f32 of 1 by v
    # (on a 1-element vector, summed back to a scalar: the asm op returns a tensor, not the
    # kernel's scalar type)
    v1 = jnp.broadcast_to(v, (1,))
    r = plt.elementwise_inline_asm("rcp.rn.f32 $0, $1;", args=[v1], constraints="=r,r", pack=1,
                                   result_shape_dtypes=[jax.ShapeDtypeStruct((1,), F32)])[0]
    return jnp.sum(r)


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

    # every load first, every store last: the kernel's pointers may alias, so a load after a
    # store would wait for it (measured on an H100: 6.2 us a call with the two interleaved)
    combos = list(np.ndindex(*blk))
    ixs = [_chain([(k0s[d] + combo[d]) * strides[d] for d in range(dims)]).astype(I32) for combo in combos]
    zero = jnp.asarray(0, I32)
    wv = [w_ref[0, ix] for ix in ixs] + [w_ref[0, zero]]
    wa = [w_ref[1, ix] for ix in ixs] + [w_ref[1, zero]]
    phis = []
    for combo, ix in zip(combos, ixs):
        a = _prod([vals[d][combo[d]] for d in range(dims)])
        phis.append(norm(jnp.where(ix == 0, F32(0.0), a)))
    phis.append(norm(a0_new))
    ixs.append(zero)
    acc_v, acc_a = wv[0] * phis[0], wa[0] * phis[0]
    for slot in range(1, len(phis)):
        acc_v = acc_v + wv[slot] * phis[slot]
        acc_a = acc_a + wa[slot] * phis[slot]
    for slot, (ix, phi) in enumerate(zip(ixs, phis)):
        idx_ref[slot] = ix
        phi_ref[slot] = phi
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
    # window slots whose unit is 0 carry phi 0 and would write unit 0 twice: they are skipped
    # (unit 0 gets its increment from the last slot), the values a scatter-add would give. The
    # other units are distinct, so every load can come before every store (see above).
    slots = range(nb + 1)
    ixs = [idx_ref[k] for k in slots]
    phis = [phi_ref[k] for k in slots]
    olds = [[o_ref[r, ix] for ix in ixs] for r in range(rows)]
    for r in range(rows):
        for k, ix, phi, old in zip(slots, ixs, phis, olds[r]):
            inc = cs[r] * phi
            if scaled:
                inc = ss[r] * inc
            if gated:
                inc = jnp.where(on, inc, F32(-0.0))
            if k < nb:
                plt.store(o_ref.at[jnp.asarray(r, I32), ix], old + inc, mask=ix != 0)
            else:
                o_ref[r, ix] = old + inc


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
