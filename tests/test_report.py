"""lmnav.io.report without a run: escaping, the KS statistic, a study page from a hand-made result,
and the small figure fixes (0/n marks, integer run counts, no axis when nothing converged).

The pages of real runs are checked where those runs already happen: test_replay.py (stats),
test_sweep.py (sweep) and test_ablations.py (ablations)."""

from __future__ import annotations

import dataclasses

import matplotlib.text
import numpy as np
import pytest
from matplotlib.figure import Figure

from lmnav.config import config_from_dict, config_to_dict, load_config
from lmnav.experiment import StudyResult
from lmnav.io import plots, report
from report_check import check_report, parse_report

EVIL = '<img src=x onerror="alert(1)">&"'


def test_table_escapes_every_cell_and_header():
    html = report.table_html([EVIL, "b"], [[EVIL, 1.5], [("shown<", 3), None]], sortable=True)
    assert "<img" not in html and "&lt;img src=x" in html
    assert 'data-v="3"' in html and "shown&lt;" in html and ">-<" in html
    page = report.page(EVIL, [(EVIL, html)], subtitle=EVIL)
    p = parse_report_text(page)
    assert not p.images and not p.links and p.h2 == [EVIL]


def parse_report_text(text):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "r.html"
        f.write_text(text)
        return parse_report(f)


def test_ks_2samp():
    assert report.ks_2samp([], [1]) is None
    same = report.ks_2samp([1, 2, 3, 4], [1, 2, 3, 4])
    assert same["D"] == 0.0 and same["p"] == 1.0
    apart = report.ks_2samp(range(10), range(100, 110))
    assert apart["D"] == 1.0 and apart["p"] < 1e-3
    rng = np.random.default_rng(0)
    a, b = rng.normal(0, 1, 40), rng.normal(0.8, 1, 50)
    r = report.ks_2samp(a, b)
    diff = np.abs(np.searchsorted(np.sort(a), np.r_[a, b], side="right") / 40
                  - np.searchsorted(np.sort(b), np.r_[a, b], side="right") / 50).max()
    assert r["D"] == pytest.approx(diff)
    scipy_stats = pytest.importorskip("scipy.stats")
    ref = scipy_stats.ks_2samp(a, b, method="asymp")
    assert r["D"] == pytest.approx(ref.statistic) and r["p"] == pytest.approx(ref.pvalue, rel=0.1)


def _result(cfg, names):
    """A finished StudyResult by hand: 3 seeds per condition; seed 1 of the first condition hit
    the cap in phase 1, seed 2 of the second diverged."""
    conds = [c for c in names for _ in range(3)]
    n, cap = len(conds), 40
    trials = [31, None, 45, 60, 71, None]
    hist = {k: np.zeros((n, cap), np.int32) for k in ("steps", "reached", "test")}
    hist["test"][:, ::10] = 1
    hist["reached"][:] = 1
    hist["reached"][[0, 2, 3, 4], 30] = 3
    w = np.full((n, 2, 8), 0.25, np.float32)
    w[5] = np.nan
    return StudyResult(experiment=cfg.name, physics="kinematic", conditions=conds, seeds=[0, 1, 2] * 2,
                       condition_names=list(names), trials=trials,
                       converged=np.array([t is not None for t in trials]), diverged=np.array([0, 0, 0, 0, 0, 1], bool),
                       epochs=np.array([32, 40, 46, 61, 72, 12]), total_steps=np.arange(n) * 1000 + 5,
                       w1=np.array([0.2, 0.1, 0.3, 0.0, 0.0, np.nan]), weights=w, history=hist, wall_s=3.25,
                       compile_s=1.5, device="cpu:cpu", extra={"seed": 0, "chunk_steps": 3000})


