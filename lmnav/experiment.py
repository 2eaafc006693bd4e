"""A multi-run study: every (condition, seed) pair of a config in one batched, jitted call.

``prepare(cfg, seeds)`` builds the lane batch: the static settings shared by all conditions,
stacked traced Params (one row per lane) and one PRNG key per lane. Seed i uses the same key in
every condition (common random numbers: a paired comparison of the conditions).

``run_study(cfg, ...)`` advances the batch in jitted chunks of ``chunk_steps`` control steps
(one compile, many calls) until every lane has converged, hit the epoch cap or diverged, and
returns a :class:`StudyResult` with per-lane trials to convergence (None when censored).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from lmnav import loop, runner
from lmnav.config import Config, ConfigError, apply_overrides
from lmnav.envs import physics as physics_registry
from lmnav.params import Params, Static, params_from_config, static_from_config
from lmnav.runner import LaneResult


@dataclass
class Batch:
    static: Static
    params: Params  # leaves of shape (B,)
    keys: jnp.ndarray  # (B, 2) uint32
    conditions: list[str]  # per lane
    seeds: list[int]  # per lane
    condition_names: list[str]


@dataclass(kw_only=True)
class StudyResult(LaneResult):
    """Per-lane results of a study (the arrays of :class:`lmnav.runner.LaneResult`) and its lanes."""

    experiment: str
    physics: str
    conditions: list[str]
    seeds: list[int]
    condition_names: list[str]
    trials: list[Optional[int]]  # per lane: "Epochs Number" or None (censored / diverged)
    extra: dict = field(default_factory=dict)

    def lanes_of(self, condition: str) -> list[int]:
        return [i for i, c in enumerate(self.conditions) if c == condition]


def condition_configs(cfg: Config) -> list[tuple[str, Config]]:
    out = []
    for name, ov in cfg.conditions:
        c = apply_overrides(cfg, [f"{k}={_yaml(v)}" for k, v in ov]) if ov else cfg
        out.append((name, c))
    return out


def _yaml(v) -> str:
    import yaml

    return yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()


def _concat_params(ps: list[Params]) -> Params:
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *ps)


def seed_keys(seed: int, n: int, first: int = 0) -> jnp.ndarray:
    """Keys of seeds ``first .. first + n - 1``: fold_in(PRNGKey(seed), i) (only those n are built)."""
    if not 0 <= first and first + n <= 2**31 - 1:
        raise ConfigError(f"seeds: seed numbers must lie in 0..{2**31 - 2}, got {first}..{first + n - 1}")
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(first, first + n))


# --------------------------------------------------------------------------------------------
# Resource bound: every entry point that builds lanes (prepare, sweep.plan) asks check_lanes first
# --------------------------------------------------------------------------------------------

MAX_LANES = 1 << 20  # hard cap on the lanes of one batched call, whatever the memory
MEMORY_FACTOR = 4  # live copies of the batched state in a chunked run (full, taken part, chunk out, put)


def _tree_bytes(tree) -> int:
    return int(sum(int(np.prod(leaf.shape, dtype=np.int64)) * np.dtype(leaf.dtype).itemsize
                   for leaf in jax.tree_util.tree_leaves(tree)))


_LANE_BYTES: dict = {}


def lane_bytes(static: Static, params_row: Params, body=None) -> int:
    """Bytes of one lane's loop state + params + key, from ``jax.eval_shape`` of the vmapped init
    on a batch of one (nothing is allocated). Cached per static setting (kinematic body)."""
    key = static if body is None else None
    if key is not None and key in _LANE_BYTES:
        return _LANE_BYTES[key]
    sds = lambda x: jax.ShapeDtypeStruct((1,) + jnp.shape(x), jnp.asarray(x).dtype)  # noqa: E731
    ps = jax.tree_util.tree_map(sds, params_row)
    vinit = loop.make_batch(static, body)[0]
    state = jax.eval_shape(vinit, jax.ShapeDtypeStruct((1, 2), jnp.uint32), ps)
    n = _tree_bytes(state) + _tree_bytes(ps) + 8
    if key is not None:
        _LANE_BYTES[key] = n
    return n


def available_memory(n_devices: int = 1) -> Optional[int]:
    """Bytes free for new arrays: host RAM (MemAvailable, within a cgroup limit) on CPU, else the
    free memory of the first ``n_devices`` accelerators; None when unknown."""
    dev = jax.local_devices()
    if dev and dev[0].platform != "cpu":
        free = 0
        for d in dev[:max(1, n_devices)]:
            try:
                st = d.memory_stats() or {}
            except Exception:  # noqa: BLE001 - a backend without memory stats
                return None
            if "bytes_limit" not in st:
                return None
            free += int(st["bytes_limit"]) - int(st.get("bytes_in_use", 0))
        return free
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
    except OSError:
        pass
    try:  # a container's cgroup (v2) limit
        lim = open("/sys/fs/cgroup/memory.max").read().strip()
        cur = int(open("/sys/fs/cgroup/memory.current").read().strip())
        if lim != "max":
            free = int(lim) - cur
            avail = free if avail is None else min(avail, free)
    except (OSError, ValueError):
        pass
    return avail


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"


def check_lanes(n_lanes: int, static: Static, params_row: Params, what: str = "--seeds", body=None,
                n_devices: int = 1) -> None:
    """THE resource check before anything is allocated for ``n_lanes`` lanes: refuse (ConfigError,
    exit 2 in the CLIs) above :data:`MAX_LANES`, or when MEMORY_FACTOR x the per-lane bytes
    (:func:`lane_bytes`) times the lanes exceeds the memory available now."""
    n_lanes = int(n_lanes)
    if n_lanes > MAX_LANES:
        raise ConfigError(f"{what}: {n_lanes:,} lanes is more than the cap of {MAX_LANES:,} lanes per batched call "
                          "(split the study, e.g. experiments.ablations --seed-range)")
    per = lane_bytes(static, params_row, body)
    need = MEMORY_FACTOR * per * n_lanes
    avail = available_memory(n_devices)
    if avail is not None and need > avail:
        raise ConfigError(f"{what}: {n_lanes:,} lanes need about {_gib(need)} ({MEMORY_FACTOR} x {per / 1024:.0f} KiB "
                          f"per lane), more than the {_gib(avail)} available; use fewer seeds / a smaller grid")


def prepare(cfg: Config, seeds: Optional[int] = None, seed: int = 0, conditions: Optional[list[str]] = None,
            first_seed: int = 0) -> Batch:
    """The lane batch of ``cfg``: every condition x seeds ``first_seed .. first_seed + seeds - 1``
    (seed i's key is fold_in(PRNGKey(seed), i), so a range of seeds can run as its own batch)."""
    n = seeds or cfg.seeds
    cc = condition_configs(cfg)
    if conditions:
        unknown = [c for c in conditions if c not in dict(cc)]
        if unknown:
            raise ConfigError(f"--condition: unknown {unknown} (have: {[c for c, _ in cc]})")
        cc = [(c, k) for c, k in cc if c in conditions]
    static = static_from_config(cc[0][1])
    for name, c in cc[1:]:
        if static_from_config(c) != static:
            raise ConfigError(f"conditions.{name}: changes a static setting; conditions may only change traced values")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1 or first_seed < 0:
        raise ConfigError(f"seeds: must be a whole number >= 1, got {n!r}")
    check_lanes(n * len(cc), static, params_from_config(cc[0][1]), "--seeds")
    ps, conds, sds = [], [], []
    keys = seed_keys(seed, n, first_seed)
    for name, c in cc:
        p = params_from_config(c)  # one row per condition, repeated for its n seeds
        ps.append(jax.tree_util.tree_map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n,) + jnp.shape(x)), p))
        conds.extend([name] * n)
        sds.extend(range(first_seed, first_seed + n))
    all_keys = jnp.concatenate([keys] * len(cc))
    return Batch(static, _concat_params(ps), all_keys, conds, sds, [c for c, _ in cc])


