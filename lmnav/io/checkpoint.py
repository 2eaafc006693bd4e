"""Checkpoints of the loop state (and the learned policies) with orbax-checkpoint.

Layout (one orbax ``CheckpointManager`` per directory)::

    DIR/<step>/state/   the array leaves (``args.StandardSave``), a flat dict leaf_00000, ...
    DIR/<step>/meta/    JSON metadata (``args.JsonSave``): format, fingerprint, step, the user
                        metadata, and one record per leaf (key path, shape, dtype, sha256)

The pytree is flattened with key paths before saving, so any pytree (dicts, tuples, flax
``struct.dataclass`` such as ``LoopState``) can be saved and restored into a target of the same
structure. Typed PRNG keys (``jax.random.key``) are stored as their ``key_data`` (uint32) and
re-wrapped with the same implementation on restore; raw uint32 keys are plain arrays. Zero-size
leaves (e.g. ``History.wa`` with shape (cap, 0) when weights are not traced) carry no data: orbax
cannot write them, so only their shape and dtype are recorded.

Restoring never silently returns wrong data: a missing directory or step, a fingerprint that
differs from ``expect_fingerprint``, a target whose structure, shapes or dtypes differ from the
saved one, any orbax / tensorstore error (missing or truncated files) and a sha256 mismatch of a
restored leaf all raise :class:`CheckpointError` with a message saying which.
"""

from __future__ import annotations

import hashlib
import json
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Mapping, Optional

import jax
import numpy as np
import orbax.checkpoint as ocp

from lmnav.io.results import to_jsonable

__all__ = [
    "CheckpointError",
    "config_fingerprint",
    "save",
    "restore",
    "latest_step",
    "all_steps",
    "save_policies",
    "load_policies",
]

FORMAT = "lmnav-checkpoint-1"
POLICY_FORMAT = "lmnav-policies-1"
_STATE, _META = "state", "meta"
_ANY_IMPL = "<any>"


class CheckpointError(RuntimeError):
    """A checkpoint is missing, was written by another config, or is truncated/corrupt."""


# --------------------------------------------------------------------------------------------
# Fingerprint
# --------------------------------------------------------------------------------------------


def _canonical(obj: Any) -> str:
    if not isinstance(obj, (dict, list, tuple, str, int, float, bool, type(None))) and not hasattr(obj, "__array__"):
        import dataclasses

        if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            try:
                from lmnav.config import Config, config_to_dict

                if isinstance(obj, Config):
                    obj = config_to_dict(obj)
            except ImportError:  # pragma: no cover - config module is part of the package
                pass
    return json.dumps(to_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)


