"""Shared CLI plumbing: clear one-line errors with exit code 2, no tracebacks."""

from __future__ import annotations

import sys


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
        out.append(f"{ALIASES.get(k.strip(), k.strip())}={v}")
    return out


def run_guarded(fn) -> int:
    from lmnav.config import ConfigError

    try:
        return fn()
    except (CLIError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("aborted", file=sys.stderr)
        return 130
    except Exception as e:  # errors from checkpoints etc. that carry a user-facing message
        from lmnav.io.checkpoint import CheckpointError

        if isinstance(e, CheckpointError):
            print(f"error: {e}", file=sys.stderr)
            return 2
        raise
