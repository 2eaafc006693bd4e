"""Progress lines for long batched runs: trials done (min/median/max over lanes), lanes
converged / finished / diverged / total, control steps, elapsed and an ETA.

Interactive terminals get one line redrawn in place; otherwise (CI, a pipe, a log file) a full
line is printed at most every ``every_s`` seconds, plus the last line of the run (when every lane
has finished, or on :meth:`Progress.close` after an early stop). ``quiet=True`` prints nothing
(the lines are still kept in ``.lines``).

The summary dict is what ``lmnav.runner.progress_summary`` returns plus ``elapsed_s`` (and,
optionally, ``diverged``, ``width``): see :meth:`Progress.line`.

ETA: the smaller of two estimates, both extrapolating the rates seen so far: (a) the rate at which
lanes finish, (b) an upper bound: the slowest lane (fewest trials) reaching the epoch cap at its
mean trial rate. Before any lane has finished and before the slowest lane has ended a trial it is
unknown ("?"). The elapsed time includes the compilation of narrower batches after lanes finish,
so the ETA is a rough guide, not a promise.
"""

from __future__ import annotations

import math
import shutil
import sys
import time

__all__ = ["Progress", "format_duration", "eta_seconds"]


def format_duration(s: float) -> str:
    """m:ss, or h:mm:ss from one hour on; '?' for NaN / infinity."""
    if s is None or s != s or s in (float("inf"), float("-inf")):
        return "?"
    s = max(0, int(round(s)))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:d}:{s % 60:02d}"


_fmt_s = format_duration  # backwards-compatible name


def eta_seconds(s: dict, cap: int) -> float:
    """Seconds left (see the module docstring); 0 when every lane has finished, inf if unknown."""
    total, done = max(int(s["total"]), 1), int(s["done"])
    if done >= total:
        return 0.0
    el = float(s.get("elapsed_s", 0.0))
    if el <= 0:
        return math.inf
    frac = done / total
    eta_frac = el * (1.0 - frac) / frac if frac > 0 else math.inf
    tmin = int(s["trials_min"])
    eta_cap = (cap - tmin) * el / tmin if tmin > 0 else math.inf
    return max(0.0, min(eta_frac, eta_cap))


class Progress:
    """Callable progress printer: ``prog(summary)`` after every chunk, ``prog.close()`` at the end."""

    def __init__(self, cap: int, quiet: bool = False, every_s: float = 10.0, stream=None, label: str = ""):
        if every_s < 0:
            raise ValueError(f"Progress: every_s must be >= 0, got {every_s}")
        self.cap, self.quiet, self.every_s = int(cap), bool(quiet), float(every_s)
        self.stream = stream if stream is not None else sys.stderr
        self.interactive = bool(getattr(self.stream, "isatty", lambda: False)())
        self.last = -math.inf
        self.label = label
        self.lines: list[str] = []
        self._pending = False  # the newest line has not been printed (non-interactive)

    def line(self, s: dict, width: int | None = None) -> str:
        """The progress line; with ``width``, the longest form that fits in ``width`` columns,
        shortening and dropping the middle fields first, so the ETA is always shown."""
        el = float(s.get("elapsed_s", 0.0))
        div = s.get("diverged")
        lanes = f"converged {s['converged']}/{s['total']}, finished {s['done']}/{s['total']}"
        if div is not None:
            lanes += f", diverged {div}"
        prefix = self.label if not self.label or self.label.endswith((" ", ":")) else f"{self.label}: "
        eta = format_duration(eta_seconds(s, self.cap))
        full = (f"{prefix}trials min/med/max {s['trials_min']}/{s['trials_median']:.0f}/{s['trials_max']} "
                f"(cap {self.cap}) | {lanes} | {s['steps']:,} steps | elapsed {format_duration(el)} | ETA {eta}")
        if width is None or len(full) <= width:
            return full
        trials = f"trials {s['trials_min']}/{s['trials_median']:.0f}/{s['trials_max']}/{self.cap}"
        short_lanes = f"conv {s['converged']}/{s['total']} done {s['done']}" + (f" div {div}" if div else "")
        tail = f"el {format_duration(el)} | ETA {eta}"
        for form in (f"{prefix}{trials} | {short_lanes} | {s['steps']:,} steps | {tail}",
                     f"{prefix}{trials} | {short_lanes} | {tail}",
                     f"{trials} | {short_lanes} | {tail}",
                     f"{trials} | {tail}", f"done {s['done']}/{s['total']} | ETA {eta}", f"ETA {eta}"):
            if len(form) <= width:
                return form
        return f"ETA {eta}"[:width]

    def __call__(self, s: dict) -> None:
        text = self.line(s)
        self.lines.append(text)
        if self.quiet:
            return
        if self.interactive:
            width = max(20, shutil.get_terminal_size((120, 24)).columns - 1)
            self.stream.write("\r" + self.line(s, width) + "\033[K")
            self.stream.flush()
            return
        now = time.monotonic()
        if now - self.last >= self.every_s or s["done"] >= s["total"]:
            self.stream.write(text + "\n")
            self.stream.flush()
            self.last = now
            self._pending = False
        else:
            self._pending = True

    def close(self) -> None:
        """End the redrawn line (tty) or print the newest line if it was held back (non-tty)."""
        if self.quiet or not self.lines:
            return
        if self.interactive:
            self.stream.write("\n")
        elif self._pending:
            self.stream.write(self.lines[-1] + "\n")
            self._pending = False
        self.stream.flush()
