"""The one chunked runner: a batch of lanes advanced in jitted chunks, with lane compaction.

Every multi-lane entry point goes through :func:`run`:

* ``experiment.run_study`` (statistics, ``experiments.ablations``, ``experiments.mjx_study``),
  on one device;
* ``sweep.sweep`` (hyperparameter sweeps), sharded over the lane axis of several devices;
* ``study.trace_lane`` (the bitwise re-run of one lane), which replays the width schedule of
  the main run (:func:`replay`) instead of compacting.

:class:`Executor` holds the jitted init/chunk/done functions of one static setting on one
device set (compiled once per batch width with :func:`lmnav._xla_cpu.compile`, so every caller
gets the same arithmetic); :func:`executor` caches them. Between chunks a selection function
``select(done, chunk_index) -> lane indices`` picks the lanes of the next chunk; the run ends
when every selected lane is done. :func:`compaction` (the default) lets finished lanes leave
the batch: the running lanes continue in a batch of the next power-of-two width
(:func:`bucket`), rounded up to a multiple of the device count. The widths follow from the
lanes' state at chunk boundaries only, so a resumed run replays the same schedule.

:class:`LaneResult` is the base of ``experiment.StudyResult`` and ``sweep.SweepResult``: the
per-lane arrays read from a final state by :func:`lane_fields`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Optional

import jax
import numpy as np

from lmnav import _xla_cpu, _xla_gpu, loop
from lmnav.config import ConfigError

HISTORY_FIELDS = ("steps", "reached", "test", "w1", "wa_absmax", "gated")


# --------------------------------------------------------------------------------------------
# Devices
# --------------------------------------------------------------------------------------------


def resolve_devices(devices=None) -> list:
    """None: all devices; a count n: the first n; else a device list (ConfigError if empty/out of range)."""
    if devices is None:
        return list(jax.devices())
    if isinstance(devices, (int, np.integer)) and not isinstance(devices, bool):
        avail = jax.devices()
        if not 1 <= devices <= len(avail):
            raise ConfigError(f"devices: must be between 1 and {len(avail)} (available), got {devices}")
        return list(avail[: int(devices)])
    out = list(devices)
    if not out:
        raise ConfigError("devices: empty device list")
    return out


def describe_devices(devs) -> str:
    d = devs[0]
    kind = getattr(d, "device_kind", d.platform)
    hosts = len({getattr(x, "process_index", 0) for x in devs})
    from lmnav.learner import window_kernel

    # a GPU run's numbers depend on whether the window is Pallas kernels (their readout sums in
    # another order), so the label that goes into every result file says so
    return f"{d.platform}:{kind}" + (f" x{len(devs)}" if len(devs) > 1 else "") + (
        f" on {hosts} hosts" if hosts > 1 else "") + (" +pallas-window" if window_kernel.enabled() else "")


# --------------------------------------------------------------------------------------------
# Lane selection (compaction)
# --------------------------------------------------------------------------------------------


def bucket(n: int, full: int) -> int:
    """Batch width for n running lanes: the next power of two, at least 2, at most the full width.

    On XLA:CPU, compiled with ``lmnav._xla_cpu.CPU_COMPILE_OPTIONS``, a lane's arithmetic is
    bit-identical at every batch width >= 2 and every position in the batch, but not at width 1
    (a batch of one is compiled differently), so never narrowing below 2 keeps each seed's
    result independent of the chunk size and of which seeds share its batch.
    """
    w = 2
    while w < n:
        w *= 2
    return min(w, full)


def compact_width(n_running: int, full: int, multiple: int = 1) -> int:
    """:func:`bucket` of the running lanes, rounded up to a multiple of ``multiple`` (the device count);
    with several devices at least 2 lanes each (a device's shard is a batch of its own, and a batch
    of one is compiled differently: see :func:`bucket`)."""
    w = bucket(max(n_running, 1), full)
    if multiple > 1:
        w = max(w, 2 * multiple)
    return min(-(-w // multiple) * multiple, full)


def study_devices(n_lanes: int, devices=None, layout_independent: bool = True) -> int:
    """How many devices a study of ``n_lanes`` lanes shards over: the available ones (or at most
    ``devices``), no more than ``n_lanes // 2`` (each device at least 2 lanes) and a divisor of
    ``n_lanes`` (no padding lanes, so a checkpoint holds the same lanes on any device count).
    A step whose lanes are not ``layout_independent`` (a physics body such as MJX: a lane's last
    bits depend on its batch width) gets one device unless ``devices`` asks for more, so that its
    results stay those of one device."""
    if devices is None and not layout_independent:
        return 1
    avail = len(jax.devices())
    if devices is not None:
        if isinstance(devices, bool) or not isinstance(devices, (int, np.integer)) or not 1 <= devices <= avail:
            raise ConfigError(f"devices: must be an integer between 1 and {avail} (available), got {devices!r}")
        avail = int(devices)
    n = max(1, min(avail, int(n_lanes) // 2))
    while n > 1 and n_lanes % n:
        n -= 1
    return n


def compaction(full: int, multiple: int = 1) -> Callable:
    """The default selection: every running lane, padded with finished ones to :func:`compact_width`,
    in lane order."""

    def select(done, _chunk):
        width = compact_width(int((~done).sum()), full, multiple)
        return np.sort(np.concatenate([np.flatnonzero(~done), np.flatnonzero(done)])[:width])

    return select


def every_lane(full: int) -> Callable:
    """The selection without compaction: every lane, every chunk."""
    return lambda done, _chunk: np.arange(full)


def replay(widths) -> Callable:
    """The selection of :func:`lmnav.study.trace_lane`: two copies of one lane (batched
    arithmetic) for as long as the main run's schedule ``widths`` (the width of each of its
    chunks) stayed >= 2, then the first copy alone (width 1) from the first chunk it ran at 1."""
    sched = [int(w) for w in widths]
    return lambda done, chunk: np.arange(1 if 1 in sched[: chunk + 1] else 2)


def take(tree, idx):
    return jax.tree_util.tree_map(lambda a: a[idx], tree)


def put(full, part, idx):
    return jax.tree_util.tree_map(lambda f, p: f.at[idx].set(p), full, part)


# --------------------------------------------------------------------------------------------
# Executor: placement, jitted init / chunk / done, host reads for one device set
# --------------------------------------------------------------------------------------------


class Executor:
    """Jitted init/chunk functions of one static setting on ``devs`` (compiled once per width).

    One device: the plain batched call (``loop.make_batch`` jitted). Several: a 1-D ``Mesh``
    with axis ``'lanes'``; the chunk is ``jax.shard_map``-ped over it, each device loops over its
    own lanes with no per-step collective, and gathers/scatters of compaction run jitted.
    """

    def __init__(self, static, devs, body=None, record_weights: bool = False):
        self.static, self.devs = static, list(devs)
        self.n = len(self.devs)
        self.compiled: dict[int, Any] = {}  # batch width -> compiled chunk
        # on a GPU: command buffers for the kinematic step (lmnav._xla_gpu.compile_options)
        from lmnav.envs.kinematic import KinematicBody

        self.gpu_options = _xla_gpu.compile_options(body is None or isinstance(body, KinematicBody))
        vinit, chunk, _ = loop.make_batch(static, body, record_weights)
        done = lambda s: loop.is_done(static, s)  # noqa: E731
        if self.n == 1:
            self.dev = self.devs[0]
            self.init = jax.jit(vinit)
            self.chunk = jax.jit(chunk)
            self.done_fn = jax.jit(done)
            return
        from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

        self.mesh = Mesh(np.array(self.devs), ("lanes",))
        self.lanes = NamedSharding(self.mesh, P("lanes"))
        self.repl = NamedSharding(self.mesh, P())
        local = jax.shard_map(chunk, mesh=self.mesh, in_specs=(P("lanes"), P("lanes"), P()),
                              out_specs=P("lanes"), check_vma=False)
        self.init = jax.jit(vinit, in_shardings=(self.lanes, self.lanes), out_shardings=self.lanes)
        self.chunk = jax.jit(local, in_shardings=(self.lanes, self.lanes, self.repl), out_shardings=self.lanes)
        self.done_fn = jax.jit(done, out_shardings=self.repl)
        self.take_fn = jax.jit(take, out_shardings=self.lanes)
        self.put_fn = jax.jit(put, out_shardings=self.lanes)
        self.read_fn = jax.jit(lambda t: t, out_shardings=self.repl)

    def place(self, tree):
        """``tree`` (host or device arrays with a leading lane axis) for this executor: as it is on
        one device, sharded over the lanes on several."""
        return tree if self.n == 1 else self.put_lanes(jax.device_get(tree))

    def put_lanes(self, tree):
        """Host arrays with a leading lane axis -> device arrays (sharded over lanes)."""
        if self.n == 1:
            return jax.device_put(tree, self.dev)

        def mk(x):
            x = np.asarray(x)
            return jax.make_array_from_callback(x.shape, self.lanes, lambda idx: x[idx])

        return jax.tree_util.tree_map(mk, tree)

    def put_repl(self, x):
        x = np.asarray(x)
        if self.n == 1:
            return jax.device_put(x, self.dev)
        return jax.make_array_from_callback(x.shape, self.repl, lambda idx: x[idx])

    def take(self, tree, idx):
        return take(tree, idx) if self.n == 1 else self.take_fn(tree, self.put_repl(idx))

    def put(self, full, part, idx):
        return put(full, part, idx) if self.n == 1 else self.put_fn(full, part, self.put_repl(idx))

    def read(self, tree):
        """Device tree -> numpy (through a fully replicated copy when sharded)."""
        if self.n > 1:
            tree = self.read_fn(tree)
        return jax.tree_util.tree_map(np.asarray, tree)

    def done(self, s) -> np.ndarray:
        return np.asarray(self.done_fn(s))

    def compiled_chunk(self, s, p, k):
        """The chunk compiled for the batch width of ``s`` (once per width)."""
        w = int(s.task.epoch.shape[0])
        if w not in self.compiled:
            self.compiled[w] = self.compile(self.chunk.lower(s, p, k))
        return self.compiled[w]

    def compile(self, lowered):
        """Compile a lowered chunk of this executor with lmnav's options for the backend."""
        return _xla_cpu.compile(lowered, self.gpu_options)


