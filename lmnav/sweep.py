"""Hyperparameter sweeps: every (configuration, seed) pair in ONE batched, jitted call.

A sweep varies *traced* parameters only (``lmnav.params.TRACED``: learning rates, exploration and
ICO constants, reward radius, ...): these are float32 leaves of :class:`lmnav.params.Params`, so
configurations become lanes of the same batch as seeds and one compiled program evaluates them
all. Static settings (grid sizes, loop lengths, switches that pick code paths) cannot be swept;
fix them for the whole sweep with ``apply_overrides`` / ``--set`` instead.

Specs
-----
* ``parse_grid("exploration.zeta=0.1:1.0:5")``: START:STOP:NUM, an inclusive linspace;
  ``parse_grid("ico.mu=0.1,0.3,0.9")``: a list; a single value is a list of one. Short names:
  ``zeta``, ``mu``, ``eta`` (actor_lr), ``lambda`` (critic_lr), ``predictive_range``,
  ``reflex_range``. :class:`Grid` is the cartesian product of such axes (last key fastest).
* ``sample(n, {"zeta": (0.1, 1.0), "mu": (0.1, 0.9)}, seed)``: n uniform random configurations.
* an explicit list of configurations: ``[{"zeta": 0.2, "mu": 0.4}, {"zeta": 0.5, "mu": 0.1}]``.

Every problem raises :class:`lmnav.config.ConfigError` naming the key: an unknown parameter, a
static one, an empty list, NUM < 1, a non-numeric value, or a value the config rejects
(``exploration.zeta: must be >= 0.0``).

Lanes, keys and sharding
------------------------
Lane ``g * seeds + i`` is configuration ``g`` (conditions outer, sweep points inner), seed ``i``;
its PRNG key is ``experiment.seed_keys(seed, seeds)[i]``, the key a plain run of seed ``i`` uses
(common random numbers across configurations, as across conditions in ``experiment.prepare``).

The sweep runs through the one chunked runner (``lmnav.runner.run``, as ``experiment.run_study``).
The lane axis is sharded over all local devices (or ``devices=``): a 1-D ``Mesh`` with axis
``'lanes'`` and ``NamedSharding(mesh, PartitionSpec('lanes'))`` on the leading axis of every leaf.
The batch is padded to a multiple of the device count (padding lanes copy lane 0 and are dropped
from the results). The chunk is ``jax.shard_map``-ped and jitted with those in/out shardings: each
device loops over its own lanes until they are done, with no per-step cross-device collective.
Between chunks finished lanes leave the batch (``compact``, as in ``experiment.run_study``); the
width stays a multiple of the device count. With one device the sweep is the plain batched call
(``loop.make_batch`` jitted). The compiled chunks are cached per (static settings, devices)
(``runner.executor``), so further sweeps of the same task (other keys, values, seeds) do
not compile again.

Floating point: a lane's trajectory is independent of the other lanes, but XLA may vectorise
differently for different (per-device) batch widths, so final weights may differ at ~1e-6 from a
run with another width. ``tests/test_sweep.py`` therefore asserts trial-level equality (trials,
steps and phases reached per trial) and allclose weights against separate runs and against the
sharded run. On the CPU, compiled with ``lmnav._xla_cpu.CPU_COMPILE_OPTIONS``, a lane's arithmetic
is in fact bit-identical at every width >= 2 (``tests/test_xla_cpu.py``).

Multi-host: call ``jax.distributed.initialize()`` before the sweep in every process; then
``jax.devices()`` spans the hosts and every process runs the same ``sweep`` call. The global input
arrays are built with ``jax.make_array_from_callback`` from the (identical) host data, lane
compaction runs in jitted gathers, and the host only ever reads fully replicated copies, so the
code makes no single-host assumption. It has, however, only been exercised on one host (several
CPU devices via ``--xla_force_host_platform_device_count``), never across hosts.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence, Union

import jax
import numpy as np

from lmnav import experiment, runner
from lmnav.config import Config, ConfigError, apply_overrides
from lmnav.params import ALIASES, TRACED, Params, params_from_config, static_from_config
from lmnav.runner import LaneResult, describe_devices

__all__ = [
    "SHORT_NAMES",
    "Grid",
    "Configs",
    "Plan",
    "SweepResult",
    "resolve_key",
    "parse_grid",
    "grid",
    "sample",
    "configurations",
    "plan",
    "sweep",
    "plot_heatmap",
    "describe_devices",
]

# short names accepted in specs (the docs' symbols and the ICO ranges)
SHORT_NAMES = {**ALIASES, "predictive_range": "ico.predictive_range", "reflex_range": "ico.reflex_range"}
_LABELS = {"exploration.zeta": "ζ (exploration.zeta)", "ico.mu": "μ (ico.mu)",
           "learning.actor_lr": "η (learning.actor_lr)", "learning.critic_lr": "λ (learning.critic_lr)",
           "ico.predictive_range": "predictive range P", "ico.reflex_range": "reflex range R"}
_VALUE_LABELS = {"mean": "mean trials to convergence", "median": "median trials to convergence",
                 "converged_fraction": "converged fraction", "sd": "sd of trials (ddof=0)",
                 "w1_mean": "mean final w1", "diverged": "diverged runs"}
_META_KEYS = {"name", "description", "seeds", "conditions", "paper", "authors"}


def _traced_list() -> str:
    return ", ".join(sorted(TRACED))


# --------------------------------------------------------------------------------------------
# Keys
# --------------------------------------------------------------------------------------------


def _schema_type(path: str):
    """The schema type at a dotted config path, or None if the path does not exist."""
    tp: Any = Config
    for part in path.split("."):
        if typing.get_origin(tp) in (typing.Union, types.UnionType):
            tp = [a for a in typing.get_args(tp) if a is not type(None)][0]
        if dataclasses.is_dataclass(tp):
            hints = typing.get_type_hints(tp)
            if part not in hints:
                return None
            tp = hints[part]
        elif typing.get_origin(tp) is tuple:
            if not part.isdigit():
                return None
            args = typing.get_args(tp)
            if len(args) == 2 and args[1] is Ellipsis:
                tp = args[0]
            elif int(part) < len(args):
                tp = args[int(part)]
            else:
                return None
        else:
            return None
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        tp = [a for a in typing.get_args(tp) if a is not type(None)][0]
    return tp


def resolve_key(key: str) -> str:
    """The canonical dotted key of a sweepable parameter (aliases resolved); ConfigError otherwise."""
    raw = str(key).strip()
    k = SHORT_NAMES.get(raw, raw)
    k = re.sub(r"\[(\d+)\]", r".\1", k)  # inputs[0].bases -> inputs.0.bases
    if k in TRACED:
        return k
    if not k:
        raise ConfigError("sweep: empty parameter name")
    if k.split(".")[0] in _META_KEYS and _schema_type(k) is not None:
        raise ConfigError(f"{raw} is not a model parameter and cannot be swept (seeds and conditions are "
                          f"arguments of the sweep); traced parameters: {_traced_list()}")
    if _schema_type(k) is not None:
        raise ConfigError(f"{raw} is a static setting (it fixes shapes or loop lengths) and cannot be swept; "
                          f"traced parameters: {_traced_list()}")
    raise ConfigError(f"{raw}: unknown parameter (short names: {', '.join(sorted(SHORT_NAMES))}; "
                      f"traced parameters: {_traced_list()})")


def _is_switch(key: str) -> bool:
    return _schema_type(key) is bool


def _number(key: str, v) -> float:
    """A finite float (a switch takes 0/1 or true/false)."""
    if isinstance(v, str):
        s = v.strip()
        if _is_switch(key) and s.lower() in ("true", "false"):
            return 1.0 if s.lower() == "true" else 0.0
        try:
            f = float(s)
        except ValueError:
            raise ConfigError(f"{key}: expected a number, got {v!r}") from None
    elif isinstance(v, (bool, np.bool_)):
        f = float(v)
    elif isinstance(v, (int, float, np.integer, np.floating)):
        f = float(v)
    else:
        raise ConfigError(f"{key}: expected a number, got {type(v).__name__} {v!r}")
    if not math.isfinite(f):
        raise ConfigError(f"{key}: values must be finite, got {v!r}")
    if _is_switch(key) and f not in (0.0, 1.0):
        raise ConfigError(f"{key}: a switch takes 0/1 or true/false, got {v!r}")
    return f


def _clean(f: float) -> float:
    """Drop linspace noise (0.30000000000000004 -> 0.3)."""
    return float(f"{f:.12g}")


def _parse_values(key: str, rhs) -> tuple[float, ...]:
    if isinstance(rhs, str):
        s = rhs.strip()
        if not s:
            raise ConfigError(f"{key}: empty range (no values)")
        if ":" in s:
            parts = [p.strip() for p in s.split(":")]
            if len(parts) != 3 or not all(parts):
                raise ConfigError(f"{key}: expected START:STOP:NUM, got {s!r}")
            start, stop = _number(key, parts[0]), _number(key, parts[1])
            try:
                num = int(parts[2])
            except ValueError:
                raise ConfigError(f"{key}: NUM must be a whole number, got {parts[2]!r}") from None
            if num < 1:
                raise ConfigError(f"{key}: empty range (NUM must be >= 1, got {num})")
            if num > experiment.MAX_LANES:
                raise ConfigError(f"{key}: NUM {num:,} is more than the cap of {experiment.MAX_LANES:,} lanes")
            return tuple(_clean(v) for v in np.linspace(start, stop, num))
        items = [p.strip() for p in s.split(",")]
        if any(not p for p in items):
            raise ConfigError(f"{key}: empty value in list {s!r}")
        return tuple(_number(key, p) for p in items)
    if isinstance(rhs, (list, tuple, np.ndarray)):
        vals = tuple(_number(key, v) for v in list(rhs))
        if not vals:
            raise ConfigError(f"{key}: empty range (no values)")
        return vals
    return (_number(key, rhs),)


def parse_grid(spec: str) -> tuple[str, tuple[float, ...]]:
    """``"KEY=START:STOP:NUM"`` (inclusive linspace) or ``"KEY=V1,V2,..."`` -> (canonical key, values)."""
    if not isinstance(spec, str) or "=" not in spec:
        raise ConfigError(f"grid spec {spec!r}: expected KEY=START:STOP:NUM or KEY=V1,V2,...")
    key, rhs = spec.split("=", 1)
    k = resolve_key(key)
    return k, _parse_values(k, rhs)


# --------------------------------------------------------------------------------------------
# Sweep specifications
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Grid:
    """The cartesian product of (key, values) axes; the last key varies fastest."""

    axes: tuple[tuple[str, tuple[float, ...]], ...]

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for _, v in self.axes)

    def points(self) -> list[dict]:
        return [dict(zip(self.keys, combo)) for combo in itertools.product(*(v for _, v in self.axes))]

    def __len__(self) -> int:
        return int(np.prod(self.shape)) if self.axes else 0


@dataclass(frozen=True)
class Configs:
    """An explicit list of configurations (each a {canonical key: value} dict, same keys)."""

    keys: tuple[str, ...]
    items: tuple[tuple[tuple[str, float], ...], ...]
    source: str = "list"  # "list" or "sample"

    def points(self) -> list[dict]:
        return [dict(it) for it in self.items]

    def __len__(self) -> int:
        return len(self.items)


def grid(*specs, **axes) -> Grid:
    """A Grid from spec strings and/or keyword axes: ``grid("zeta=0.1:1:5", mu=[0.1, 0.5])``."""
    out: list[tuple[str, tuple[float, ...]]] = []
    for s in specs:
        if isinstance(s, Mapping):
            for k, v in s.items():
                kk = resolve_key(k)
                out.append((kk, _parse_values(kk, v)))
        else:
            out.append(parse_grid(s))
    for k, v in axes.items():
        kk = resolve_key(k)
        out.append((kk, _parse_values(kk, v)))
    if not out:
        raise ConfigError("sweep: empty grid (give at least one KEY=VALUES)")
    seen = set()
    for k, _ in out:
        if k in seen:
            raise ConfigError(f"{k}: given twice in the grid")
        seen.add(k)
    return Grid(tuple(out))


def sample(n: int, ranges: Mapping[str, tuple[float, float]], seed: int = 0) -> Configs:
    """n configurations drawn uniformly from [lo, hi] per key (numpy default_rng(seed))."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"sample: n must be a whole number >= 1, got {n!r}")
    if not ranges:
        raise ConfigError("sample: no parameter ranges given")
    if n > experiment.MAX_LANES:
        raise ConfigError(f"sample: {n:,} configurations is more than the cap of {experiment.MAX_LANES:,} lanes")
    keys, bounds = [], []
    for k, r in ranges.items():
        kk = resolve_key(k)
        if kk in keys:
            raise ConfigError(f"{kk}: given twice in the sample ranges")
        if isinstance(r, str):
            parts = [p.strip() for p in r.split(":")]
            if len(parts) != 2 or not all(parts):
                raise ConfigError(f"{kk}: expected LO:HI, got {r!r}")
            r = parts
        try:
            lo, hi = r
        except (TypeError, ValueError):
            raise ConfigError(f"{kk}: expected a (lo, hi) range, got {r!r}") from None
        lo, hi = _number(kk, lo), _number(kk, hi)
        if _is_switch(kk):
            raise ConfigError(f"{kk}: a switch cannot be sampled from a range; use a grid of 0,1")
        if not lo <= hi:
            raise ConfigError(f"{kk}: empty range (lo {lo} > hi {hi})")
        keys.append(kk)
        bounds.append((lo, hi))
    rng = np.random.default_rng(seed)
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    draws = lo + (hi - lo) * rng.random((int(n), len(keys)))
    items = tuple(tuple((k, _clean(float(v))) for k, v in zip(keys, row)) for row in draws)
    return Configs(tuple(keys), items, "sample")


