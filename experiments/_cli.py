"""Shared CLI plumbing: the common options (declared once), clear one-line errors with exit code 2,
no tracebacks."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _physics_choices() -> dict:
    from lmnav.envs.physics import BACKENDS, DEFAULT

    return dict(choices=BACKENDS, default=DEFAULT, help=f"physics backend: {', '.join(BACKENDS)} (default {DEFAULT})")


# The options that several CLIs take, declared once: name -> (flags, argparse keywords). A CLI
# picks them with add_options(ap, "seeds", ...), changing a default or help where it must.
OPTIONS = {
    "experiment": (("experiment",), dict(help="exp1, exp2, exp3 or a path to a YAML task file")),
    "set": (("--set",), dict(dest="sets", action="append", default=[], metavar="KEY=VALUE",
                             help="override a config value, e.g. --set exploration.zeta=0.3 (repeatable)")),
    "seeds": (("--seeds",), dict(type=int, default=None, help="seeds per condition (default: the config's)")),
    "seed": (("--seed",), dict(type=int, default=0,
                               help="base PRNG seed: seed i uses fold_in(PRNGKey(SEED), i) (default 0)")),
    "physics": (("--physics",), _physics_choices),
    "condition": (("--condition",), dict(action="append", default=None,
                                         help="run only this condition (repeatable)")),
    "chunk_steps": (("--chunk-steps",), dict(type=int, default=100_000,
                                             help="control steps per jitted chunk (default %(default)s)")),
    "out": (("--out",), dict(type=Path, default=None, metavar="DIR", help="output directory")),
    "checkpoint_dir": (("--checkpoint-dir",), dict(type=Path, default=None, metavar="DIR",
                                                   help="save the batched state after every chunk")),
    "resume": (("--resume",), dict(action="store_true",
                                   help="continue from the newest checkpoint in --checkpoint-dir")),
    "devices": (("--devices",), dict(type=int, default=None, help="shard over the first N devices (default: all)")),
    "no_figures": (("--no-figures",), dict(action="store_true", help="with --out: skip the figures")),
    "quiet": (("--quiet",), dict(action="store_true", help="no progress output")),
    "progress_every": (("--progress-every",), dict(
        type=float, default=10.0, metavar="SECONDS",
        help="seconds between progress lines when stderr is not a terminal (default 10; 0: every chunk)")),
    "json": (("--json",), dict(default=None, metavar="OUT", help="write the results as JSON to OUT")),
    "geometry": (("--geometry",), dict(action="append", default=[], metavar="KEY=VALUE",
                                       help="override an AmosGeometry field of the MJX hexapod, e.g. walls=plane "
                                            "(repeatable; see docs/mjx_amos_cost.md)")),
}


def add_options(ap: argparse.ArgumentParser, *names: str, **changes: dict) -> argparse.ArgumentParser:
    """Add the common options ``names`` (keys of :data:`OPTIONS`) to ``ap``, in that order;
    ``changes[name]`` overrides that option's argparse keywords (a default, a help)."""
    for name in names:
        flags, kw = OPTIONS[name]
        kw = kw() if callable(kw) else kw
        ap.add_argument(*flags, **{**kw, **changes.get(name, {})})
    return ap


def parser(module: str, doc: str, *names: str, epilog_from: int = 1, **changes: dict) -> argparse.ArgumentParser:
    """The parser of ``python -m experiments.MODULE``: the docstring's first paragraph as its
    description, paragraphs ``epilog_from``.. as its epilog (None: no epilog), and the common
    options ``names`` (see :func:`add_options`)."""
    parts = (doc or "").split("\n\n")
    kw = {} if epilog_from is None else dict(formatter_class=argparse.RawDescriptionHelpFormatter,
                                               epilog="\n\n".join(parts[epilog_from:]))
    ap = argparse.ArgumentParser(prog=f"python -m experiments.{module}", description=parts[0], **kw)
    return add_options(ap, *names, **changes)


def load_cfg(args, extra=()):
    """The config of ``args.experiment`` with every ``--set`` (``args.sets``) and ``extra`` applied."""
    from lmnav.config import load_config

    return load_config(args.experiment, parse_sets(args.sets) + list(extra))


class CLIError(Exception):
    """A user error: printed as one line, exit code 2."""


def fail(msg: str):
    raise CLIError(msg)


def parse_sets(sets):
    from lmnav.params import ALIASES

    out = []
    for s in sets:
        if "=" not in s:
            fail(f"--set {s!r}: expected KEY=VALUE")
        k, v = s.split("=", 1)
        if not k.strip():
            fail(f"--set {s!r}: empty key")
        out.append(f"{ALIASES.get(k.strip(), k.strip())}={v}")
    return out


# Bounds of the integer options, by argparse dest (checked by check_args before any work).
INT_BOUNDS = {
    "seeds": (1, 1 << 20), "seed": (-(2**31), 2**32 - 1), "chunk_steps": (1, 2**31 - 1), "keep": (1, 10_000),
    "stop_after_chunks": (1, 2**31 - 1), "sample": (1, 1 << 20), "sample_seed": (0, 2**32 - 1),
    "devices": (1, 4096), "max_steps": (1, 2**31 - 1), "key": (-(2**31), 2**32 - 1), "steps": (1, 2**31 - 1),
    "epoch_cap": (1, 1_000_000), "repeats": (1, 10_000), "warmup": (0, 2**31 - 1), "loop_lanes": (1, 1 << 20),
    "loop_steps": (1, 2**31 - 1), "numpy_steps": (1, 2**31 - 1), "seeds_stats": (1, 1 << 20),
    "mjx_breakdown": (1, 1 << 20), "lane": (0, 1 << 20),
}