_EXEC_CACHE: dict = {}
_EXEC_CACHE_SIZE = 4


def executor(static, devices=None, body=None, record_weights: bool = False) -> Executor:
    """An :class:`Executor`, cached per (static, devices, record_weights) when no body is given:
    repeated runs of one task compile once."""
    devs = resolve_devices(devices)
    if body is not None:
        return Executor(static, devs, body, record_weights)
    key = (static, tuple(devs), bool(record_weights))
    ex = _EXEC_CACHE.pop(key, None) or Executor(static, devs, None, record_weights)
    _EXEC_CACHE[key] = ex  # most recent last
    while len(_EXEC_CACHE) > _EXEC_CACHE_SIZE:
        _EXEC_CACHE.pop(next(iter(_EXEC_CACHE)))
    return ex


# --------------------------------------------------------------------------------------------
# The chunked run
# --------------------------------------------------------------------------------------------


def progress_summary(task, done, static, n_lanes: Optional[int] = None) -> dict:
    """The progress of the first ``n_lanes`` lanes (host ``task`` arrays and ``done`` mask)."""
    n = len(done) if n_lanes is None else n_lanes
    ep = np.asarray(task.epoch)[:n] - static.first_epoch
    return dict(trials_min=int(ep.min()), trials_median=float(np.median(ep)), trials_max=int(ep.max()),
                converged=int(np.asarray(task.converged)[:n].sum()), done=int(done[:n].sum()), total=int(n),
                steps=int(np.asarray(task.total_steps)[:n].max()))