def config_fingerprint(obj: Any) -> str:
    """sha256 (hex) of the canonical JSON dump (sorted keys, compact) of plain data.

    ``obj`` is a plain-data dict (e.g. ``config_to_dict(cfg)``); a ``Config`` is converted first.
    Tuples and lists hash alike, numpy scalars as Python numbers.
    """
    return hashlib.sha256(_canonical(obj).encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------------------------
# Pytree <-> flat numpy leaves
# --------------------------------------------------------------------------------------------


def _is_key(x) -> bool:
    dt = getattr(x, "dtype", None)
    try:
        return dt is not None and jax.dtypes.issubdtype(dt, jax.dtypes.prng_key)
    except TypeError:
        return False


def _leaf_name(i: int) -> str:
    return f"leaf_{i:05d}"


def _digest(path: str, arr: np.ndarray, key_impl: Optional[str]) -> str:
    h = hashlib.sha256()
    h.update(path.encode())
    h.update(b"\0")
    h.update(arr.dtype.str.encode())
    h.update(repr(tuple(arr.shape)).encode())
    h.update((key_impl or "").encode())
    h.update(b"\0")
    h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def _flatten(tree) -> tuple[list[str], list[np.ndarray], list[Optional[str]], list[tuple], Any]:
    """Key paths, numpy leaves (key_data for typed keys), key impl names, key-array shapes, treedef."""
    with_path, treedef = jax.tree_util.tree_flatten_with_path(tree)
    paths, arrays, impls, shapes = [], [], [], []
    for kp, leaf in with_path:
        path = jax.tree_util.keystr(kp)
        if _is_key(leaf):
            impl = str(jax.random.key_impl(leaf))
            shapes.append(tuple(leaf.shape))
            arr = np.asarray(jax.random.key_data(leaf))
        else:
            impl = None
            arr = np.asarray(leaf)
            shapes.append(tuple(arr.shape))
            if arr.dtype == object or arr.dtype.kind in "USOV":
                raise TypeError(f"checkpoint: leaf {path} has unsupported dtype {arr.dtype} (arrays of numbers only)")
        paths.append(path)
        arrays.append(arr)
        impls.append(impl)
    return paths, arrays, impls, shapes, treedef


def _leaf_records(paths, arrays, impls, shapes) -> list[dict]:
    return [
        {
            "path": p,
            "dtype": a.dtype.str,
            "shape": list(a.shape),
            "key_impl": k,
            "key_shape": list(s) if k else None,
            "sha256": _digest(p, a, k),
        }
        for p, a, k, s in zip(paths, arrays, impls, shapes)
    ]


def _combined_checksum(records: list[dict]) -> str:
    h = hashlib.sha256()
    for r in records:
        h.update(r["sha256"].encode())
    return h.hexdigest()


# --------------------------------------------------------------------------------------------
# Manager helpers
# --------------------------------------------------------------------------------------------


@contextmanager
def _manager(directory: Path, keep: Optional[int] = None, create: bool = False):
    opts = ocp.CheckpointManagerOptions(max_to_keep=keep, create=create, enable_async_checkpointing=False)
    mgr = ocp.CheckpointManager(directory, options=opts)
    try:
        yield mgr
    finally:
        mgr.close()


def _dir(directory) -> Path:
    return Path(directory).expanduser().absolute()


def all_steps(directory: str | os.PathLike) -> list[int]:
    """The steps saved (and committed) in ``directory``, ascending; [] when none."""
    d = _dir(directory)
    if not d.is_dir():
        return []
    with _manager(d) as mgr:
        return sorted(int(s) for s in mgr.all_steps())


def latest_step(directory: str | os.PathLike) -> Optional[int]:
    """The newest committed step in ``directory``, or ``None`` when there is no checkpoint."""
    steps = all_steps(directory)
    return steps[-1] if steps else None


@contextmanager
def _quiet_orbax_logs():
    """orbax logs each failed worker thread's exception (with its traceback) on the 'absl' logger
    before the save raises; the raised error is reported once, as one line, by the caller."""
    import logging

    lg = logging.getLogger("absl")
    old = lg.level
    lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        lg.setLevel(old)


def _os_reason(e: BaseException) -> str:
    """'No space left on device' from an OSError or a tensorstore message in ``e``'s chain."""
    import errno as _errno
    import re

    seen = e
    while seen is not None:
        if isinstance(seen, OSError) and seen.strerror:
            return seen.strerror
        m = re.search(r"os_error_code='?(\d+)", str(seen))
        if m:
            return os.strerror(int(m.group(1)))
        if "No space left on device" in str(seen):
            return os.strerror(_errno.ENOSPC)
        seen = seen.__cause__ or seen.__context__
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text[:200]}"


def _remove_tmp(directory: Path, step: int) -> None:
    """Remove what a failed save of ``step`` left: orbax's '<step>.orbax-checkpoint-tmp*' folders."""
    import shutil

    if not directory.is_dir():
        return
    for p in directory.iterdir():
        if p.name.startswith(f"{step}.orbax-checkpoint-tmp"):
            shutil.rmtree(p, ignore_errors=True)


def _save_items(directory: Path, step: int, arrays: list[np.ndarray], meta_json: dict, keep: int) -> None:
    """Save one step; on any failure (a full disk, a read-only folder) remove the partial step (and
    the folder if this call created it) and raise CheckpointError naming the folder and the cause."""
    created = not directory.exists()
    try:
        with _quiet_orbax_logs():
            _save_items_orbax(directory, step, arrays, meta_json, keep)
    except CheckpointError:
        raise
    except (Exception, KeyboardInterrupt) as e:
        _remove_tmp(directory, step)
        if created and directory.is_dir() and not any(directory.iterdir()):
            directory.rmdir()
        if isinstance(e, KeyboardInterrupt):
            raise
        raise CheckpointError(f"cannot write {directory / str(step)}: {_os_reason(e)}") from None


