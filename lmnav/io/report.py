"""One self-contained HTML page per study: ``report.html`` in the ``--out`` directory.

Written by ``experiments.stats``, ``experiments.sweep`` and ``experiments.ablations`` (the same
page builder for all three): the statistics table beside the paper's and the authors' values,
every figure of the output directory (PNG, embedded as base64 ``data:`` URIs), a sortable
per-seed table and the provenance (config, overrides, command, commit, device, wall and compile
time). The page loads nothing from anywhere (no network, no external CSS or JS); a few lines of
inline JS sort the tables when a column header is clicked.

Every piece of text is escaped with :func:`html.escape`: condition names, config values and the
command line are user input.

The comparison with the authors' runs: where a reference value carries the per-run numbers
(a ``runs`` sequence, e.g. ``authors: {with_ico: {mean: .., runs: [..]}}`` in a future config)
the page gives the two-sample Kolmogorov-Smirnov statistic D between our converged runs and
theirs with its asymptotic p-value (:func:`ks_2samp`). The shipped configs hold the authors'
mean and sd only, and the page says so instead of inventing a comparison.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import math
import subprocess
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Sequence

import numpy as np

from lmnav.io.results import atomic_write_text

__all__ = ["REPORT_FILE", "ks_2samp", "table_html", "figures_html", "page", "git_commit", "study_report",
           "sweep_report", "ablations_report"]

REPORT_FILE = "report.html"

_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Helvetica,Arial,sans-serif;margin:1.5em auto;max-width:1200px;
padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.2em;border-bottom:1px solid #ccc;margin-top:1.6em}
h3{font-size:1.05em;margin-bottom:.3em}
table{border-collapse:collapse;margin:.4em 0 1em;font-size:.88em}
th,td{border:1px solid #ccc;padding:.2em .55em;text-align:right;white-space:nowrap}
thead th{white-space:normal;vertical-align:bottom}
th{background:#eef2f7}td.t,th.t{text-align:left}
table.sortable th{cursor:pointer;user-select:none}table.sortable th:after{content:' \\2195';color:#999}
tr.conv td{background:#f3faf3}tr.cens td{background:#fdf6ec}tr.div td{background:#fbeaea}
.figs{display:flex;flex-wrap:wrap;gap:1em}figure{margin:0;max-width:580px}
figure img{max-width:100%;border:1px solid #ddd}figcaption{font-size:.8em;color:#555}
.note{color:#555;font-size:.88em}.warn{color:#8a1c1c}
pre{background:#f7f7f7;padding:.6em;overflow-x:auto;font-size:.8em;max-height:30em}
.scroll{max-height:40em;max-width:100%;overflow:auto}
table.prov td{white-space:normal;overflow-wrap:anywhere}
.conds{display:flex;flex-wrap:wrap;gap:0 2.5em}.conds>div{max-width:560px}
"""

# Clicking a header sorts that table by the column (numbers numerically, "-" last); again: reversed.
_JS = """
document.querySelectorAll('table.sortable').forEach(function(t){
 t.querySelectorAll('th').forEach(function(th,i){th.addEventListener('click',function(){
  var b=t.tBodies[0],rows=Array.from(b.rows),asc=th.dataset.asc!=='1';
  t.querySelectorAll('th').forEach(function(h){delete h.dataset.asc});th.dataset.asc=asc?'1':'0';
  function key(r){var c=r.cells[i],v=c.dataset.v!==undefined?c.dataset.v:c.textContent.trim(),
   n=parseFloat(v);return [v===''||v==='-'?1:0,isNaN(n)?v:n]}
  rows.sort(function(x,y){var a=key(x),c=key(y);if(a[0]!==c[0])return a[0]-c[0];
   var r=(typeof a[1]==='number'&&typeof c[1]==='number')?a[1]-c[1]:String(a[1]).localeCompare(String(c[1]));
   return asc?r:-r});rows.forEach(function(r){b.appendChild(r)})})})});
"""


def esc(v: Any) -> str:
    return html.escape(str(v), quote=True)


def fmt(v: Any, digits: int = 2) -> str:
    """A cell value: '-' for None/NaN, integers as such, floats with ``digits`` decimals."""
    if v is None:
        return "-"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            return "-"
        return str(int(f)) if f.is_integer() and abs(f) < 1e15 and digits == 0 else f"{f:.{digits}f}"
    return str(v)


# --------------------------------------------------------------------------------------------
# Kolmogorov-Smirnov (two samples), without scipy
# --------------------------------------------------------------------------------------------


