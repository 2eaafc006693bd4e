"""XLA:GPU settings for lmnav's control loop (speed, and run-to-run exactness for MJX).

A control step at a small batch is a few dozen tiny kernels; the GPU waits on launches, and
each iteration of the step's ``lax.while_loop`` copies its predicate to the host. XLA can record
the loop body, and with the ``WHILE`` / ``CONDITIONAL`` command types the whole loop (CUDA graph
conditional nodes), into command buffers (CUDA graphs), which launch as one.
:data:`GPU_FLAGS` are appended to ``XLA_FLAGS`` on import of lmnav unless ``XLA_FLAGS`` already
names the option (yours win) or ``LMNAV_GPU_FLAGS=0``; ``LMNAV_GPU_FLAGS="--flag=v ..."``
replaces them (this is applied before JAX starts its backend, so every CLI gets it). XLA:CPU ignores them. They change how kernels are launched, not what they compute
(``experiments.latency`` compares the final loop state bit for bit; docs/benchmarks_latency.md).

Per compilation, :func:`compile_options` gives the options that lmnav's runner compiles a control
loop chunk with on a GPU: :data:`COMMAND_BUFFERS` for the kinematic step, :data:`DETERMINISTIC` for
an MJX body.
Measured on an H100 (docs/benchmarks_latency.md): the kinematic Exp. 1 statistics call 138.3 s ->
123.0 s with ``trials.csv`` and ``tests.csv`` byte-identical; the MJX NIMM step 1,041 -> 1,188 us
(slower), so an MJX body gets no command-buffer change. It gets :data:`DETERMINISTIC` instead:
with XLA's defaults the MJX step is not run-to-run exact on a GPU (the kinematic step is).
"""

from __future__ import annotations

import os

# the candidate set (the whole control loop as one CUDA graph with conditional nodes) as global
# XLA_FLAGS; lmnav itself applies the same set per compile (COMMAND_BUFFERS below), so GPU_FLAGS stays empty:
# enable with LMNAV_GPU_FLAGS="$(python -c 'from lmnav import _xla_gpu; print(*_xla_gpu.CANDIDATE)')"
# XLA's default command types plus WHILE and CONDITIONAL, as an explicit list: jax 0.11.2 refuses
# "+WHILE" as a per-compile option ("not a valid enum value"; H100, 2026-12-22)
COMMAND_BUFFER_TYPES = "FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL"
CANDIDATE = (f"--xla_gpu_enable_command_buffer={COMMAND_BUFFER_TYPES}", "--xla_gpu_graph_min_graph_size=1")
GPU_FLAGS: tuple[str, ...] = ()
# the same set as per-compile options (what lmnav's runner uses for the kinematic step on a GPU)
COMMAND_BUFFERS = {"xla_gpu_enable_command_buffer": COMMAND_BUFFER_TYPES, "xla_gpu_graph_min_graph_size": 1}
_OFF = ("0", "off", "no", "false")


# an MJX step compiled with XLA's defaults is not run-to-run exact on a GPU (H100: the same
# executable on the same input gave other bits); these make it so, at 1,048 -> 1,589 us per step
DETERMINISTIC = {"xla_gpu_deterministic_ops": True}


def _off(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in _OFF


def compile_options(kinematic: bool) -> dict:
    """XLA:GPU compile options for a control loop chunk. The kinematic step: :data:`COMMAND_BUFFERS`
    (off with ``LMNAV_GPU_COMMAND_BUFFERS=0`` or where ``XLA_FLAGS`` names the option). An MJX
    body: :data:`DETERMINISTIC`, so that a run stays a function of its key (off with
    ``LMNAV_GPU_DETERMINISTIC=0``, or where ``XLA_FLAGS`` names it). The caller applies them
    only when compiling for a GPU."""
    flags = os.environ.get("XLA_FLAGS", "")
    if not kinematic:
        if _off("LMNAV_GPU_DETERMINISTIC") or "xla_gpu_deterministic_ops" in flags:
            return {}
        return dict(DETERMINISTIC)
    if _off("LMNAV_GPU_COMMAND_BUFFERS") or "xla_gpu_enable_command_buffer" in flags:
        return {}
    return dict(COMMAND_BUFFERS)


def flags() -> tuple[str, ...]:
    env = os.environ.get("LMNAV_GPU_FLAGS")
    if env is None:
        return GPU_FLAGS
    if env.strip() in ("0", "", "off", "no", "false"):
        return ()
    return tuple(env.split())


def apply() -> str:
    """Append :func:`flags` to ``XLA_FLAGS`` (those it does not already set); returns XLA_FLAGS."""
    cur = os.environ.get("XLA_FLAGS", "")
    add = [f for f in flags() if f.split("=", 1)[0] not in cur]
    if add:
        os.environ["XLA_FLAGS"] = " ".join([cur] + add).strip()
    return os.environ.get("XLA_FLAGS", "")


apply()