def _save_items_orbax(directory: Path, step: int, arrays: list[np.ndarray], meta_json: dict, keep: int) -> None:
    items = {_leaf_name(i): a for i, a in enumerate(arrays) if a.size > 0}
    if not items:  # orbax cannot write an empty tree: keep a placeholder
        items = {"_empty": np.zeros((1,), np.uint8)}
    directory.mkdir(parents=True, exist_ok=True)
    with _manager(directory, keep=keep, create=True) as mgr:
        if step in mgr.all_steps():
            mgr.delete(step)
        ok = mgr.save(
            step,
            args=ocp.args.Composite(**{_STATE: ocp.args.StandardSave(items), _META: ocp.args.JsonSave(meta_json)}),
            force=True,
        )
        mgr.wait_until_finished()
        if not ok:
            raise CheckpointError(f"checkpoint: orbax declined to save step {step} in {directory}")


def _pick_step(directory: Path, step: Optional[int]) -> int:
    if not directory.is_dir():
        raise CheckpointError(f"no checkpoint in {directory}: the directory does not exist")
    steps = all_steps(directory)
    if not steps:
        raise CheckpointError(f"no checkpoint in {directory}: the directory holds no committed step")
    if step is None:
        return steps[-1]
    if int(step) not in steps:
        raise CheckpointError(f"no checkpoint for step {step} in {directory} (have steps {steps})")
    return int(step)


def _restore_meta(directory: Path, step: int, fmt: str) -> dict:
    _check_meta_size(directory, step)
    try:
        with _manager(directory) as mgr:
            got = mgr.restore(step, args=ocp.args.Composite(**{_META: ocp.args.JsonRestore()}))
        meta = got[_META]
    except CheckpointError:
        raise
    except Exception as e:  # orbax / json / missing files
        raise CheckpointError(
            f"checkpoint {directory}/{step} is corrupt or truncated: cannot read its metadata ({type(e).__name__}: {e})"
        ) from e
    if not isinstance(meta, dict) or meta.get("format") != fmt or not isinstance(meta.get("leaves"), list):
        raise CheckpointError(
            f"checkpoint {directory}/{step} is corrupt or not an lmnav checkpoint (metadata format "
            f"{meta.get('format') if isinstance(meta, dict) else type(meta).__name__!r}, expected {fmt!r})"
        )
    _check_records(directory, step, meta["leaves"])
    return meta


MAX_META_BYTES = 256 << 20  # the JSON metadata of one step (a policies file of 1M lanes: ~60 MB)


def read_meta(directory: str | os.PathLike, step: int) -> dict:
    """The raw metadata of the state checkpoint ``step`` in ``directory`` (fingerprint, user
    metadata, leaf records), without reading any array: enough to say why a study does not match."""
    return _restore_meta(_dir(directory), step, FORMAT)


def _check_meta_size(directory: Path, step: int) -> None:
    """Refuse, before orbax reads it, a metadata folder larger than MAX_META_BYTES."""
    d = directory / str(step) / _META
    total = sum(p.stat().st_size for p in d.rglob("*") if p.is_file()) if d.is_dir() else 0
    if total > MAX_META_BYTES:
        raise CheckpointError(f"checkpoint {directory}/{step}: metadata of {total} bytes, more than the limit of "
                              f"{MAX_META_BYTES} (not an lmnav checkpoint?)")