def configurations(spec) -> Union[Grid, Configs]:
    """Normalise a sweep spec: a Grid/Configs, a spec string, a list of spec strings, a
    {key: values} dict (a grid) or a list of {key: value} dicts (explicit configurations)."""
    if isinstance(spec, (Grid, Configs)):
        if len(spec) == 0:
            raise ConfigError("sweep: no configurations")
        return spec
    if isinstance(spec, str):
        return grid(spec)
    if isinstance(spec, Mapping):
        return grid(spec)
    if isinstance(spec, (list, tuple)):
        if not spec:
            raise ConfigError("sweep: no configurations")
        if all(isinstance(s, str) for s in spec):
            return grid(*spec)
        if all(isinstance(s, Mapping) for s in spec):
            items, keys = [], None
            for i, d in enumerate(spec):
                row = []
                for k, v in d.items():
                    kk = resolve_key(k)
                    row.append((kk, _number(kk, v)))
                ks = tuple(k for k, _ in row)
                if len(set(ks)) != len(ks):
                    raise ConfigError(f"configuration {i}: a parameter is given twice ({', '.join(ks)})")
                if keys is None:
                    keys = ks
                elif set(ks) != set(keys):
                    raise ConfigError(f"configuration {i}: keys {sorted(ks)} differ from configuration 0's "
                                      f"{sorted(keys)}; every configuration must set the same parameters")
                row = sorted(row, key=lambda kv: keys.index(kv[0]))
                items.append(tuple(row))
            if not keys:
                raise ConfigError("configuration 0: sets no parameter")
            return Configs(keys, tuple(items), "list")
    raise ConfigError(f"sweep: cannot interpret {type(spec).__name__} {spec!r} as a grid or configurations")


