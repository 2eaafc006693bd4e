"""The nested while loop that runs a batch of lanes (seeds x parameter sets) through trials:
trial starts where some lane has just ended a trial, control steps until the next one ends.

It knows nothing of the task: :func:`lmnav.loop.make_batch` passes the vmapped halves of a step
(``start``, ``control``) and the two predicates over the batched state.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp

I32 = jnp.int32


def advance(start, control, pending, running, s, p, max_steps, unroll=1):
    """At most max_steps steps of ``(start where pending, then control)`` while ``running``.

    Two nested loops run exactly that sequence of steps: the outer one does the trial-start half
    of a step where a trial has just ended (``pending``: running lanes only; finished lanes keep
    their flag), the inner one runs the control steps until some trial ends. Keeping the
    conditional out of the inner loop lets XLA update the weight and increment arrays in place;
    with the conditional in the loop body it copied both (2 x N floats per lane) on every step.

    ``unroll`` > 1 puts that many control steps in one inner iteration (fewer loop-condition
    round trips, on a GPU one host synchronisation per iteration): steps 2.. of an iteration are
    gated by the inner condition re-evaluated before each (``control(s, p, ok)`` leaves the state
    bitwise unchanged where ``ok`` is False), so the sequence of steps, and where the loop stops,
    is the same as with ``unroll=1``.
    """

    def inner_cond(c):
        st, i = c
        return running(st) & (i < max_steps) & ~pending(st)

    def inner_body(c):
        st, i = control(c[0], p)[0], c[1] + 1
        for _ in range(unroll - 1):
            ok = inner_cond((st, i))
            st, i = control(st, p, ok)[0], i + ok.astype(i.dtype)
        return st, i

    def outer_cond(c):
        return running(c[0]) & (c[1] < max_steps)

    def outer_body(c):
        st, i = c
        st = jax.lax.cond(pending(st), start, lambda a, b: a, st, p)
        # every control step runs in the inner loop's body (one compiled computation), so a
        # lane's arithmetic does not depend on when other lanes end their trials
        return jax.lax.while_loop(inner_cond, inner_body, (st, i))

    return jax.lax.while_loop(outer_cond, outer_body, (s, jnp.asarray(0, I32)))[0]


def default_unroll(kinematic: bool = True) -> int:
    """Control steps per inner loop iteration: ``LMNAV_UNROLL`` if set, else 1 on the CPU (no
    per-iteration synchronisation there) and for an MJX body (a ~1 ms step: nothing to amortise),
    and :data:`GPU_UNROLL` for the kinematic step on a GPU."""
    env = os.environ.get("LMNAV_UNROLL", "").strip()
    if env:
        return max(1, int(env))
    return GPU_UNROLL if kinematic and jax.default_backend() != "cpu" else 1


# Measured on an H100 (docs/benchmarks_latency.md, 2026-12-22): the kinematic Exp. 1 statistics
# call (command buffers on) ran 123.0 s at 1 step per iteration and 95.2 s at 4 (compile 16.3 s ->
# 53.8 s), with trials.csv and tests.csv byte-identical.
GPU_UNROLL = 4