def _check_records(directory: Path, step: int, records) -> None:
    """Every leaf record is plain data naming a numeric dtype and a shape whose bytes are bounded:
    a tampered record can neither ask for an object array nor allocate without bound."""
    where = f"checkpoint {directory}/{step} is corrupt"
    total = 0
    for i, r in enumerate(records):
        if not isinstance(r, dict) or not isinstance(r.get("path"), str) or not isinstance(r.get("sha256"), str):
            raise CheckpointError(f"{where}: leaf record {i} is malformed")
        try:
            dt = np.dtype(r.get("dtype"))
        except (TypeError, ValueError):
            raise CheckpointError(f"{where}: leaf {r['path']} has dtype {r.get('dtype')!r}") from None
        if dt.kind not in "biuf" or dt.itemsize > 16:
            raise CheckpointError(f"{where}: leaf {r['path']} has a non-numeric dtype {dt}")
        shape = r.get("shape")
        if not isinstance(shape, list) or len(shape) > 32 or not all(
                isinstance(n, int) and not isinstance(n, bool) and 0 <= n < 2**40 for n in shape):
            raise CheckpointError(f"{where}: leaf {r['path']} has shape {shape!r}")
        total += int(np.prod(shape, dtype=object)) * dt.itemsize
        if r.get("key_impl") is not None and not isinstance(r.get("key_impl"), str):
            raise CheckpointError(f"{where}: leaf {r['path']} has key_impl {r.get('key_impl')!r}")
    from lmnav.experiment import available_memory

    avail = available_memory()
    if avail is not None and total > avail:
        raise CheckpointError(f"{where}: its leaves claim {total} bytes, more than the memory available")


def _restore_arrays(directory: Path, step: int, records: list[dict]) -> list[np.ndarray]:
    """Restore every leaf as numpy (zero-size leaves rebuilt) and verify its sha256."""
    target = {}
    for i, r in enumerate(records):
        shape, dtype = tuple(r["shape"]), np.dtype(r["dtype"])
        if int(np.prod(shape, dtype=np.int64)) > 0:
            target[_leaf_name(i)] = np.zeros(shape, dtype)
    if not target:
        target = {"_empty": np.zeros((1,), np.uint8)}
    try:
        with _manager(directory) as mgr:
            got = mgr.restore(step, args=ocp.args.Composite(**{_STATE: ocp.args.StandardRestore(target)}))
        flat = dict(got[_STATE])
    except Exception as e:
        raise CheckpointError(
            f"checkpoint {directory}/{step} is corrupt or truncated: cannot read its arrays ({type(e).__name__}: {e})"
        ) from e
    out = []
    for i, r in enumerate(records):
        shape, dtype = tuple(r["shape"]), np.dtype(r["dtype"])
        if int(np.prod(shape, dtype=np.int64)) == 0:
            arr = np.zeros(shape, dtype)
        else:
            name = _leaf_name(i)
            if name not in flat:
                raise CheckpointError(f"checkpoint {directory}/{step} is corrupt: leaf {r['path']} is missing")
            arr = np.asarray(flat[name])
        if arr.shape != shape or arr.dtype != dtype:
            raise CheckpointError(
                f"checkpoint {directory}/{step} is corrupt: leaf {r['path']} restored as {arr.dtype}{list(arr.shape)}, "
                f"saved as {dtype}{list(shape)}"
            )
        if _digest(r["path"], arr, r.get("key_impl")) != r["sha256"]:
            raise CheckpointError(
                f"checkpoint {directory}/{step} is corrupt: checksum mismatch in leaf {r['path']} "
                "(the array files were modified or truncated)"
            )
        out.append(arr)
    return out


# --------------------------------------------------------------------------------------------
# Public API: state checkpoints
# --------------------------------------------------------------------------------------------