# --------------------------------------------------------------------------------------------
# Planning: configurations -> lanes
# --------------------------------------------------------------------------------------------


def _override(key: str, v: float) -> str:
    if _is_switch(key):
        return f"{key}={'true' if v else 'false'}"
    return f"{key}={float(v)!r}"


@dataclass
class Plan:
    """The lane batch of a sweep (host data; nothing on a device yet)."""

    static: Any
    spec: Union[Grid, Configs]
    keys: tuple[str, ...]
    conditions: list[str]  # per configuration
    points: list[dict]  # per configuration: swept values
    seeds: int
    seed: int
    params: Params  # leaves (G,) per configuration
    lane_keys: np.ndarray  # (G * seeds, 2) uint32
    cfg: Config

    @property
    def n_configs(self) -> int:
        return len(self.points)

    @property
    def n_lanes(self) -> int:
        return self.n_configs * self.seeds

    def overrides(self, g: int) -> list[str]:
        return [_override(k, v) for k, v in self.points[g].items()]


def plan(cfg: Config, grid_or_configs, seeds: Optional[int] = None, seed: int = 0,
         condition: Union[None, str, Sequence[str]] = None) -> Plan:
    """Validate a sweep and build its per-configuration Params (raises ConfigError, runs nothing)."""
    spec = configurations(grid_or_configs)
    n = cfg.seeds if seeds is None else seeds
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"seeds: must be a whole number >= 1, got {seeds!r}")
    n = int(n)
    cc = experiment.condition_configs(cfg)
    names = [c for c, _ in cc]
    if condition is not None:
        want = [condition] if isinstance(condition, str) else list(condition)
        unknown = [c for c in want if c not in names]
        if unknown or not want:
            raise ConfigError(f"condition: unknown {unknown or want} (have: {', '.join(names)})")
        cc = [(c, k) for c, k in cc if c in want]
    static = static_from_config(cc[0][1])
    experiment.check_lanes(len(spec) * n * len(cc), static, params_from_config(cc[0][1]),
                           "sweep (configurations x seeds x conditions)")
    pts = spec.points()
    conds, points, ps = [], [], []
    for cname, ccfg in cc:
        if static_from_config(ccfg) != static:
            raise ConfigError(f"conditions.{cname}: changes a static setting; sweep one condition at a time")
        for pt in pts:
            c = apply_overrides(ccfg, [_override(k, v) for k, v in pt.items()])
            if static_from_config(c) != static:  # a traced value that also switches a code path
                raise ConfigError(f"{', '.join(pt)}: changes a static setting and cannot be swept (robot."
                                  f"contact_turn_rate, robot.speed_lag and robot.turn_lag switch their code path on when > 0, learning.sample_clip "
                                  f"when set: sweep them over values that are all > 0 / set, from a config where "
                                  f"they are)")
            ps.append(params_from_config(c))
            conds.append(cname)
            points.append(dict(pt))
    params = jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *ps)
    keys = np.asarray(experiment.seed_keys(seed, n))
    lane_keys = np.concatenate([keys] * len(points))
    return Plan(static, spec, spec.keys, conds, points, n, seed, params, lane_keys, cfg)