def test_study_page_from_a_hand_made_result(tmp_path):
    base = load_config("exp1")
    d = config_to_dict(base)
    d["conditions"] = {EVIL: {"ico.enabled": True}, "without_ico": {"ico.enabled": False}}
    d["authors"] = {EVIL: {"mean": 50.0, "sd": 20.0, "source": EVIL}}
    d["paper"] = {}
    cfg = config_from_dict(d)
    res = _result(cfg, [EVIL, "without_ico"])
    plots.plot_histogram([31, 45, None], tmp_path / "hist_x.png")
    f = report.study_report(cfg, res, tmp_path, argv=["exp1", "--set", f"name={EVIL}"], sets=[f"x={EVIL}"])
    text = f.read_text()
    assert "<img src=x" not in text and text.count("&lt;img src=x") >= 4
    page = check_report(f, n_images=1, sections=("Trials to convergence", "Figures", "Per seed", "Provenance"),
                        per_seed_rows=6)
    seeds = next(t for t in page.tables if "sortable" in t["cls"])
    assert seeds["head"][:4] == ["condition", "seed", "status", "trials"]
    status = [r[2] for r in seeds["rows"]]
    assert status == ["converged", "epoch cap", "converged", "converged", "converged", "diverged"]
    assert seeds["rows"][1][8] == "phase 1 (before S2)"  # where the censored seed's tests stopped
    stats = [t for t in page.tables if t["head"][:3] == ["", "ours", "paper"]]
    assert len(stats) == 2
    rows = {r[0]: r[1:] for r in stats[0]["rows"]}
    assert rows["n"][0] == "3" and rows["converged"][0] == "2" and rows["mean"][0] == "38.00"
    assert rows["mean"][2] == "50.00" and rows["sd"][2] == "20.00"  # the authors' column
    assert "no distribution (KS) comparison is possible" in "".join(page.text)


def test_study_page_ks_with_per_run_reference(tmp_path):
    cfg = load_config("exp1")

    @dataclasses.dataclass(frozen=True)
    class WithRuns:
        mean: float
        sd: float
        source: str
        runs: tuple

    cfg = dataclasses.replace(cfg, authors=(("with_ico", WithRuns(40.0, 5.0, "test", (31, 45, 50, 60))),))
    res = _result(cfg, ["with_ico", "without_ico"])
    page = parse_report(report.study_report(cfg, res, tmp_path))
    text = "".join(page.text)
    assert "two-sample Kolmogorov-Smirnov vs the authors' 4 runs: D = 0.500" in text


# --------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------


@pytest.fixture
def drawn(monkeypatch):
    """Every figure saved during the test: (texts, [(y ticks, y tick labels visible)] per axes)."""
    seen = []
    orig = Figure.savefig

    def spy(self, *a, **k):
        seen.append(([t.get_text() for t in self.findobj(matplotlib.text.Text)],
                     [list(ax.get_yticks()) for ax in self.axes]))
        return orig(self, *a, **k)

    monkeypatch.setattr(Figure, "savefig", spy)
    return seen


def test_bars_mark_conditions_without_a_converged_run(tmp_path, drawn):
    plots.plot_condition_bars({"a": 10.0, "b": None}, {"a": 2.0}, None, tmp_path / "b.png",
                              counts={"a": (3, 4), "b": (0, 4)})
    assert "0/4\nconverged" in drawn[-1][0]
    plots.plot_condition_bars({"a": None, "b": None}, None, None, tmp_path / "none.png",
                              counts={"a": (0, 2), "b": (0, 2)})
    texts, yticks = drawn[-1]
    assert yticks == [[]] and any("no run converged in any condition" in t for t in texts)
    assert "trials to convergence" not in texts  # no y label on an axis without a scale


def test_histogram_counts_runs_in_whole_numbers(tmp_path, drawn):
    plots.plot_histogram([31, 45, 47, None], tmp_path / "h.png")
    ticks = drawn[-1][1][0]
    assert ticks and all(float(t).is_integer() for t in ticks)


def test_trials_heatmap_shows_converged_per_cell(tmp_path, drawn):
    import pandas as pd

    from lmnav import sweep as sw

    t = pd.DataFrame({"condition": "with_ico", "exploration.zeta": [0.3, 0.3, 0.6, 0.6], "ico.mu": [0.2, 0.5, 0.2, 0.5],
                      "n": 4, "converged": [3, 0, 4, 1], "converged_fraction": [0.75, 0, 1, 0.25],
                      "mean": [40.0, np.nan, 55.0, 81.0]})
    sw.plot_heatmap(t, "zeta", "mu", "mean", tmp_path / "m.png")
    texts = drawn[-1][0]
    assert "40\n3/4 conv." in texts and "-\n0/4 conv." in texts and "81\n1/4 conv." in texts
    sw.plot_heatmap(t, "zeta", "mu", "converged_fraction", tmp_path / "c.png")
    assert "0.75" in drawn[-1][0]
