"""Result files: atomic writes, trial statistics, ``stats.json``, ``trials.csv`` and a text table.

Every file is written atomically (:func:`atomic_write_text` / :func:`atomic_write_bytes`): the
bytes go to a temporary file in the destination directory, which is flushed, fsync'ed and then
moved over the final name with :func:`os.replace`. An interrupted write therefore leaves either the
previous file or the complete new one, never a half-written file under the final name, and the
temporary file is removed when anything fails.

Statistics follow the paper (spec §6): the mean and the POPULATION standard deviation (ddof=0)
over the runs that converged. A censored run (it hit the epoch cap or diverged: ``None``; the
loop's ``-1`` sentinel is accepted too) counts in ``n`` but not in the statistics.

No pickle anywhere: JSON and CSV only.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional

import numpy as np

__all__ = [
    "atomic_write_text",
    "atomic_write_bytes",
    "to_jsonable",
    "dumps_json",
    "summarize",
    "write_stats",
    "read_stats",
    "write_trials_csv",
    "read_trials_csv",
    "format_table",
    "STATS_FILE",
    "TRIALS_FILE",
    "MANIFEST_FILE",
    "new_run_id",
    "begin_outputs",
    "finish_outputs",
    "verify_outputs",
]

STATS_FILE = "stats.json"
TRIALS_FILE = "trials.csv"
TRIALS_COLUMNS = ("seed", "condition", "trials", "converged")


# --------------------------------------------------------------------------------------------
# Atomic writes
# --------------------------------------------------------------------------------------------


def _fsync_dir(directory: Path) -> None:
    """Make the rename durable (best effort: not every platform/filesystem allows it)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path.

    The parent directory is created if needed. The new file gets the mode of the file it replaces
    (0o644 for a new file).
    """
    path = Path(path)
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"atomic_write_bytes: expected bytes, got {type(data).__name__}")
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        try:
            mode = path.stat().st_mode & 0o7777
        except FileNotFoundError:
            mode = 0o644
        fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as e:  # name the file (a full disk, a read-only folder): one line in the CLIs
        raise OSError(e.errno, e.strerror or str(e), str(path)) from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(e, OSError):
            raise OSError(e.errno, e.strerror or str(e), str(path)) from None
        raise
    _fsync_dir(parent)
    return path


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write_bytes`); returns the path."""
    if not isinstance(text, str):
        raise TypeError(f"atomic_write_text: expected str, got {type(text).__name__}")
    return atomic_write_bytes(path, text.encode(encoding))


# --------------------------------------------------------------------------------------------
# One run's output folder: run id + manifest written last (issue 23, case 10)
# --------------------------------------------------------------------------------------------

MANIFEST_FILE = "manifest.json"
MAX_JSON_BYTES = 256 << 20  # a results JSON lmnav reads back (stats.json of 1M lanes: ~100 MB)
MANIFEST_FORMAT = "lmnav-manifest-1"


def new_run_id() -> str:
    """A fresh id for one run's outputs: UTC time + 8 random hex digits."""
    import datetime
    import secrets

    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ") + "-" + secrets.token_hex(4)