# --------------------------------------------------------------------------------------------
# Execution
# --------------------------------------------------------------------------------------------


@dataclass(kw_only=True)
class SweepResult(LaneResult):
    """Per-configuration statistics (``table``) and per-seed results (``per_seed``) of a sweep.

    Lane ``g * seeds + i`` = configuration ``g`` (row ``g`` of ``table``), seed ``i``. The arrays
    of :class:`lmnav.runner.LaneResult` and ``trials`` (-1 where censored) are in lane order.
    """

    experiment: str
    kind: str  # "grid", "list" or "sample"
    keys: tuple[str, ...]
    grid_shape: Optional[tuple[int, ...]]
    conditions: list[str]
    points: list[dict]
    seeds: int
    seed: int
    table: Any  # pandas.DataFrame
    per_seed: Any  # pandas.DataFrame
    trials: np.ndarray
    n_devices: int
    lanes: int
    padded_lanes: int
    lane_steps_per_s: float
    chunks: int
    widths: list[int]
    epoch_cap: int
    overrides: list[list[str]] = field(default_factory=list)  # per configuration, --set strings

    def lane(self, config: int, seed: int) -> int:
        return config * self.seeds + seed

    def metadata(self) -> dict:
        return dict(experiment=self.experiment, kind=self.kind, keys=list(self.keys),
                    grid_shape=list(self.grid_shape) if self.grid_shape else None,
                    conditions=sorted(set(self.conditions), key=self.conditions.index), seeds=self.seeds,
                    seed=self.seed, configurations=len(self.points), lanes=self.lanes,
                    padded_lanes=self.padded_lanes, device=self.device, n_devices=self.n_devices,
                    wall_s=self.wall_s, compile_s=self.compile_s, lane_steps_per_s=self.lane_steps_per_s,
                    total_lane_steps=int(self.total_steps.sum()), chunks=self.chunks, widths=self.widths,
                    epoch_cap=self.epoch_cap)

    def to_json(self) -> dict:
        return {"format": "lmnav-sweep-v1", "metadata": self.metadata(),
                "table": self.table.to_dict(orient="records"),
                "per_seed": self.per_seed.to_dict(orient="records"),
                "overrides": self.overrides}