def concat_batches(batches: list[Batch]) -> Batch:
    """One batch from several with the same static settings (e.g. ablation variants that change
    only traced values); condition names must differ between the parts."""
    static = batches[0].static
    for b in batches[1:]:
        if b.static != static:
            raise ConfigError("concat_batches: the batches differ in a static setting")
    names = [n for b in batches for n in b.condition_names]
    if len(set(names)) != len(names):
        raise ConfigError(f"concat_batches: repeated condition names {names}")
    return Batch(static, _concat_params([b.params for b in batches]), jnp.concatenate([b.keys for b in batches]),
                 [c for b in batches for c in b.conditions], [s for b in batches for s in b.seeds], names)


def lane_after(batch: Batch, seed_lane: int, width: int, pos: int, steps: int) -> loop.LoopState:
    """The state of lane ``seed_lane`` of ``batch`` after ``steps`` control steps, run at position
    ``pos`` of a ``width``-lane batch whose other lanes hold the following lanes (cyclically):
    the probe behind the batch-layout checks (``experiments.layout_check``, tests/test_xla_cpu.py)."""
    lanes = [(seed_lane + 1 + i) % batch.keys.shape[0] for i in range(width)]
    lanes[pos] = seed_lane
    idx = np.asarray(lanes)
    p = runner.take(batch.params, idx)
    ex = runner.executor(batch.static, 1)
    s = ex.init(batch.keys[idx], p)
    k = jnp.asarray(steps, jnp.int32)
    s = ex.compiled_chunk(s, p, k)(s, p, k)
    return jax.tree_util.tree_map(lambda a: np.asarray(a[pos]), s)