def begin_outputs(out: str | os.PathLike) -> Path:
    """Start writing a run's outputs into ``out``: create it and remove its manifest, so that from
    now until :func:`finish_outputs` the folder reads as incomplete (a kill -9 cannot leave a
    manifest that vouches for a mix of two runs). Returns the folder."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / MANIFEST_FILE).unlink(missing_ok=True)
    except OSError as e:
        raise OSError(e.errno, e.strerror or str(e), str(out / MANIFEST_FILE)) from None
    _fsync_dir(out)
    return out


def _file_digest(p: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(p, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _files_under(out: Path, files: Iterable) -> list[Path]:
    root = out.resolve()
    found = []
    for f in files:
        p = Path(f).resolve()
        for q in (sorted(x for x in p.rglob("*") if x.is_file()) if p.is_dir() else [p]):
            if q.is_relative_to(root) and q not in found:
                found.append(q)
    return found


def finish_outputs(out: str | os.PathLike, run_id: str, files: Iterable, **info) -> Path:
    """Write ``out/manifest.json`` LAST: the run id and the sha256 and size of every file of this
    run (folders such as ``policies/`` are listed file by file). The folder is complete and of one
    run exactly when the manifest exists and :func:`verify_outputs` finds nothing wrong."""
    out = Path(out)
    root = out.resolve()
    entries = {str(q.relative_to(root)): {"sha256": _file_digest(q), "bytes": q.stat().st_size}
               for q in _files_under(out, files)}
    payload = {"format": MANIFEST_FORMAT, "run_id": run_id, "files": entries, **info}
    return atomic_write_text(out / MANIFEST_FILE, dumps_json(payload))


def verify_outputs(out: str | os.PathLike) -> tuple[Optional[str], list[str]]:
    """(run id, problems) of an output folder: problems name a missing manifest (an interrupted
    or older write) and every listed file that is missing or whose bytes differ (another run's)."""
    out = Path(out)
    m = out / MANIFEST_FILE
    if not m.is_file():
        return None, [f"{m}: missing (the run that wrote {out} did not finish)"]
    try:
        if m.stat().st_size > MAX_JSON_BYTES:
            raise ValueError("too large")
        man = json.loads(m.read_text())
        run_id, entries = man["run_id"], dict(man["files"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        return None, [f"{m}: unreadable ({type(e).__name__})"]
    problems = []
    for name, rec in entries.items():
        p = out / name
        if not p.is_file():
            problems.append(f"{name}: missing")
        elif _file_digest(p) != rec.get("sha256"):
            problems.append(f"{name}: not the file of run {run_id}")
    return run_id, problems


# --------------------------------------------------------------------------------------------
# JSON helpers
# --------------------------------------------------------------------------------------------


def to_jsonable(obj: Any) -> Any:
    """Plain JSON data from numpy/jax scalars and arrays, tuples, paths and dataclasses.

    Non-finite floats (NaN, +-inf) become ``None`` so that the output is strict JSON.
    """
    import dataclasses

    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        seq = sorted(obj, key=repr) if isinstance(obj, (set, frozenset)) else obj
        return [to_jsonable(v) for v in seq]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if hasattr(obj, "__array__") or isinstance(obj, np.ndarray):
        arr = np.asarray(obj)
        if arr.dtype.kind in "biuf":
            return to_jsonable(arr.tolist())
        if arr.dtype.kind in "US":
            return arr.tolist()
    raise TypeError(f"to_jsonable: cannot convert {type(obj).__name__} to JSON")


def dumps_json(obj: Any) -> str:
    """Strict, deterministic JSON: sorted keys, indent 2, no NaN, trailing newline."""
    return json.dumps(to_jsonable(obj), sort_keys=True, indent=2, allow_nan=False) + "\n"


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


def _censored(v) -> bool:
    if v is None:
        return True
    if isinstance(v, (float, np.floating)) and not math.isfinite(float(v)):
        return True
    return float(v) < 0  # the loop writes -1 when a run did not converge


def _as_trial(v) -> Optional[int]:
    if _censored(v):
        return None
    f = float(v)
    if not f.is_integer():
        raise ValueError(f"trials to convergence must be whole numbers, got {v!r}")
    return int(f)


def summarize(trials: Iterable[Optional[int]]) -> dict:
    """Statistics of trials-to-convergence over a set of runs.

    Returns ``{n, converged, censored, mean, sd, median, min, max}``: ``n`` counts every run,
    ``converged`` those with a value; the statistics are over the converged values only, ``sd`` is
    the population standard deviation (ddof=0, as the paper reports). With no converged run the
    statistics are ``None``.
    """
    vals = [_as_trial(v) for v in trials]
    conv = np.array([v for v in vals if v is not None], dtype=np.float64)
    out: dict[str, Any] = {"n": len(vals), "converged": int(conv.size), "censored": len(vals) - int(conv.size)}
    if conv.size == 0:
        out.update(mean=None, sd=None, median=None, min=None, max=None)
    else:
        out.update(
            mean=float(conv.mean()),
            sd=float(conv.std(ddof=0)),
            median=float(np.median(conv)),
            min=int(conv.min()),
            max=int(conv.max()),
        )
    return out


# --------------------------------------------------------------------------------------------
# stats.json and trials.csv
# --------------------------------------------------------------------------------------------


def write_stats(out_dir: str | os.PathLike, payload: Mapping) -> Path:
    """Write ``payload`` to ``out_dir/stats.json`` atomically (sorted keys, indent 2, strict JSON)."""
    return atomic_write_text(Path(out_dir) / STATS_FILE, dumps_json(payload))


def read_stats(out_dir: str | os.PathLike) -> dict:
    """Read ``out_dir/stats.json`` (or the file itself when a file path is given)."""
    p = Path(out_dir)
    if p.is_dir():
        p = p / STATS_FILE
    if p.stat().st_size > MAX_JSON_BYTES:
        raise ValueError(f"{p}: larger than {MAX_JSON_BYTES} bytes")
    return json.loads(p.read_text())


def _row(r) -> tuple:
    if isinstance(r, Mapping):
        seed, cond, trials = r["seed"], r["condition"], r.get("trials")
    else:
        seed, cond, trials = r[0], r[1], r[2]
    t = _as_trial(trials)
    return int(seed), str(cond), t


def write_trials_csv(out_dir: str | os.PathLike, rows: Iterable) -> Path:
    """Write ``out_dir/trials.csv`` atomically: columns seed, condition, trials, converged.

    ``rows`` holds mappings with keys seed, condition, trials (or (seed, condition, trials)
    tuples); ``trials`` is ``None`` (or the loop's -1) for a censored run, written as an empty
    cell with converged = 0.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(TRIALS_COLUMNS)
    for r in rows:
        seed, cond, t = _row(r)
        w.writerow([seed, cond, "" if t is None else t, 0 if t is None else 1])
    return atomic_write_text(Path(out_dir) / TRIALS_FILE, buf.getvalue())


def read_trials_csv(path: str | os.PathLike) -> list[dict]:
    """Rows of a ``trials.csv`` as dicts (trials ``None`` when censored, converged a bool)."""
    p = Path(path)
    if p.is_dir():
        p = p / TRIALS_FILE
    out = []
    with p.open(newline="") as f:
        for r in csv.DictReader(f):
            t = r["trials"].strip()
            out.append(
                {
                    "seed": int(r["seed"]),
                    "condition": r["condition"],
                    "trials": int(t) if t else None,
                    "converged": r["converged"].strip() in ("1", "True", "true"),
                }
            )
    return out


# --------------------------------------------------------------------------------------------
# Text table
# --------------------------------------------------------------------------------------------

_TABLE_KEYS = ("n", "converged", "mean", "sd", "median", "min", "max")


def _ref_dict(v) -> dict:
    """A reference value (PaperValue, mapping, or bare mean) as a dict."""
    if v is None:
        return {}
    if isinstance(v, Mapping):
        return dict(v)
    if isinstance(v, (int, float, np.number)):
        return {"mean": float(v)}
    import dataclasses

    if dataclasses.is_dataclass(v):
        return {f.name: getattr(v, f.name) for f in dataclasses.fields(v)}
    raise TypeError(f"format_table: unsupported reference value {v!r}")


def _refs(refs) -> dict:
    if refs is None:
        return {}
    if isinstance(refs, Mapping):
        return {str(k): _ref_dict(v) for k, v in refs.items()}
    return {str(k): _ref_dict(v) for k, v in refs}  # Config.paper: tuple of (name, PaperValue)


def _fmt(v, key) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if key in ("n", "converged", "min", "max") and float(v).is_integer():
        return str(int(v))
    return f"{float(v):.2f}"


def format_table(conditions: Mapping, paper: Optional[Mapping] = None, authors: Optional[Mapping] = None) -> str:
    """A plain-text table per condition: ours / paper / authors' files for n .. max.

    ``conditions`` maps a condition name to a :func:`summarize` dict (or to a list of trials,
    which is summarized). ``paper`` and ``authors`` map condition names to reference values
    (``PaperValue``, a dict with mean/sd/..., or a bare mean; ``Config.paper`` tuples work too);
    a missing value prints as ``-``.
    """
    paper_d, authors_d = _refs(paper), _refs(authors)
    blocks = []
    for name, summ in conditions.items():
        if not isinstance(summ, Mapping):
            summ = summarize(summ)
        p, a = paper_d.get(str(name), {}), authors_d.get(str(name), {})
        lines = [f"condition: {name}", f"  {'':<10}{'ours':>10}{'paper':>10}{'authors':>10}"]
        for k in _TABLE_KEYS:
            lines.append(f"  {k:<10}{_fmt(summ.get(k), k):>10}{_fmt(p.get(k), k):>10}{_fmt(a.get(k), k):>10}")
        for label, ref in (("paper", p), ("authors", a)):
            if ref.get("source"):
                lines.append(f"  {label} source: {ref['source']}")
        blocks.append("\n".join(lines))
    foot = "sd: population (ddof=0) over converged runs; censored runs count in n only"
    return "\n\n".join(blocks) + ("\n\n" if blocks else "") + foot + "\n"