def _tables(pl: Plan, trials, conv, div, epochs, w1):
    import pandas as pd

    rows, seeds_rows = [], []
    n = pl.seeds
    for g in range(pl.n_configs):
        sl = slice(g * n, (g + 1) * n)
        ok = conv[sl] & ~div[sl]
        t = trials[sl][ok].astype(np.float64)
        base = {"config": g, "condition": pl.conditions[g], **pl.points[g]}
        rows.append({**base, "n": n, "converged": int(ok.sum()), "converged_fraction": float(ok.mean()),
                     "mean": float(t.mean()) if t.size else math.nan,
                     "sd": float(t.std(ddof=0)) if t.size else math.nan,
                     "median": float(np.median(t)) if t.size else math.nan,
                     "min": float(t.min()) if t.size else math.nan,
                     "max": float(t.max()) if t.size else math.nan,
                     "w1_mean": float(np.mean(w1[sl])), "diverged": int(div[sl].sum()),
                     "epochs_mean": float(np.mean(epochs[sl]))})
        for i in range(n):
            L = g * n + i
            good = bool(conv[L] and not div[L])
            seeds_rows.append({**base, "seed": i, "trials": float(trials[L]) if good else math.nan,
                               "converged": good, "diverged": bool(div[L]), "epochs": int(epochs[L]),
                               "w1": float(w1[L])})
    return pd.DataFrame(rows), pd.DataFrame(seeds_rows)