def _kolmogorov_sf(x: float) -> float:
    """P(K > x) of the Kolmogorov distribution: 2 sum_k (-1)^(k-1) exp(-2 k^2 x^2)."""
    if x <= 0:
        return 1.0
    if x < 0.27:  # the series converges slowly there; the value is 1 to 1e-16
        return 1.0
    s = sum((-1) ** (k - 1) * math.exp(-2.0 * k * k * x * x) for k in range(1, 101))
    return float(min(1.0, max(0.0, 2.0 * s)))


def ks_2samp(a: Sequence[float], b: Sequence[float]) -> Optional[dict]:
    """Two-sample KS statistic D = max |F_a - F_b| and its asymptotic p-value (with the
    Stephens small-sample correction); None when a sample is empty."""
    a = np.sort(np.asarray([float(v) for v in a if v is not None], float))
    b = np.sort(np.asarray([float(v) for v in b if v is not None], float))
    if a.size == 0 or b.size == 0:
        return None
    xs = np.concatenate([a, b])
    d = float(np.max(np.abs(np.searchsorted(a, xs, side="right") / a.size
                            - np.searchsorted(b, xs, side="right") / b.size)))
    ne = a.size * b.size / (a.size + b.size)
    lam = (math.sqrt(ne) + 0.12 + 0.11 / math.sqrt(ne)) * d
    return {"D": d, "p": _kolmogorov_sf(lam), "n_ours": int(a.size), "n_ref": int(b.size)}


# --------------------------------------------------------------------------------------------
# Page pieces
# --------------------------------------------------------------------------------------------