def save(
    directory: str | os.PathLike,
    step: int,
    state_pytree,
    meta: Optional[Mapping] = None,
    keep: Optional[int] = 3,
    *,
    fingerprint: Optional[str] = None,
) -> Path:
    """Save ``state_pytree`` as step ``step`` of ``directory``, keeping the newest ``keep`` steps.

    The JSON metadata holds the config fingerprint, the step, the user metadata ``meta`` (plain
    data; numpy scalars are converted) and a sha256 per leaf plus a combined ``checksum``. The
    fingerprint is ``fingerprint`` if given, else ``meta["fingerprint"]``, else
    ``config_fingerprint(meta["config"])``; one of them is required. An existing checkpoint of
    the same step is replaced. Returns the step directory.
    """
    d = _dir(directory)
    user = to_jsonable(dict(meta or {}))
    if fingerprint is None:
        fingerprint = user.get("fingerprint")
    if fingerprint is None and "config" in user:
        fingerprint = config_fingerprint(user["config"])
    if not isinstance(fingerprint, str) or not fingerprint:
        raise ValueError("checkpoint.save: give fingerprint=..., or meta['fingerprint'] / meta['config']")
    if keep is not None and int(keep) < 1:
        raise ValueError(f"checkpoint.save: keep must be >= 1 or None, got {keep}")
    step = int(step)
    if step < 0:
        raise ValueError(f"checkpoint.save: step must be >= 0, got {step}")
    paths, arrays, impls, shapes, _ = _flatten(state_pytree)
    records = _leaf_records(paths, arrays, impls, shapes)
    meta_json = {
        "format": FORMAT,
        "fingerprint": fingerprint,
        "step": step,
        "checksum": _combined_checksum(records),
        "leaves": records,
        "user": user,
    }
    _save_items(d, step, arrays, meta_json, keep)
    return d / str(step)


def _check_target(directory: Path, step: int, records: list[dict], paths, arrays, impls, shapes) -> None:
    where = f"checkpoint {directory}/{step}"
    if len(records) != len(paths):
        raise CheckpointError(
            f"{where} does not match the target: it has {len(records)} leaves, the target {len(paths)}"
        )
    for r, p, a, k, s in zip(records, paths, arrays, impls, shapes):
        if r["path"] != p:
            raise CheckpointError(f"{where} does not match the target: saved leaf {r['path']}, target leaf {p}")
        if (r.get("key_impl") is None) != (k is None):
            kind = "a PRNG key" if r.get("key_impl") else "a plain array"
            raise CheckpointError(f"{where} does not match the target: leaf {p} was saved as {kind}")
        if k is not None and k != _ANY_IMPL and r["key_impl"] != k:
            raise CheckpointError(f"{where}: leaf {p} is a {r['key_impl']} key, the target a {k} key")
        if tuple(r["shape"]) != tuple(a.shape) or np.dtype(r["dtype"]) != a.dtype:
            raise CheckpointError(
                f"{where} does not match the target: leaf {p} saved as {np.dtype(r['dtype'])}{r['shape']}, "
                f"target {a.dtype}{list(a.shape)}"
            )


def _target_info(target):
    """Like _flatten, but accepts abstract leaves (jax.ShapeDtypeStruct) without materialising data."""
    with_path, treedef = jax.tree_util.tree_flatten_with_path(target)
    paths, arrays, impls, shapes, kinds = [], [], [], [], []
    for kp, leaf in with_path:
        path = jax.tree_util.keystr(kp)
        if _is_key(leaf):
            if isinstance(leaf, jax.ShapeDtypeStruct):
                impl = _ANY_IMPL  # an abstract key leaf: the saved implementation is used
            else:
                impl = str(jax.random.key_impl(leaf))
            data = jax.eval_shape(jax.random.key_data, leaf)
            arr = np.empty(data.shape, data.dtype)
            kinds.append("key")
        elif isinstance(leaf, jax.ShapeDtypeStruct):
            impl, arr = None, np.empty(leaf.shape, leaf.dtype)
            kinds.append("jax")
        elif isinstance(leaf, jax.Array):
            impl, arr = None, np.empty(leaf.shape, leaf.dtype)
            kinds.append("jax")
        elif isinstance(leaf, np.ndarray):
            impl, arr = None, np.empty(leaf.shape, leaf.dtype)
            kinds.append("numpy")
        elif isinstance(leaf, np.generic):
            impl, arr = None, np.asarray(leaf)
            kinds.append("npscalar")
        else:
            impl, arr = None, np.asarray(leaf)
            kinds.append("python")
        paths.append(path)
        arrays.append(arr)
        impls.append(impl)
        shapes.append(tuple(getattr(leaf, "shape", arr.shape)))
    return paths, arrays, impls, shapes, kinds, treedef


def _rebuild(arr: np.ndarray, kind: str, impl: Optional[str]):
    if kind == "key":
        return jax.random.wrap_key_data(jax.numpy.asarray(arr), impl=impl)
    if kind == "jax":
        return jax.numpy.asarray(arr)
    if kind == "npscalar":
        return arr[()]
    if kind == "python":
        return arr.item()
    return arr


