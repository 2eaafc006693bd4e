"""Shared CLI plumbing: clear one-line errors with exit code 2, no tracebacks."""

from __future__ import annotations

import sys
from pathlib import Path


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

    try:
        return fn()
    except (CLIError, ConfigError) as e:
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("aborted", file=sys.stderr)
        return 130
    except OSError as e:  # cannot read or write a file given on the command line
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        print(f"error: {e.strerror or _one_line(e)}{where}", file=sys.stderr)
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

    with open(path, "w") as f:
        json.dump(obj, f, indent=1, default=float)
    print(f"wrote {path}")