def device_name() -> str:
    d = jax.devices()[0]
    kind = getattr(d, "device_kind", d.platform)
    return f"{d.platform}:{kind}" + (f" x{jax.device_count()}" if jax.device_count() > 1 else "")


def run_study(cfg: Config, seeds: Optional[int] = None, seed: int = 0, physics: str = physics_registry.DEFAULT,
              chunk_steps: int = 100_000, progress: Optional[Callable[[dict], None]] = None,
              state=None, on_chunk: Optional[Callable] = None, conditions=None, body=None,
              record_weights: bool = False, compact: bool = True, first_seed: int = 0,
              batch: Optional[Batch] = None, devices: Optional[int] = None) -> StudyResult:
    """Run every (condition, seed) lane of ``cfg`` to completion through the chunked runner
    (:func:`lmnav.runner.run`), its lanes sharded over :func:`lmnav.runner.study_devices` devices
    (``devices``: at most that many; 1: one device). On the CPU a kinematic lane's result is bitwise
    the same on any device count (every device runs at least 2 lanes: ``lmnav._xla_cpu``). A physics
    ``body`` (MJX) runs on one device unless ``devices`` is given: its lanes' last bits depend on the
    batch width, so sharding would change its statistics.

    The batch advances in jitted chunks of ``chunk_steps`` control steps. With ``compact`` the
    lanes that have finished leave the batch between chunks (:func:`lmnav.runner.compaction`).

    progress(summary) is called after every chunk; on_chunk(full_state) may save a checkpoint
    and return True to stop early (the result then covers the lanes as they are).
    ``batch`` (from :func:`prepare` / :func:`concat_batches`) replaces the config's own lanes.
    ``wall_s`` is the run time without compiles; ``compile_s`` counts every compile.
    """
    if batch is None:
        batch = prepare(cfg, seeds, seed, conditions, first_seed)
    body = physics_registry.body_unless_default(batch.static, physics, body)
    B = int(batch.keys.shape[0])
    if body is not None and state is None:  # a physics body enlarges the state: check with it
        check_lanes(B, batch.static, jax.tree_util.tree_map(lambda a: a[0], batch.params), "--seeds", body=body)
    n_dev = runner.study_devices(B, devices, layout_independent=body is None)
    ex = runner.executor(batch.static, n_dev, body, record_weights)
    state = None if state is None else ex.place(state)  # a restored state, sharded like the lanes
    r = runner.run(ex, ex.place(batch.keys), ex.place(batch.params), chunk_steps, state=state, progress=progress, on_chunk=on_chunk,
                   select=None if compact else runner.every_lane(B))
    res = collect(cfg, batch, ex, r, physics)
    res.extra["stopped_early"] = r.stopped
    res.extra["seed"] = seed
    res.extra["state"] = r.state
    res.extra["widths_compiled"] = sorted(set(r.widths))
    return res


def collect(cfg: Config, batch: Batch, ex: runner.Executor, r: runner.Run, physics: str) -> StudyResult:
    fields, trials = runner.lane_fields(ex, r.state)
    return StudyResult(
        experiment=cfg.name, physics=physics, conditions=batch.conditions, seeds=batch.seeds,
        condition_names=batch.condition_names,
        trials=[int(t) if c else None for t, c in zip(trials, fields["converged"])], **fields,
        wall_s=r.wall_s, compile_s=r.compile_s, device=runner.describe_devices(ex.devs))