def restore(
    directory: str | os.PathLike,
    target_pytree,
    step: Optional[int] = None,
    expect_fingerprint: Optional[str] = None,
) -> tuple[Any, dict]:
    """Restore step ``step`` (default: the latest) of ``directory`` into the structure of ``target_pytree``.

    ``target_pytree`` fixes the structure, shapes and dtypes (its values are not used; leaves may
    be ``jax.ShapeDtypeStruct``). jax leaves come back as jax arrays, numpy leaves as numpy,
    typed PRNG keys as typed keys. Returns ``(state, meta)`` where ``meta`` is the user metadata
    plus ``fingerprint``, ``step`` and ``checksum``.

    Raises :class:`CheckpointError` when there is no checkpoint, when the fingerprint differs from
    ``expect_fingerprint``, when the target does not match the saved tree, or when the checkpoint is
    corrupt or truncated.
    """
    d = _dir(directory)
    step = _pick_step(d, step)
    meta = _restore_meta(d, step, FORMAT)
    if expect_fingerprint is not None and meta.get("fingerprint") != expect_fingerprint:
        raise CheckpointError(
            f"checkpoint was written by a different config: {d}/{step} has fingerprint "
            f"{meta.get('fingerprint')!r}, expected {expect_fingerprint!r}"
        )
    records = meta["leaves"]
    if meta.get("checksum") != _combined_checksum(records):
        raise CheckpointError(f"checkpoint {d}/{step} is corrupt: its metadata checksum does not match")
    paths, arrays, impls, shapes, kinds, treedef = _target_info(target_pytree)
    _check_target(d, step, records, paths, arrays, impls, shapes)
    restored = _restore_arrays(d, step, records)
    leaves = [_rebuild(a, k, r.get("key_impl")) for a, k, r in zip(restored, kinds, records)]
    state = jax.tree_util.tree_unflatten(treedef, leaves)
    out_meta = dict(meta.get("user") or {})
    out_meta.update(fingerprint=meta.get("fingerprint"), step=int(meta["step"]), checksum=meta["checksum"])
    return state, out_meta


# --------------------------------------------------------------------------------------------
# Public API: learned policies of every seed
# --------------------------------------------------------------------------------------------


def save_policies(directory: str | os.PathLike, weights, meta: Optional[Mapping] = None) -> Path:
    """Save the learned weights of every seed (e.g. shape (seeds, 2, N)) with JSON metadata.

    Each call writes a new orbax step and keeps only the newest, so an interrupted save leaves the
    previous policies readable. Returns the step directory.
    """
    d = _dir(directory)
    w = np.asarray(weights)
    if w.dtype == object or w.dtype.kind not in "biuf":
        raise TypeError(f"save_policies: weights must be a numeric array, got dtype {w.dtype}")
    user = to_jsonable(dict(meta or {}))
    paths, arrays, impls, shapes, _ = _flatten({"weights": w})
    records = _leaf_records(paths, arrays, impls, shapes)
    last = latest_step(d) if d.is_dir() else None
    step = 0 if last is None else last + 1
    meta_json = {
        "format": POLICY_FORMAT,
        "fingerprint": str(user.get("fingerprint", "")),
        "step": step,
        "checksum": _combined_checksum(records),
        "leaves": records,
        "user": user,
    }
    _save_items(d, step, arrays, meta_json, keep=1)
    return d / str(step)


def load_policies(directory: str | os.PathLike) -> tuple[np.ndarray, dict]:
    """Load what :func:`save_policies` wrote: ``(weights, meta)``; raises :class:`CheckpointError`."""
    d = _dir(directory)
    step = _pick_step(d, None)
    meta = _restore_meta(d, step, POLICY_FORMAT)
    records = meta["leaves"]
    if meta.get("checksum") != _combined_checksum(records) or [r["path"] for r in records] != ["['weights']"]:
        raise CheckpointError(f"policies {d}/{step} are corrupt: inconsistent metadata")
    (w,) = _restore_arrays(d, step, records)
    return w, dict(meta.get("user") or {})
