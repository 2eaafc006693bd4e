"""Bit-for-bit comparison of the Pallas window kernels with the XLA ops they replace, on this backend.

    python -m experiments.kernel_parity [--lanes 60] [--json OUT]

For random inputs on Exp. 2's grid (and the quirk's moved unit 0) it compares, lane by lane:
the window's unit indices, its features, the readout (V, a), the window add (a scatter-add in the
XLA graph), and, to locate a difference, three scalar primitives compiled both ways (``exp``, the
reciprocal, a multiply-add). On the CPU the kernels run in Pallas's interpreter.
"""

from __future__ import annotations

import argparse
import json
import sys


def _ulps(a, b):
    import numpy as np

    a, b = np.asarray(a, np.float32).ravel(), np.asarray(b, np.float32).ravel()
    ia, ib = a.view(np.int32).astype(np.int64), b.view(np.int32).astype(np.int64)
    ia = np.where(ia < 0, -(ia & 0x7FFFFFFF), ia)
    ib = np.where(ib < 0, -(ib & 0x7FFFFFFF), ib)
    return int(np.abs(ia - ib).max()) if a.size else 0


def _cmp(name, got, want):
    import numpy as np

    got, want = np.asarray(got), np.asarray(want)
    diff = got != want
    rec = dict(what=name, equal=bool(not diff.any()), differ=int(diff.sum()), of=int(diff.size))
    if got.dtype.kind == "f":
        rec["max_ulps"] = _ulps(got, want)
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.kernel_parity", description=__doc__.split("\n")[0])
    ap.add_argument("--lanes", type=int, default=60)
    ap.add_argument("--json", default=None, metavar="OUT")
    args = ap.parse_args(argv)
    if not 1 <= args.lanes <= 65536:
        print("--lanes: must be in [1, 65536]", file=sys.stderr)
        return 2

    import functools

    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.experimental import pallas as pl

    from experiments import bench
    from lmnav import rbf
    from lmnav.learner import window_kernel as wk

    grid = rbf.make_grid([(0, 2.5), (0, 2.5), (-np.pi - 0.2, np.pi + 0.2), (0, 5)], [5, 5, 5, 7])
    n = args.lanes
    k = jax.random.split(jax.random.PRNGKey(0), 6)
    x = jax.random.uniform(k[0], (n, 4)) * jnp.array([2.5, 2.5, 2 * np.pi, 5.0]) + jnp.array([0.0, 0.0, -np.pi, 0.0])
    w = jax.random.normal(k[1], (n, 2, grid.size))
    c0 = jnp.asarray(grid.centre_of(0))[None] + 0.05 * jax.random.normal(k[2], (n, 4))
    coef = jax.random.normal(k[3], (n, 2))
    lr = jnp.array([0.06, 0.025])
    gate = jnp.arange(n) % 5 != 4
    target = jax.random.normal(k[4], (n, 2, grid.size))

    def ref_window(x, w, c0):
        ix, phi = rbf.window_features(grid, x, c0)
        return ix, phi, rbf.lane_sum(w[:, ix] * phi[None, :], axis=-1)

    out = []
    kern = jax.jit(jax.vmap(lambda a, b, c: wk.features_readout(grid, a, b, c)))(x, w, c0)
    ref = jax.jit(jax.vmap(ref_window))(x, w, c0)
    for name, g, r in zip(("idx", "phi", "readout"), kern, ref):
        out.append(_cmp(name, g, r))
    ix, phi = ref[0], ref[1]
    got = jax.jit(jax.vmap(lambda t, i, p, c, g: wk.window_add(t, i, p, c, lr, g)))(target, ix, phi, coef, gate)
    want = jax.jit(jax.vmap(lambda t, i, p, c, g: t.at[:, i].add(
        jnp.where(g, lr[:, None] * (c[:, None] * p[None, :]), -0.0))))(target, ix, phi, coef, gate)
    out.append(_cmp("window_add", got, want))

    # scalar primitives, kernel against XLA, on the same values
    z = jax.random.uniform(k[5], (n,), minval=-12.0, maxval=0.0)
    t = jnp.exp(z) + 0.5

    def prim(op, a_ref, b_ref, o_ref):
        o_ref[0] = op(a_ref[0], b_ref[0])

    ops = {"exp": lambda a, b: jnp.exp(a), "reciprocal": lambda a, b: wk._recip(b),
           "multiply_add": lambda a, b: a * b + b}
    xla = {"exp": lambda a, b: jnp.exp(a), "reciprocal": lambda a, b: 1.0 / b, "multiply_add": lambda a, b: a * b + b}
    for name, op in ops.items():
        call = pl.pallas_call(functools.partial(prim, op), out_shape=jax.ShapeDtypeStruct((1,), jnp.float32),
                              interpret=wk._interpret(), compiler_params=wk._PARAMS)
        g = jax.jit(jax.vmap(lambda a, b: call(a[None], b[None])[0]))(z, t)
        r = jax.jit(jax.vmap(xla[name]))(z, t)
        out.append(_cmp(name, g, r))
    res = dict(env=bench.env_info(), lanes=n, results=out)
    for r in out:
        print(f"{r['what']:>12}: {'equal' if r['equal'] else 'DIFFER'} ({r['differ']} of {r['of']}"
              + (f", max {r['max_ulps']} ulp" if "max_ulps" in r else "") + ")")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
