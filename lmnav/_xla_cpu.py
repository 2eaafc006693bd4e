"""XLA:CPU lowering choice for JAX's Threefry hash (speed only; bit-identical numbers).

On CPU, JAX lowers ``threefry2x32`` (behind every ``jax.random`` draw with the default key
type) as a rolled 5-iteration ``fori_loop``, to save compile time. Inside lmnav's control step
that loop runs on a few dozen numbers per lane, and each of its iterations is a handful of tiny
kernels: measured on the 2-core CPU, Exp. 2 at 60 lanes, the draws cost 45 of 198 us per step.
JAX's own unrolled lowering (the one it uses on every other backend) computes the same hash,
the same 32-bit words, in one fused kernel.

:func:`use_unrolled_threefry` registers that unrolled lowering for the CPU platform. It changes
only how future compilations are lowered, never a random value (``tests/test_xla_cpu.py``
checks the Random123 known-answer vector and ``jax.random`` against the rolled lowering).
lmnav calls it on import; set ``LMNAV_ROLLED_THREEFRY=1`` to keep JAX's default. It relies on a
private JAX module: if that moves, it does nothing and returns False.
"""

from __future__ import annotations

import os

_done = False


def use_unrolled_threefry() -> bool:
    """Lower threefry2x32 unrolled on CPU from now on. Returns True if the rule is in place."""
    global _done
    if _done:
        return True
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as tf

        rule = tf._threefry2x32_lowering_rule  # the unrolled rule JAX registers for other backends
        mlir.register_lowering(tf.threefry2x32_p, rule, platform="cpu")
    except (ImportError, AttributeError):  # pragma: no cover - a JAX without these internals
        return False
    _done = True
    return True


def use_rolled_threefry() -> bool:
    """Restore JAX's rolled CPU lowering (for tests and comparisons)."""
    global _done
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as tf

        mlir.register_lowering(tf.threefry2x32_p, tf._threefry2x32_cpu_lowering_rule, platform="cpu")
    except (ImportError, AttributeError):  # pragma: no cover
        return False
    _done = False
    return True


if os.environ.get("LMNAV_ROLLED_THREEFRY", "") not in ("1", "true", "yes"):
    use_unrolled_threefry()
