"""Progress lines for long batched runs: trials done (min/median/max over lanes), lanes
converged / finished / total, elapsed and an ETA.

Interactive terminals get one line redrawn in place; otherwise (CI, a pipe) a full line is
printed at most every ``every_s`` seconds. ``quiet=True`` prints nothing.

The ETA extrapolates the rate at which lanes finish; before any lane has finished it is
bounded by the epoch cap at the current trial rate of the slowest lane.
"""

from __future__ import annotations

import sys
import time


def _fmt_s(s: float) -> str:
    if s != s or s == float("inf"):
        return "?"
    s = int(s)
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:d}:{s % 60:02d}"


class Progress:
    def __init__(self, cap: int, quiet: bool = False, every_s: float = 10.0, stream=None, label: str = ""):
        self.cap, self.quiet, self.every_s = cap, quiet, every_s
        self.stream = stream or sys.stderr
        self.interactive = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.last = -1e9
        self.label = label
        self.lines = []

    def line(self, s: dict) -> str:
        el = s.get("elapsed_s", 0.0)
        rate = s["trials_max"] / el if el > 0 else 0.0
        eta_cap = (self.cap - s["trials_max"]) / rate if rate > 0 else float("inf")
        frac = s["done"] / max(s["total"], 1)
        eta = el * (1 - frac) / frac if frac > 0 else eta_cap
        eta = min(eta, eta_cap)
        return (f"{self.label}trials min/med/max {s['trials_min']}/{s['trials_median']:.0f}/{s['trials_max']} "
                f"| converged {s['converged']}/{s['total']} (finished {s['done']}) "
                f"| {s['steps']:,} steps | elapsed {_fmt_s(el)} | ETA {_fmt_s(eta)}")

    def __call__(self, s: dict) -> None:
        text = self.line(s)
        self.lines.append(text)
        if self.quiet:
            return
        now = time.monotonic()
        if self.interactive:
            self.stream.write("\r" + text[:200] + "\033[K")
            self.stream.flush()
        elif now - self.last >= self.every_s or s["done"] == s["total"]:
            self.stream.write(text + "\n")
            self.stream.flush()
            self.last = now

    def close(self) -> None:
        if self.interactive and not self.quiet and self.lines:
            self.stream.write("\n")
            self.stream.flush()