# Bounds of the float options, by argparse dest.
FLOAT_BOUNDS = {"progress_every": 0.0, "budget_s": 0.0}


def check_args(args) -> None:
    """The integer options of any CLI within their bounds (INT_BOUNDS), the float ones not
    negative (FLOAT_BOUNDS), a one-line error if not, so that no option reaches an int32
    conversion or an allocation unchecked."""
    for name, (lo, hi) in INT_BOUNDS.items():
        v = getattr(args, name, None)
        if v is None or isinstance(v, bool) or not isinstance(v, int):
            continue
        if v < lo and lo in (0, 1):
            fail(f"--{name.replace('_', '-')}: must be >= {lo}, got {v:,}")
        if not lo <= v <= hi:
            fail(f"--{name.replace('_', '-')}: must lie in {lo}..{hi:,}, got {v:,}")
    for name, lo in FLOAT_BOUNDS.items():
        v = getattr(args, name, None)
        if isinstance(v, float) and not v >= lo:
            fail(f"--{name.replace('_', '-')}: must be >= {lo:g} seconds, got {v}")


def _nearest_existing(p: Path) -> Path:
    q = p.absolute()
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def _probe_writable(p: Path, flag: str, target: Path) -> None:
    """Create and remove a file in the existing directory ``p`` (root ignores mode bits, a
    read-only mount or a full inode table does not: only a real write tells)."""
    import os
    import tempfile

    if not p.is_dir():
        fail(f"{flag}: cannot create {target}: {p} is not a directory")
    try:
        fd, tmp = tempfile.mkstemp(dir=p, prefix=".lmnav-write-check-")
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        fail(f"{flag}: {target} is not writable ({e.strerror or e})")


def check_out_dir(path, flag: str = "--out") -> None:
    """An output folder, checked BEFORE the work: not an existing file, and writable (it, or the
    nearest existing folder above it where it will be created). Creates nothing."""
    if path is None:
        return
    p = Path(path)
    if p.exists() and not p.is_dir():
        fail(f"{flag}: {p} exists and is not a directory")
    _probe_writable(_nearest_existing(p), flag, p)


def check_out_file(path, flag: str) -> None:
    """An output file (bench --json ...), checked BEFORE the work: not a folder, and its folder
    (or the nearest existing one above it) writable. Creates nothing."""
    if path is None:
        return
    p = Path(path)
    if p.is_dir():
        fail(f"{flag}: {p} is a directory; give a file name")
    if p.exists() and not p.is_file():
        fail(f"{flag}: {p} is not a regular file")
    _probe_writable(_nearest_existing(p.parent), flag, p)


def check_disjoint(a, flag_a: str, b, flag_b: str) -> None:
    """Refuse two folders of which one is, contains or lies inside the other (e.g. a checkpoint
    folder inside --out: the policies save keeps one step and would delete the checkpoints)."""
    if a is None or b is None:
        return
    pa, pb = Path(a).resolve(), Path(b).resolve()
    if pa == pb:
        fail(f"{flag_a} and {flag_b} are the same folder ({pa}); give two separate folders")
    if pa.is_relative_to(pb):
        fail(f"{flag_a} {a} lies inside {flag_b} {b}; give two separate folders")
    if pb.is_relative_to(pa):
        fail(f"{flag_b} {b} lies inside {flag_a} {a}; give two separate folders")


def check_lane_count(cfg, n_lanes: int, flag: str) -> None:
    """Refuse, before any work, a lane count that will not fit (lmnav.experiment.check_lanes)."""
    from lmnav.experiment import check_lanes
    from lmnav.params import params_from_config, static_from_config

    check_lanes(n_lanes, static_from_config(cfg), params_from_config(cfg), flag)


def check_dir_arg(path, flag: str, must_exist: bool = False) -> None:
    """A directory argument: refuse an existing non-directory (and a missing one if must_exist)."""
    if path is None:
        return
    p = Path(path)
    if p.exists() and not p.is_dir():
        fail(f"{flag}: {p} exists and is not a directory")
    if must_exist and not p.is_dir():
        fail(f"{flag}: no such directory {p}")


def _one_line(e: BaseException, limit: int = 600) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text if len(text) <= limit else text[: limit - 5] + " ...)"


def run_guarded(fn) -> int:
    """Run fn() -> exit code; user errors (CLIError, ConfigError, CheckpointError, OSError) print
    'error: ...' on one line and return 2; Ctrl-C returns 130."""
    from lmnav.config import ConfigError
    from lmnav.safeio import InputError

    try:
        return fn()
    except (CLIError, ConfigError, InputError) as e:
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("aborted", file=sys.stderr)
        return 130
    except OSError as e:  # cannot read or write a file (a full disk, a read-only folder): name it
        if getattr(e, "filename", None):
            print(f"error: {e.filename}: {e.strerror or _one_line(e)}", file=sys.stderr)
        else:
            print(f"error: {e.strerror or _one_line(e)}", file=sys.stderr)
        return 2
    except MemoryError:
        print("error: out of memory (use fewer seeds / lanes)", file=sys.stderr)
        return 2
    except Exception as e:  # errors from checkpoints that carry a user-facing message
        from lmnav.io.checkpoint import CheckpointError

        if isinstance(e, CheckpointError):
            print(f"error: {_one_line(e)}", file=sys.stderr)
            return 2
        raise


def write_json_report(path, obj) -> None:
    """Write a benchmark/study report as JSON (if a path was given) and say where."""
    if not path:
        return
    import json

    from lmnav.io.results import atomic_write_text

    atomic_write_text(path, json.dumps(obj, indent=1, default=float))
    print(f"wrote {path}")