def table_html(columns: Optional[Sequence[str]], rows: Iterable[Sequence[Any]], sortable: bool = False,
               row_classes: Optional[Sequence[str]] = None, text_cols: Sequence[int] = (0,),
               cls: str = "") -> str:
    """An HTML table (no header row when ``columns`` is None); every header and cell is escaped.
    Cells may be (shown, sort value) pairs."""
    classes = " ".join(c for c in (cls, "sortable" if sortable else "") if c)
    out = [f'<table class="{esc(classes)}">' if classes else "<table>"]
    if columns is not None:
        out.append("<thead><tr>")
        out += [f'<th{" class=t" if i in text_cols else ""}>{esc(c)}</th>' for i, c in enumerate(columns)]
        out.append("</tr></thead>")
    out.append("<tbody>")
    for k, row in enumerate(rows):
        rc = row_classes[k] if row_classes is not None and row_classes[k] else ""
        out.append(f'<tr class="{esc(rc)}">' if rc else "<tr>")
        for i, cell in enumerate(row):
            shown, key = cell if isinstance(cell, tuple) else (cell, None)
            attr = "" if key is None else f' data-v="{esc(key)}"'
            out.append(f'<td{" class=t" if i in text_cols else ""}{attr}>{esc(fmt(shown))}</td>')
        out.append("</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def figures_html(paths: Iterable[Path]) -> str:
    """Every PNG embedded as a base64 data: URI, captioned with its file name."""
    items = []
    for p in paths:
        p = Path(p)
        data = base64.b64encode(p.read_bytes()).decode("ascii")
        items.append(f'<figure><img alt="{esc(p.name)}" src="data:image/png;base64,{data}">'
                     f"<figcaption>{esc(p.name)}</figcaption></figure>")
    if not items:
        return '<p class="note">no figures (written with --no-figures?)</p>'
    return '<div class="figs">' + "".join(items) + "</div>"


_FIG_ORDER = ("conditions", "hist_", "ablations", "heatmap_", "arena", "actor_weights", "ico_weight")


def _pngs(out: Path) -> list[Path]:
    """The PNGs of the output directory: statistics first, then the single-lane figures."""
    ps = [p for p in Path(out).glob("*.png") if p.is_file() and not p.name.startswith(".")]
    rank = lambda p: (next((i for i, k in enumerate(_FIG_ORDER) if p.name.startswith(k)), len(_FIG_ORDER)), p.name)  # noqa: E731
    return sorted(ps, key=rank)


def git_commit(start: Optional[Path] = None) -> str:
    """The commit of the checkout holding lmnav ('+ uncommitted changes' if dirty), else 'unknown'."""
    where = Path(start) if start is not None else Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        if head.returncode != 0 or not head.stdout.strip():
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
        return head.stdout.strip() + (" + uncommitted changes" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def provenance_html(items: Mapping[str, Any], config: Optional[Mapping] = None) -> str:
    rows = [(k, "-" if v is None else v) for k, v in items.items()]
    body = table_html(None, rows, text_cols=(0, 1), cls="prov")
    if config is not None:
        import yaml

        text = yaml.safe_dump(dict(config), sort_keys=False, default_flow_style=None, width=110)
        body += f"<details><summary>config (every --set applied)</summary><pre>{esc(text)}</pre></details>"
    return body


def page(title: str, sections: Sequence[tuple[str, str]], subtitle: str = "") -> str:
    """The whole page: ``sections`` are (heading, trusted HTML built with the helpers above)."""
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{esc(title)}</title><style>{_CSS}</style></head><body>", f"<h1>{esc(title)}</h1>"]
    if subtitle:
        parts.append(f'<p class="note">{esc(subtitle)}</p>')
    for head, body in sections:
        parts.append(f"<section><h2>{esc(head)}</h2>{body}</section>")
    parts.append(f"<script>{_JS}</script></body></html>\n")
    return "\n".join(parts)


def _write(out: Path, title: str, sections, subtitle: str) -> Path:
    return atomic_write_text(Path(out) / REPORT_FILE, page(title, sections, subtitle))


def _stamp() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def _command(module: str, argv: Optional[Sequence[str]]) -> Optional[str]:
    import shlex

    return None if argv is None else shlex.join(["python", "-m", module, *map(str, argv)])


def _ref(v) -> dict:
    import dataclasses

    if v is None:
        return {}
    if isinstance(v, Mapping):
        return dict(v)
    if dataclasses.is_dataclass(v):
        return {f.name: getattr(v, f.name) for f in dataclasses.fields(v)} | (
            {"runs": v.runs} if hasattr(v, "runs") else {})
    return {"mean": float(v)}


def _secs(v) -> str:
    return "-" if v is None else f"{float(v):.1f} s"


# --------------------------------------------------------------------------------------------
# experiments.stats
# --------------------------------------------------------------------------------------------


def _tests_of(history: Mapping, lane: int, n_epochs: int, first_epoch: int = 0) -> list[tuple[int, int]]:
    """(E, phases reached) of every test trial of one lane (history arrays (lanes, cap))."""
    if not history or "test" not in history:
        return []
    test = np.asarray(history["test"][lane][:n_epochs]).astype(bool)
    reached = np.asarray(history["reached"][lane][:n_epochs])
    return [(int(i) + first_epoch, int(reached[i])) for i in np.flatnonzero(test)]


def _stopped(tests, n_phases: int, sequence: Sequence[str]) -> tuple[str, Optional[float]]:
    """Where the test trials stopped: the phase most of the last 20 tests ended in (as in
    ``study.stuck_phase``), named by the target not reached."""
    if not tests:
        return "no test trial", None
    tail = [r for _, r in tests[-20:]]
    ph = int(np.bincount(tail).argmax())
    what = "final goal reached" if ph >= n_phases else f"phase {ph} (before {sequence[ph] if ph < len(sequence) else '?'})"
    return what, float(ph)


def study_report(cfg, res, out, argv: Optional[Sequence[str]] = None, sets: Sequence[str] = ()) -> Path:
    """report.html of an ``experiments.stats`` study (``res``: a finished StudyResult)."""
    from lmnav.study import condition_summaries, speedup

    out = Path(out)
    summ = condition_summaries(res)
    paper, authors = {k: _ref(v) for k, v in cfg.paper}, {k: _ref(v) for k, v in cfg.authors}
    seq = list(cfg.arena.sequence)
    n_ph = len(seq)
    keys = ("n", "converged", "mean", "sd", "median", "min", "max")
    blocks = []
    for c in res.condition_names:
        s, p, a = summ[c], paper.get(c, {}), authors.get(c, {})
        rows = [(k, s.get(k), p.get(k), a.get(k)) for k in keys]
        rows += [("epoch cap hit", len(s["capped_seeds"]), None, None), ("diverged", s["diverged"], None, None),
                 ("mean final w1", s["w1_mean"], None, None), ("median max |w_A|", s["actor_absmax_median"], None, None)]
        blocks.append(f"<div><h3>{esc(c)}</h3>" + table_html(["", "ours", "paper", "authors' files"], rows))
        src = [f"{lab}: {r['source']}" for lab, r in (("paper", p), ("authors", a)) if r.get("source")]
        if src:
            blocks.append(f'<p class="note">{esc("; ".join(src))}</p>')
        runs = a.get("runs")
        if runs:
            ks = ks_2samp([t for t in s["trials"] if t is not None], runs)
            blocks.append("<p>" + ("KS comparison impossible: no converged run of ours" if ks is None else esc(
                f"two-sample Kolmogorov-Smirnov vs the authors' {ks['n_ref']} runs: D = {ks['D']:.3f}, "
                f"p = {ks['p']:.3g} (ours: {ks['n_ours']} converged runs)")) + "</p>")
        elif a:
            blocks.append('<p class="note">The config holds the authors\' mean and sd only, not their per-run '
                          "numbers: no distribution (KS) comparison is possible.</p>")
        blocks.append("</div>")
    blocks = ['<div class="conds">', *blocks, "</div>"]
    sp = speedup(summ)
    if sp is not None:
        ref = (paper["without_ico"]["mean"] / paper["with_ico"]["mean"]
               if "with_ico" in paper and "without_ico" in paper else None)
        blocks.append(f"<p>{esc(f'speed-up without/with ICO: {sp:.2f}' + (f' (paper {ref:.2f})' if ref else ''))}</p>")
    blocks.append('<p class="note">sd: population (ddof=0) over the converged runs; censored runs (epoch cap) '
                  "count in n only; a diverged run (non-finite weights) never counts as converged.</p>")

    cols = ["condition", "seed", "status", "trials", "epochs run", "tests", "last test reached",
            "best test reached", "where the tests stopped", "final w1", "max |w_A|"]
    rows, classes = [], []
    first = cfg.learning.first_epoch
    for i, (sd, c) in enumerate(zip(res.seeds, res.conditions)):
        t = res.trials[i]
        status = "diverged" if res.diverged[i] else ("converged" if t is not None else "epoch cap")
        tests = _tests_of(res.history, i, int(res.epochs[i]), first)
        where, where_key = _stopped(tests, n_ph, seq) if t is None and not res.diverged[i] else (
            ("converged" if t is not None else "diverged"), None)
        wa = np.asarray(res.weights[i, 1], float)
        rows.append((c, int(sd), status, t, int(res.epochs[i]), len(tests),
                     (f"{tests[-1][1]}/{n_ph}", tests[-1][1]) if tests else None,
                     (f"{max(r for _, r in tests)}/{n_ph}", max(r for _, r in tests)) if tests else None,
                     (where, where_key), float(res.w1[i]),
                     float(np.abs(wa).max()) if np.isfinite(wa).all() else None))
        classes.append({"converged": "conv", "epoch cap": "cens"}.get(status, "div"))
    per_seed = ('<p class="note">Click a column header to sort. Test trials are the greedy trials '
                f"(E = 0, 10, 20, ...); reached counts the targets of {esc(', '.join(seq))}.</p>"
                '<div class="scroll">' + table_html(cols, rows, sortable=True, row_classes=classes,
                                                    text_cols=(0, 2, 8)) + "</div>")
    trace = res.extra.get("trace")
    prov = {"experiment": cfg.name, "physics": res.physics, "seeds per condition": len(res.lanes_of(res.condition_names[0])),
            "base seed": res.extra.get("seed", 0), "overrides (--set)": " ".join(sets) or "none",
            "command": _command("experiments.stats", argv), "commit": git_commit(), "device": res.device,
            "wall time": _secs(res.wall_s) + (f" (all sessions {_secs(res.extra.get('elapsed_total_s'))})"
                                              if res.extra.get("resumed_from_chunk") is not None else ""),
            "compile time": _secs(res.compile_s), "chunk steps": res.extra.get("chunk_steps"),
            "resumed after chunk": res.extra.get("resumed_from_chunk"),
            "max control steps per lane": f"{int(np.asarray(res.total_steps).max()):,}",
            "figure lane re-run bitwise equal": None if not trace else trace.get("bitwise_equal"),
            "written": _stamp()}
    from lmnav.config import config_to_dict

    sections = [("Trials to convergence", "".join(blocks)), ("Figures", figures_html(_pngs(out))),
                ("Per seed", per_seed), ("Provenance", provenance_html(prov, config_to_dict(cfg)))]
    return _write(out, f"lmnav {cfg.name}: statistics study", sections,
                  f"{len(res.trials)} runs ({res.physics}) on {res.device}")


# --------------------------------------------------------------------------------------------
# experiments.sweep
# --------------------------------------------------------------------------------------------


_COUNTS = ("n", "converged", "diverged", "min", "max", "trials", "epochs", "seed", "config")


def _whole(v):
    """A count or trial number read back from a float column: an int, None where NaN."""
    if v is None or isinstance(v, bool):
        return v
    f = float(v)
    return int(f) if math.isfinite(f) and f.is_integer() else (None if not math.isfinite(f) else f)


def sweep_report(cfg, res, out, argv: Optional[Sequence[str]] = None, sets: Sequence[str] = ()) -> Path:
    """report.html of an ``experiments.sweep`` run (``res``: a SweepResult)."""
    out = Path(out)
    t = res.table
    keys = list(res.keys)
    cols = ["condition", *keys, "n", "converged", "converged_fraction", "mean", "sd", "median", "min", "max",
            "w1_mean", "diverged"]
    cols = [c for c in cols if c in t.columns]
    paper, authors = {k: _ref(v) for k, v in cfg.paper}, {k: _ref(v) for k, v in cfg.authors}
    refs = [f"{c}: paper {fmt(paper.get(c, {}).get('mean'), 1)}, authors' files {fmt(authors.get(c, {}).get('mean'), 1)}"
            f" ± {fmt(authors.get(c, {}).get('sd'), 1)}" for c in dict.fromkeys(res.conditions)
            if c in paper or c in authors]
    table = ('<p class="note">One row per configuration; mean/sd/median over the converged seeds only (a cell '
             "with few converged seeds is biased towards fast seeds). Click a header to sort.</p>"
             + table_html(cols, [[_whole(r[c]) if c in _COUNTS else r[c] for c in cols]
                                 for r in t.to_dict(orient="records")], sortable=True, text_cols=(0,)))
    if refs:
        table += f'<p class="note">At the config defaults: {esc("; ".join(refs))}</p>'
    ps = res.per_seed
    pcols = [c for c in ["config", "condition", *keys, "seed", "trials", "converged", "diverged", "epochs", "w1"]
             if c in ps.columns]
    rows, classes = [], []
    n_ph = len(cfg.arena.sequence)
    for L, r in enumerate(ps.to_dict(orient="records")):
        tests = _tests_of(res.history, L, int(res.epochs[L]), cfg.learning.first_epoch)
        wa = np.asarray(res.weights[L, 1], float)
        rows.append([_whole(r[c]) if c in _COUNTS else r[c] for c in pcols] + [
            (f"{tests[-1][1]}/{n_ph}", tests[-1][1]) if tests else None,
            float(np.abs(wa).max()) if np.isfinite(wa).all() else None])
        classes.append("div" if r.get("diverged") else ("conv" if r.get("converged") else "cens"))
    per_seed = '<div class="scroll">' + table_html(pcols + ["last test reached", "max |w_A|"], rows, sortable=True,
                                                   row_classes=classes, text_cols=(1,)) + "</div>"
    m = res.metadata()
    prov = {"experiment": cfg.name, "kind": m["kind"], "swept keys": ", ".join(keys),
            "configurations": m["configurations"], "seeds per configuration": m["seeds"], "base seed": m["seed"],
            "epoch cap": m["epoch_cap"], "overrides (--set)": " ".join(sets) or "none",
            "command": _command("experiments.sweep", argv), "commit": git_commit(), "device": m["device"],
            "wall time": _secs(m["wall_s"]), "compile time": _secs(m["compile_s"]),
            "lane-steps/s": f"{m['lane_steps_per_s']:,.0f}", "written": _stamp()}
    from lmnav.config import config_to_dict

    sections = [("Table", table), ("Figures", figures_html(_pngs(out))), ("Per seed", per_seed),
                ("Provenance", provenance_html(prov, config_to_dict(cfg)))]
    return _write(out, f"lmnav {cfg.name}: sweep of {', '.join(keys)}", sections,
                  f"{m['configurations']} configurations x {m['seeds']} seeds on {m['device']}")


# --------------------------------------------------------------------------------------------
# experiments.ablations
# --------------------------------------------------------------------------------------------


def ablations_report(cfg, condition: str, rows: Sequence[Mapping], lanes: Sequence[Mapping], out,
                     skipped: Optional[Mapping] = None, argv: Optional[Sequence[str]] = None,
                     sets: Sequence[str] = (), groups: Sequence[Mapping] = (),
                     variants: Optional[Mapping] = None) -> Path:
    """report.html of an ``experiments.ablations`` run: ``rows`` as in ablations.csv, ``lanes`` as
    in ablations_lanes.csv, ``groups`` the batched calls ({members, wall_s, compile_s, device})."""
    out = Path(out)
    paper, authors = {k: _ref(v) for k, v in cfg.paper}, {k: _ref(v) for k, v in cfg.authors}
    cols = ["variant", "overrides", "n", "converged", "mean", "sd", "median", "min", "max", "diverged",
            "mean w1", "median max |w_A|"]
    trs = []
    for r in rows:
        ov = " ".join((variants or {}).get(r["variant"], [])) or ("(the default)" if r["variant"] == "code" else "-")
        trs.append([r["variant"], ov, r["n"], (f"{round(r['converged_fraction'] * r['n'])}/{r['n']}",
                                               r["converged_fraction"]), r["mean"], r["sd"], r["median"], r["min"],
                    r["max"], r["diverged"], r["w1_mean"], r["wa_absmax_median"]])
    body = table_html(cols, trs, sortable=True, text_cols=(0, 1))
    p, a = paper.get(condition, {}), authors.get(condition, {})
    if p or a:
        body += "<p>" + esc(f"{condition}: paper {fmt(p.get('mean'), 1)} ± {fmt(p.get('sd'), 1)}; authors' files "
                            f"{fmt(a.get('mean'), 1)} ± {fmt(a.get('sd'), 1)}"
                            + (f" ({a['source']})" if a.get("source") else "")) + "</p>"
    code = next((r for r in rows if r["variant"] == "code"), None)
    runs = a.get("runs")
    if runs and code is not None:
        ks = ks_2samp([ln["trials"] for ln in lanes if ln["variant"] == "code" and ln["trials"] is not None], runs)
        if ks is not None:
            text = f"code vs the authors' {ks['n_ref']} runs: two-sample KS D = {ks['D']:.3f}, p = {ks['p']:.3g}"
            body += f"<p>{esc(text)}</p>"
    elif a:
        body += ('<p class="note">The config holds the authors\' mean and sd only, not their per-run numbers: '
                 "no distribution (KS) comparison is possible.</p>")
    for n, same in (skipped or {}).items():
        body += f'<p class="note">{esc(f"{n} is the same configuration as {same} here and was not run twice.")}</p>'
    lcols = ["variant", "seed", "status", "trials", "epochs", "last test reached", "final w1", "max |w_A|",
             "control steps"]
    n_ph = len(cfg.arena.sequence)
    lrows, classes = [], []
    for ln in lanes:
        st = "diverged" if ln["diverged"] else ("converged" if ln["trials"] is not None else "epoch cap")
        last = ln.get("last_reached")
        lrows.append([ln["variant"], ln["seed"], st, ln["trials"], ln["epochs"],
                      (f"{last}/{n_ph}", last) if last is not None else None, ln["w1"], ln["wa_absmax"],
                      ln["total_steps"]])
        classes.append({"converged": "conv", "epoch cap": "cens"}.get(st, "div"))
    per_seed = '<div class="scroll">' + table_html(lcols, lrows, sortable=True, row_classes=classes,
                                                   text_cols=(0, 2)) + "</div>"
    if not groups:  # the batched calls, as recorded on the lanes by experiments.ablations
        groups = list({id(ln["group"]): ln["group"] for ln in lanes if ln.get("group")}.values())
    g_rows = [["+".join(g["members"]), g["lanes"], g["device"], _secs(g["wall_s"]), _secs(g["compile_s"])]
              for g in groups]
    prov = {"experiment": cfg.name, "base condition": condition, "overrides (--set)": " ".join(sets) or "none",
            "command": _command("experiments.ablations", argv), "commit": git_commit(),
            "device": ", ".join(sorted({g["device"] for g in groups})) or "- (merged from files)",
            "wall time": _secs(sum(g["wall_s"] for g in groups)) if groups else "- (merged from files)",
            "compile time": _secs(sum(g["compile_s"] for g in groups)) if groups else "- (merged from files)",
            "written": _stamp()}
    from lmnav.config import config_to_dict

    prov_html = provenance_html(prov, config_to_dict(cfg))
    if g_rows:
        prov_html += "<h3>batched calls</h3>" + table_html(["variants", "lanes", "device", "wall", "compile"], g_rows,
                                                           text_cols=(0, 2))
    sections = [("Variants", body), ("Figures", figures_html(_pngs(out))), ("Per seed", per_seed),
                ("Provenance", prov_html)]
    return _write(out, f"lmnav {cfg.name}: ablations ({condition})", sections,
                  f"{len(lanes)} runs in {len(rows)} variants")