@dataclass
class Run:
    state: Any  # the final batched LoopState (every lane, padding included)
    wall_s: float  # run time, compiles excluded
    compile_s: float  # init + every compile (the first width before timing, narrower ones in the loop)
    chunks: int
    widths: list  # batch width of each chunk, in order
    stopped: bool  # on_chunk asked to stop before every selected lane was done


def run(ex: Executor, keys, params, chunk_steps: int, *, state=None, select: Optional[Callable] = None,
        n_lanes: Optional[int] = None, progress: Optional[Callable[[dict], None]] = None,
        on_chunk: Optional[Callable] = None) -> Run:
    """Advance the lanes (``state``, else ``ex.init(keys, params)``) in chunks of ``chunk_steps``
    control steps until every lane that ``select`` picks is done.

    ``select(done, chunk_index)`` -> lane indices of the next chunk (default :func:`compaction`).
    ``progress(summary)`` after every chunk (:func:`progress_summary` of the first ``n_lanes``
    lanes plus ``elapsed_s`` and ``width``); then ``on_chunk(full_state)``, which may save a
    checkpoint and return True to stop.
    """
    t0 = time.perf_counter()
    full = ex.init(keys, params) if state is None else state
    B = int(full.task.epoch.shape[0])
    select = select or compaction(B, ex.n)
    k = ex.put_repl(np.asarray(chunk_steps, np.int32))

    def lanes(idx):  # (state, params) of the chunk's lanes; the whole batch without a gather
        if len(idx) == B:
            return full, params
        return ex.take(full, idx), ex.take(params, idx)

    done = ex.done(full)
    idx = select(done, 0)
    if not done[idx].all():
        ex.compiled_chunk(*lanes(idx), k)  # compile before timing
    jax.block_until_ready(full.task.epoch)
    compile_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    in_loop_compile, widths, stopped = 0.0, [], False
    while not done[idx].all():
        s, p = lanes(idx)
        tc = time.perf_counter()
        fn = ex.compiled_chunk(s, p, k)
        in_loop_compile += time.perf_counter() - tc
        part = fn(s, p, k)
        full = part if len(idx) == B else ex.put(full, part, idx)
        widths.append(len(idx))
        jax.block_until_ready(full.task.epoch)
        done = ex.done(full)
        if progress is not None:
            summ = progress_summary(ex.read(full.task), done, ex.static, n_lanes)
            progress({**summ, "elapsed_s": time.perf_counter() - t1, "width": len(idx)})
        if on_chunk is not None and on_chunk(full):
            stopped = True
            break
        idx = select(done, len(widths))
    jax.block_until_ready(full.task.epoch)
    wall = time.perf_counter() - t1 - in_loop_compile
    return Run(full, wall, compile_s + in_loop_compile, len(widths), widths, stopped)


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------


