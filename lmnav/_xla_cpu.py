"""XLA:CPU settings for lmnav's control loop (speed only).

1. Threefry lowering (bit-identical numbers).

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

2. Compile options. :func:`compile` compiles a ``jax.jit(...).lower(...)`` result with
:data:`CPU_COMPILE_OPTIONS` when the target is the CPU. The options are per compilation (nothing
global changes); a jaxlib that does not know them gets a plain compile (and
:func:`layout_independent` then returns False). Set ``LMNAV_PLAIN_COMPILE=1`` to turn them off.

* ``xla_cpu_use_fusion_emitters: False`` (reproducibility). XLA:CPU's newer fusion emitters
  vectorise a fused loop over the flattened array and compute its tail (the elements after the
  last full vector) with code that rounds differently from the vector body. A lane's numbers
  then depended on where it sat in the batch: on the 2-core AVX-512 CPU, one Exp. 2 seed gave
  one result in lanes 0-47 of a 60-lane batch and another in lanes 48-59 or in any batch narrower
  than 16, and a learning run amplifies such last-bit differences into another trajectory
  (that seed hit the epoch cap in the 60-lane call and converged after 441 trials in a 3-lane
  batch). With the classic emitters a lane's arithmetic is the same at every batch width >= 2
  and every position (``tests/test_xla_cpu.py``), so a seed's result depends on its key only,
  not on the other seeds of the call. Measured cost per control step, Exp. 1/2/3 at 60 lanes:
  117.8/140.9/163.4 us against 108.6/120.7/147.0 us; at 2 lanes 12.2/13.4/12.9 against
  11.8/14.3/8.0 us. A batch of one lane is still compiled differently (see ``runner.bucket``).
* ``xla_cpu_experimental_ynn_fusion_type: ""`` (speed) switches off the YNNPACK fusions: they take
  the small (lanes x window) reductions of the RBF readout away from XLA's own fused loops, which
  on the 2-core CPU made the Exp. 1 step at 60 lanes 130 us instead of 92 us.

On the CPU, results are then a function of (key, device, these options): the same key gives the
same bits whatever else runs in its batch (width >= 2).

3. Host devices (speed). XLA:CPU runs one program on one thread, and a control step of a few
dozen lanes is too small for its intra-op threads to help. :func:`apply_host_devices` (called on
import of lmnav, before JAX starts its CPU backend) splits the CPU into
``--xla_force_host_platform_device_count=N`` devices, N = the cores this process may use (at most
:data:`MAX_HOST_DEVICES`), so that ``experiment.run_study`` can shard a study's lanes over them
(``runner.study_devices``: every device at least 2 lanes, so a lane's bits stay those of the
one-device run). Measured on the 2-core CPU, Exp. 1 at 60 lanes: 126 us per step on one device,
88 us on two. ``LMNAV_CPU_DEVICES=N`` sets N (1: off); an ``XLA_FLAGS`` that already names the
option wins; a process whose JAX backend started before lmnav was imported keeps one device.
"""

from __future__ import annotations

import os

import jax

CPU_COMPILE_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": "", "xla_cpu_use_fusion_emitters": False}
_done = False
_options_ok: bool | None = None


def compile(lowered, gpu_options: dict | None = None):
    """``lowered.compile()``, with :data:`CPU_COMPILE_OPTIONS` on CPU where the jaxlib knows them,
    and with ``gpu_options`` (``lmnav._xla_gpu.compile_options``) on a GPU."""
    global _options_ok
    if gpu_options and jax.default_backend() == "gpu":
        return lowered.compile(compiler_options=dict(gpu_options))
    if (jax.default_backend() == "cpu" and _options_ok is not False
            and os.environ.get("LMNAV_PLAIN_COMPILE", "") not in ("1", "true", "yes")):
        try:
            out = lowered.compile(compiler_options=CPU_COMPILE_OPTIONS)
            _options_ok = True
            return out
        except Exception as e:  # a jaxlib without the option: plain compile from now on
            if "compile option" not in str(e):
                raise
            _options_ok = False
    return lowered.compile()


def layout_independent() -> bool:
    """True once a CPU compilation has used :data:`CPU_COMPILE_OPTIONS` (lane results independent of
    the batch layout); False after a fallback to a plain compile or before any compilation."""
    return bool(_options_ok)


def _register_threefry_cpu_rule(name: str) -> bool:
    """Register JAX's lowering rule ``name`` for threefry2x32 on CPU; False if JAX lacks it."""
    try:
        from jax._src.interpreters import mlir
        from jax._src.random import threefry2x32 as tf

        mlir.register_lowering(tf.threefry2x32_p, getattr(tf, name), platform="cpu")
    except (ImportError, AttributeError):  # pragma: no cover - a JAX without these internals
        return False
    return True


def use_unrolled_threefry() -> bool:
    """Lower threefry2x32 unrolled on CPU from now on. Returns True if the rule is in place."""
    global _done
    # the unrolled rule is the one JAX registers for the other backends
    _done = _done or _register_threefry_cpu_rule("_threefry2x32_lowering_rule")
    return _done


def use_rolled_threefry() -> bool:
    """Restore JAX's rolled CPU lowering (for tests and comparisons)."""
    global _done
    ok = _register_threefry_cpu_rule("_threefry2x32_cpu_lowering_rule")
    _done = _done and not ok
    return ok


MAX_HOST_DEVICES = 8
_HOST_FLAG = "--xla_force_host_platform_device_count"


def host_device_count() -> int:
    """N of :func:`apply_host_devices`: ``LMNAV_CPU_DEVICES`` if set, else the usable cores (<= 8)."""
    env = os.environ.get("LMNAV_CPU_DEVICES", "").strip()
    if env:
        try:
            n = int(env)
        except ValueError:
            n = 0
        if not 1 <= n <= 1024:
            raise ValueError(f"LMNAV_CPU_DEVICES: must be an integer between 1 and 1024, got {env!r}")
        return n
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - platforms without sched_getaffinity
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_HOST_DEVICES))


def apply_host_devices() -> str:
    """Add ``--xla_force_host_platform_device_count=N`` to ``XLA_FLAGS`` (unless it names the option
    or N is 1); returns XLA_FLAGS. Effective only before JAX starts its CPU backend."""
    cur = os.environ.get("XLA_FLAGS", "")
    n = host_device_count()
    if n > 1 and _HOST_FLAG not in cur:
        os.environ["XLA_FLAGS"] = f"{cur} {_HOST_FLAG}={n}".strip()
    return os.environ.get("XLA_FLAGS", "")


if os.environ.get("LMNAV_ROLLED_THREEFRY", "") not in ("1", "true", "yes"):
    use_unrolled_threefry()
apply_host_devices()
