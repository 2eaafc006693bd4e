"""The paper's figures (Figs. 2-4) with matplotlib's Agg canvas: no display, no pyplot state.

Every function renders one figure, writes it as PNG atomically (the bytes go to a temporary file
in the destination directory, then ``os.replace``) and returns the path.

* :func:`plot_arena` - the arena from above (Figs. 2a/3a/4a); :func:`draw_arena` into a given axes
* :func:`plot_weight_traces` - actor weights over trials (Figs. 2b/3c/4c)
* :func:`plot_ico_trace` - the ICO weight w1 over trials (Figs. 3b/4b)
* :func:`plot_condition_bars` - mean trials per condition, paper values marked (Fig. 2c)
* :func:`plot_histogram` - trials to convergence over seeds, paper mean +- sd marked
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Mapping, Optional, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrow, Patch, Polygon, Rectangle
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from lmnav.io.results import atomic_write_bytes

__all__ = [
    "plot_arena",
    "draw_arena",
    "plot_weight_traces",
    "plot_ico_trace",
    "plot_condition_bars",
    "plot_histogram",
    "box_corners",
]

_ROLE_STYLE = {
    # role: (face colour, edge colour)
    "subgoal": ("#d62728", "#7f1010"),
    "goal": ("#1f3fbf", "#0b1a5c"),
    "transmitter": ("#f2f2f2", "#2ca02c"),
    "unused": ("#bbbbbb", "#666666"),
}
_WALL_COLOUR = "#555555"
_BOX_COLOUR = "#8c6d46"


def _new_figure(size=(6.4, 4.8)) -> Figure:
    fig = Figure(figsize=size, dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=fig.dpi, bbox_inches="tight")
    out = atomic_write_bytes(Path(path), buf.getvalue())
    fig.clear()
    return out


def box_corners(centre, size, yaw_deg) -> np.ndarray:
    """(4, 2) corners of a box: ``size`` = (length along the box x axis, width), yaw CCW."""
    cx, cy = centre
    hl, hw = size[0] / 2.0, size[1] / 2.0
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.array([cx, cy])


# --------------------------------------------------------------------------------------------
# Arena (Figs. 2a / 3a / 4a)
# --------------------------------------------------------------------------------------------


def plot_arena(cfg, trajectory: Optional[np.ndarray], path, title: Optional[str] = None) -> Path:
    """Top view of ``cfg.arena``: walls, boxes, landmarks (with subgoal order), start pose, path.

    ``trajectory`` is an (N, 2) array of x, y (or None). Walls are drawn outside the inner faces
    with their thickness; boxes as rotated rectangles; landmarks as circles of their radius,
    labelled with their name and, for subgoals/goal, their order in ``cfg.arena.sequence``;
    transmitters and other inputs in a different colour; the start pose with a heading arrow.
    """
    fig = _new_figure((6.4, 6.4))
    draw_arena(fig.add_subplot(1, 1, 1), cfg, trajectory, title)
    return _save(fig, path)


def draw_arena(ax, cfg, trajectory: Optional[np.ndarray], title: Optional[str] = None, ghosts=(),
               legend: bool = True) -> None:
    """Draw the arena of :func:`plot_arena` into ``ax`` (also used for the learning animation);
    ``ghosts``: earlier paths ((N, 2) arrays), drawn thin and grey under ``trajectory``."""
    a = cfg.arena
    (x0, x1), (y0, y1), t = a.x_range, a.y_range, a.wall_thickness
    span = max(x1 - x0, y1 - y0)

    # walls: four rectangles outside the inner faces (corners covered by the west/east walls)
    walls = [
        (x0 - t, y0 - t, t, (y1 - y0) + 2 * t),  # west
        (x1, y0 - t, t, (y1 - y0) + 2 * t),  # east
        (x0, y0 - t, x1 - x0, t),  # south
        (x0, y1, x1 - x0, t),  # north
    ]
    for wx, wy, ww, wh in walls:
        ax.add_patch(Rectangle((wx, wy), ww, wh, facecolor=_WALL_COLOUR, edgecolor=_WALL_COLOUR, lw=0.5, zorder=2))

    for b in a.boxes:
        ax.add_patch(
            Polygon(box_corners(b.centre, b.size, b.yaw_deg), closed=True, facecolor=_BOX_COLOUR, edgecolor="black",
                    lw=0.8, alpha=0.85, zorder=2)
        )

    # RL inputs referring to landmarks (bearing/distance of a transmitter or a subgoal)
    inputs_of: dict[str, list[str]] = {}
    for inp in getattr(cfg, "inputs", ()):
        if inp.landmark is not None:
            inputs_of.setdefault(inp.landmark, []).append(inp.signal.replace("_filtered", "~"))
    order = {name: i + 1 for i, name in enumerate(a.sequence)}

    xs, ys = [x0 - t, x1 + t], [y0 - t, y1 + t]
    label_off = 0.02 * span
    for lm in a.landmarks:
        fc, ec = _ROLE_STYLE.get(lm.role, _ROLE_STYLE["unused"])
        px, py = lm.position
        ax.add_patch(Circle((px, py), lm.radius, facecolor=fc, edgecolor=ec, lw=1.2, zorder=4))
        # a ring of fixed screen size so that small spheres stay visible at arena scale
        ax.plot([px], [py], marker="o", ms=9, mfc="none", mec=ec, mew=1.2, zorder=4)
        text = lm.name
        if lm.name in order:
            text = f"{order[lm.name]}: {lm.name}"
        if lm.name in inputs_of:
            text += " [" + ", ".join(inputs_of[lm.name]) + "]"
        ax.annotate(text, (px, py), xytext=(6, 6), textcoords="offset points", fontsize=8, color=ec, zorder=6,
                    fontweight="bold" if lm.name in order else "normal",
                    bbox=dict(boxstyle="round,pad=0.15", facecolor="white", edgecolor="none", alpha=0.7))
        xs += [px - lm.radius - label_off, px + lm.radius + 6 * label_off]
        ys += [py - lm.radius - label_off, py + lm.radius + 2 * label_off]

    for g in ghosts:
        g = np.asarray(g, dtype=float)
        if g.ndim == 2 and len(g):
            ax.plot(g[:, 0], g[:, 1], color="#999999", lw=0.6, alpha=0.45, zorder=3)
    if trajectory is not None:
        tr = np.asarray(trajectory, dtype=float)
        if tr.ndim != 2 or tr.shape[1] < 2:
            raise ValueError(f"plot_arena: trajectory must be (N, 2), got shape {tr.shape}")
        if len(tr):
            ax.plot(tr[:, 0], tr[:, 1], color="#ff7f0e", lw=1.0, alpha=0.9, zorder=3)
            ok = np.isfinite(tr[:, :2]).all(axis=1)
            if ok.any():
                xs += [np.nanmin(tr[ok, 0]), np.nanmax(tr[ok, 0])]
                ys += [np.nanmin(tr[ok, 1]), np.nanmax(tr[ok, 1])]

    sx, sy, sh = cfg.robot.start
    L = 0.06 * span
    ax.plot([sx], [sy], marker="s", ms=7, color="black", zorder=5)
    ax.add_patch(
        FancyArrow(sx, sy, L * math.cos(math.radians(sh)), L * math.sin(math.radians(sh)), width=0.006 * span,
                   head_width=0.025 * span, head_length=0.025 * span, length_includes_head=True, color="black", zorder=5)
    )

    pad = 0.04 * span
    ax.set_xlim(min(xs) - pad, max(xs) + pad)
    ax.set_ylim(min(ys) - pad, max(ys) + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(title if title is not None else f"{cfg.name}: arena")

    handles = [
        Patch(facecolor=_WALL_COLOUR, label=f"wall ({t:g} m)"),
        Line2D([], [], marker="o", ls="none", mfc=_ROLE_STYLE["subgoal"][0], mec=_ROLE_STYLE["subgoal"][1], label="subgoal"),
        Line2D([], [], marker="o", ls="none", mfc=_ROLE_STYLE["goal"][0], mec=_ROLE_STYLE["goal"][1], label="goal"),
        Line2D([], [], marker=r"$\rightarrow$", ls="none", color="black", ms=12, label="start"),
    ]
    if a.boxes:
        handles.insert(1, Patch(facecolor=_BOX_COLOUR, edgecolor="black", label="box"))
    if any(lm.role == "transmitter" for lm in a.landmarks):
        handles.append(Line2D([], [], marker="o", ls="none", mfc=_ROLE_STYLE["transmitter"][0],
                              mec=_ROLE_STYLE["transmitter"][1], label="transmitter"))
    if any(lm.role == "unused" for lm in a.landmarks):
        handles.append(Line2D([], [], marker="o", ls="none", mfc=_ROLE_STYLE["unused"][0],
                              mec=_ROLE_STYLE["unused"][1], label="unused"))
    if trajectory is not None:
        handles.append(Line2D([], [], color="#ff7f0e", label="trajectory"))
    if len(ghosts):
        handles.append(Line2D([], [], color="#999999", lw=0.6, label="earlier tests"))
    if legend:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)


# --------------------------------------------------------------------------------------------
# Traces (Figs. 2b / 3b,c / 4b,c)
# --------------------------------------------------------------------------------------------


def plot_weight_traces(wa: np.ndarray, path, title: Optional[str] = None) -> Path:
    """Actor weights over trials: one thin line per unit that ever became non-zero.

    ``wa`` is (trials, N), row k = weights after trial k+1 (``History.wa`` cut to the trials run).
    """
    w = np.asarray(wa, dtype=float)
    if w.ndim != 2:
        raise ValueError(f"plot_weight_traces: wa must be (trials, N), got shape {w.shape}")
    active = np.flatnonzero(np.any(np.nan_to_num(w) != 0.0, axis=0))
    fig = _new_figure()
    ax = fig.add_subplot(1, 1, 1)
    trials = np.arange(1, w.shape[0] + 1)
    if active.size and w.shape[0]:
        lw = 0.8 if active.size < 50 else 0.4
        ax.plot(trials, w[:, active], lw=lw, alpha=0.8)
        ax.set_xlim(1, max(2, w.shape[0]))
    else:
        ax.text(0.5, 0.5, "no unit ever became non-zero", ha="center", va="center", transform=ax.transAxes)
    ax.axhline(0.0, color="black", lw=0.5)
    ax.set_xlabel("trial")
    ax.set_ylabel("actor weight $w_{A,i}$")
    ax.set_title(title if title is not None else "actor weights")
    ax.text(0.99, 0.01, f"{active.size} of {w.shape[1]} units non-zero; {w.shape[0]} trials", ha="right",
            va="bottom", fontsize=8, transform=ax.transAxes)
    ax.grid(True, lw=0.3, alpha=0.5)
    return _save(fig, path)


def plot_ico_trace(w1: np.ndarray, path, title: Optional[str] = None) -> Path:
    """The ICO weight w1 after each trial (``History.w1`` cut to the trials run)."""
    w = np.asarray(w1, dtype=float).reshape(-1)
    fig = _new_figure()
    ax = fig.add_subplot(1, 1, 1)
    trials = np.arange(1, w.size + 1)
    ax.plot(trials, w, color="#1f77b4", lw=1.2, marker="." if w.size < 60 else None)
    if w.size:
        ax.set_xlim(1, max(2, w.size))
        ax.text(0.99, 0.01, f"final $w_1$ = {w[-1]:.3f} after {w.size} trials", ha="right", va="bottom",
                fontsize=8, transform=ax.transAxes)
    ax.set_xlabel("trial")
    ax.set_ylabel("ICO weight $w_{1}$")
    ax.set_title(title if title is not None else "ICO weight")
    ax.grid(True, lw=0.3, alpha=0.5)
    return _save(fig, path)


# --------------------------------------------------------------------------------------------
# Statistics (Fig. 2c, histograms)
# --------------------------------------------------------------------------------------------


def _paper_mean(v):
    if v is None:
        return None
    if isinstance(v, Mapping):
        return v.get("mean")
    if hasattr(v, "mean") and not isinstance(v, (int, float, np.ndarray)):
        return v.mean
    return float(v)


def plot_condition_bars(means: Mapping[str, float], sds: Optional[Mapping[str, float]], paper: Optional[Mapping],
                        path, title: Optional[str] = None,
                        counts: Optional[Mapping[str, tuple[int, int]]] = None) -> Path:
    """Mean trials to convergence per condition (bars, +- sd), paper values marked (Fig. 2c).

    ``paper`` maps condition -> mean (a number, a dict with ``mean``, or a PaperValue); ``Config.paper``
    (a tuple of pairs) works too. ``counts`` maps condition -> (converged, n). A ``None`` mean (no
    run converged) draws no bar but a "0/n converged" mark ("no run converged" without counts).
    When no condition has a mean and no paper value is given, the figure has no y axis (there is
    nothing to measure) and says so.
    """
    if paper is not None and not isinstance(paper, Mapping):
        paper = dict(paper)
    names = list(means)
    fig = _new_figure((max(4.0, 1.4 * len(names) + 2.0), 4.8))
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(names))
    m = np.array([np.nan if means[n] is None else float(means[n]) for n in names])
    s = np.array([np.nan if (sds or {}).get(n) is None else float(sds[n]) for n in names])
    ax.bar(x, np.nan_to_num(m), yerr=np.where(np.isfinite(s), s, 0.0), capsize=6, color="#7aa6d6",
           edgecolor="black", lw=0.8, label="this reproduction (mean $\\pm$ sd)")
    for xi, mi, n in zip(x, m, names):
        if np.isfinite(mi):
            ax.annotate(f"{mi:.1f}", (xi, mi), xytext=(8, 2), textcoords="offset points", fontsize=8)
        else:
            c = (counts or {}).get(n)
            ax.annotate(f"{c[0]}/{c[1]}\nconverged" if c is not None else "no run\nconverged", (xi, 0.0),
                        xytext=(0, 4), textcoords="offset points", ha="center", va="bottom", fontsize=8,
                        color="#7f1010", bbox=dict(boxstyle="round,pad=0.2", facecolor="white", edgecolor="#7f1010"))
    has_paper = False
    if paper:
        pv = [_paper_mean(paper.get(n)) for n in names]
        px = [xi for xi, v in zip(x, pv) if v is not None]
        py = [float(v) for v in pv if v is not None]
        if px:
            has_paper = True
            ax.scatter(px, py, marker="D", s=60, color="#d62728", zorder=5, label="paper")
            for xi, yi in zip(px, py):
                ax.annotate(f"{yi:g}", (xi, yi), xytext=(-8, 2), textcoords="offset points", fontsize=8,
                            color="#d62728", ha="right")
    ax.set_xticks(x)
    ax.set_xticklabels([n.replace("_", " ") + (f"\n{counts[n][0]}/{counts[n][1]} converged"
                                                if counts and n in counts and np.isfinite(m[i]) else "")
                        for i, n in enumerate(names)])
    ax.set_title(title if title is not None else "mean trials until an optimal policy")
    if not np.isfinite(m).any() and not has_paper:  # nothing to measure: no axis with a made-up scale
        ax.set_ylim(0.0, 1.0)
        ax.set_yticks([])
        for side in ("left", "right", "top"):
            ax.spines[side].set_visible(False)
        ax.text(0.5, 0.6, "no run converged in any condition:\nno trials to convergence to show", ha="center",
                va="center", transform=ax.transAxes, fontsize=10)
        return _save(fig, path)
    ax.set_ylabel("trials to convergence")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(True, axis="y", lw=0.3, alpha=0.5)
    return _save(fig, path)


def _trial_bins(vals: np.ndarray, most: int = 30) -> np.ndarray:
    """Bin edges centred on the values trials to convergence can take: they are spaced by the
    test-trial period (their common step, found as the gcd of the differences), so a bin never
    falls between two possible values and a single run still gets a visible bar."""
    v = vals.astype(np.int64)
    lo, hi = int(v.min()), int(v.max())
    q = int(np.gcd.reduce(v - lo)) if hi > lo else 10
    q = max(q, 1)
    width = q * max(1, math.ceil((hi - lo + q) / (q * most)))
    return np.arange(lo - width / 2.0, hi + width, width)


def plot_histogram(trials: Sequence[Optional[int]], path, paper_mean: Optional[float] = None,
                   paper_sd: Optional[float] = None, title: Optional[str] = None) -> Path:
    """Histogram of trials to convergence; censored runs (None or -1) are counted in the legend."""
    vals = np.array([float(v) for v in trials if v is not None and np.isfinite(float(v)) and float(v) >= 0])
    n, n_cens = len(trials), len(trials) - vals.size
    fig = _new_figure()
    ax = fig.add_subplot(1, 1, 1)
    if paper_mean is not None and paper_sd is not None:
        ax.axvspan(paper_mean - paper_sd, paper_mean + paper_sd, color="#d62728", alpha=0.12,
                   label=f"paper $\\pm$ sd ({paper_sd:g})")
    if vals.size:
        ax.hist(vals, bins=_trial_bins(vals), color="#7aa6d6", edgecolor="black", lw=0.6,
                label=f"converged: {vals.size} of {n} (censored: {n_cens})")
        ax.axvline(vals.mean(), color="#1f3fbf", lw=1.5, ls="--", label=f"mean {vals.mean():.1f}, sd {vals.std():.1f}")
    else:
        ax.text(0.5, 0.5, f"no run converged ({n_cens} censored)", ha="center", va="center", transform=ax.transAxes)
    if paper_mean is not None:
        ax.axvline(paper_mean, color="#d62728", lw=1.5, label=f"paper mean {paper_mean:g}")
    ax.set_xlabel("trials to convergence")
    ax.set_ylabel("runs")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # run counts are whole numbers
    t = title if title is not None else "trials to convergence"
    ax.set_title(f"{t} (n={n}, censored={n_cens})")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", lw=0.3, alpha=0.5)
    return _save(fig, path)