@dataclass(kw_only=True)
class LaneResult:
    """Per-lane results of a chunked run, in lane order (the base of StudyResult and SweepResult).

    ``converged`` excludes diverged lanes; ``epochs`` counts trials from ``first_epoch``;
    ``weights`` (lanes, 2, N) are the final critic/actor weights; ``history`` {name: (lanes, cap)}
    the per-trial summaries (``wa``: actor weights per trial, trace runs only).
    """

    converged: np.ndarray
    diverged: np.ndarray
    epochs: np.ndarray
    total_steps: np.ndarray
    w1: np.ndarray
    weights: np.ndarray
    history: dict
    wall_s: float
    compile_s: float
    device: str


def lane_fields(ex: Executor, state, n_lanes: Optional[int] = None) -> tuple[dict, np.ndarray]:
    """(the :class:`LaneResult` array fields, the raw trial counts) of the first ``n_lanes``
    lanes of a final state: the one place that reads results out of a LoopState."""
    t, a = state.task, state.agent
    got = ex.read((t.trials, t.converged, t.diverged, t.epoch, t.total_steps, a.ico.w1, a.w, state.hist))
    trials, conv, div, epoch, steps, w1, w, hist = jax.tree_util.tree_map(lambda x: x[:n_lanes], got)
    history = {k: getattr(hist, k) for k in HISTORY_FIELDS}
    if hist.wa.shape[-1]:
        history["wa"] = hist.wa
    fields = dict(converged=conv & ~div, diverged=div, epochs=epoch - ex.static.first_epoch, total_steps=steps,
                  w1=w1, weights=w, history=history)
    return fields, trials