def sweep(cfg: Config, grid_or_configs, seeds: Optional[int] = None, seed: int = 0,
          condition: Union[None, str, Sequence[str]] = None, chunk_steps: int = 100_000,
          progress: Optional[Callable[[dict], None]] = None, devices=None, compact: bool = True,
          body=None) -> SweepResult:
    """Evaluate every (configuration, seed) pair of a sweep in one batched call.

    ``grid_or_configs``: see :func:`configurations` (or a :class:`Plan` from :func:`plan`, whose
    seeds/seed/condition then apply). ``seeds``: seeds per configuration (default
    the config's). ``condition``: a condition name, a list of names, or None for all of the
    config's conditions (configurations = conditions x sweep points, conditions outer).
    ``devices``: None (all devices), a count (the first n) or a device list. ``compact``: drop
    finished lanes between chunks (widths are powers of two rounded up to the device count).
    ``progress(summary)`` is called after every chunk (the keys of ``runner.progress_summary``
    plus ``elapsed_s`` and ``width``). ``wall_s`` is the run time without compiles.
    """
    if isinstance(chunk_steps, bool) or not isinstance(chunk_steps, (int, np.integer)) or chunk_steps < 1:
        raise ConfigError(f"chunk_steps: must be a whole number >= 1, got {chunk_steps!r}")
    pl = grid_or_configs if isinstance(grid_or_configs, Plan) else plan(cfg, grid_or_configs, seeds, seed, condition)
    ex = runner.executor(pl.static, devices, body)
    B = pl.n_lanes
    Bp = -(-B // ex.n) * ex.n
    lane_cfg = np.repeat(np.arange(pl.n_configs), pl.seeds)
    pad = np.concatenate([np.arange(B), np.zeros(Bp - B, np.int64)])
    lane_params = jax.tree_util.tree_map(lambda a: a[lane_cfg][pad], pl.params)
    r = runner.run(ex, ex.put_lanes(pl.lane_keys[pad]), ex.put_lanes(lane_params), chunk_steps, n_lanes=B,
                   progress=progress, select=None if compact else runner.every_lane(Bp))
    fields, trials = runner.lane_fields(ex, r.state, B)
    table, per_seed = _tables(pl, trials, fields["converged"], fields["diverged"], fields["epochs"], fields["w1"])
    kind = "grid" if isinstance(pl.spec, Grid) else pl.spec.source
    steps = fields["total_steps"]
    return SweepResult(
        experiment=cfg.name, kind=kind, keys=pl.keys,
        grid_shape=pl.spec.shape if isinstance(pl.spec, Grid) else None,
        conditions=pl.conditions, points=pl.points, seeds=pl.seeds, seed=pl.seed, table=table, per_seed=per_seed,
        trials=np.where(fields["converged"], trials, -1).astype(np.int64), **fields, wall_s=r.wall_s,
        compile_s=r.compile_s, device=describe_devices(ex.devs), n_devices=ex.n, lanes=B, padded_lanes=Bp,
        lane_steps_per_s=float(steps.sum()) / r.wall_s if r.wall_s > 0 else math.nan, chunks=r.chunks,
        widths=sorted(set(r.widths)), epoch_cap=pl.static.epoch_cap,
        overrides=[pl.overrides(g) for g in range(pl.n_configs)])


# --------------------------------------------------------------------------------------------
# Heatmaps
# --------------------------------------------------------------------------------------------


def _column(df, name: str) -> str:
    if name in df.columns:
        return name
    try:
        k = resolve_key(name)
    except ConfigError:
        k = None
    if k is not None and k in df.columns:
        return k
    raise ValueError(f"plot_heatmap: no column {name!r} (have: {', '.join(map(str, df.columns))})")


def _fmt_tick(v: float) -> str:
    return f"{v:.3g}"


def plot_heatmap(result, x: str, y: str, value: str, path, condition: Optional[str] = None,
                 title: Optional[str] = None, annotate: bool = True, cmap: Optional[str] = None) -> Path:
    """A heatmap of ``value`` (a table column: mean, converged_fraction, median, ...) over the
    swept keys ``x`` and ``y`` (aliases allowed), written as PNG atomically; returns the path.

    ``result`` is a SweepResult or its table. Rows with the same (x, y) (other swept keys) are
    averaged. With several conditions in the table, ``condition`` picks one. Cells without a
    value (no seed converged) are grey and marked "-". A map of a trial statistic (mean, median,
    ...) writes under each value how many of the cell's runs converged ("3/4 conv.").
    """
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    import matplotlib

    from lmnav.io.results import atomic_write_bytes

    df = result.table if isinstance(result, SweepResult) else result
    xc, yc, vc = _column(df, x), _column(df, y), _column(df, value)
    if xc == yc:
        raise ValueError("plot_heatmap: x and y must be different keys")
    if "condition" in df.columns:
        conds = list(dict.fromkeys(df["condition"]))
        if condition is not None:
            if condition not in conds:
                raise ValueError(f"plot_heatmap: no condition {condition!r} (have: {', '.join(conds)})")
            df = df[df["condition"] == condition]
        elif len(conds) > 1:
            raise ValueError(f"plot_heatmap: the table has several conditions ({', '.join(conds)}); pass condition=")
        else:
            condition = conds[0] if conds else None
    swept = result.keys if isinstance(result, SweepResult) else [c for c in df.columns if c in TRACED]
    others = [c for c in swept if c not in (xc, yc) and df[c].nunique() > 1]
    xs = np.sort(df[xc].unique())
    ys = np.sort(df[yc].unique())
    grid_v = df.groupby([yc, xc])[vc].mean().unstack(xc).reindex(index=ys, columns=xs)
    Z = grid_v.to_numpy(dtype=float)
    counts = None  # converged / runs per cell (over the rows averaged into it), for the trial statistics
    if vc != "converged_fraction" and {"converged", "n"} <= set(df.columns):
        g = df.groupby([yc, xc])[["converged", "n"]].sum()
        counts = (g["converged"].unstack(xc).reindex(index=ys, columns=xs).to_numpy(),
                  g["n"].unstack(xc).reindex(index=ys, columns=xs).to_numpy())

    fig = Figure(figsize=(1.2 + 0.9 * max(len(xs), 3), 1.0 + 0.75 * max(len(ys), 3)), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    cm = matplotlib.colormaps[cmap or ("viridis" if vc == "converged_fraction" else "viridis_r")]
    cm = cm.with_extremes(bad="#bdbdbd")
    kw = dict(vmin=0.0, vmax=1.0) if vc == "converged_fraction" else {}
    im = ax.imshow(np.ma.masked_invalid(Z), origin="lower", aspect="auto", cmap=cm, **kw)
    ax.set_xticks(range(len(xs)), [_fmt_tick(v) for v in xs])
    ax.set_yticks(range(len(ys)), [_fmt_tick(v) for v in ys])
    ax.set_xlabel(_LABELS.get(xc, xc))
    ax.set_ylabel(_LABELS.get(yc, yc))
    empty = not np.isfinite(Z).any()
    if not empty:
        fig.colorbar(im, ax=ax, label=_VALUE_LABELS.get(vc, vc))
    if annotate:
        for i in range(len(ys)):
            for j in range(len(xs)):
                v = Z[i, j]
                if not np.isfinite(v):
                    txt, col = "-", "black"
                else:
                    txt = f"{v:.2f}" if vc == "converged_fraction" else f"{v:.3g}"
                    r, g, b, _ = cm(im.norm(v))
                    col = "white" if 0.299 * r + 0.587 * g + 0.114 * b < 0.5 else "black"
                if counts is not None and np.isfinite(counts[1][i, j]):
                    txt += f"\n{int(counts[0][i, j])}/{int(counts[1][i, j])} conv."
                ax.text(j, i, txt, ha="center", va="center", fontsize=8, color=col)
    if title is None:
        exp = result.experiment if isinstance(result, SweepResult) else ""
        title = f"{exp} {condition or ''}: {_VALUE_LABELS.get(vc, vc)}".strip()
        if isinstance(result, SweepResult):
            title += f" ({result.seeds} seeds)"
        if others:
            title += f"\naveraged over {', '.join(others)}"
    if empty:
        title += "\n(no value in any cell: grey)"
    ax.set_title(title, fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=fig.dpi, bbox_inches="tight")
    fig.clear()
    return atomic_write_bytes(Path(path), buf.getvalue())
