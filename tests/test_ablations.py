"""experiments.ablations: variants grouped by static settings, seed ranges, merge."""

import csv

import pytest

from experiments import ablations


def _lanes(d):
    with open(d / "ablations_lanes.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    out = tmp_path_factory.mktemp("abl_full")
    rc = ablations.main(["exp1", "--seeds", "4", "--only", "code", "--only", "no_ico", "--only", "online",
                         "--set", "learning.epoch_cap=12", "--out", str(out), "--quiet"])
    assert rc == 0
    return out


def test_variants_grouped_duplicates_named(full):
    md = (full / "ablations.md").read_text()
    lanes = _lanes(full)
    # exp1's default update is online, so the "online" variant is the default and runs once
    assert {r["variant"] for r in lanes} == {"code", "no_ico"}
    assert "`online` is the same configuration as `code`" in md
    assert sorted(int(r["seed"]) for r in lanes if r["variant"] == "code") == [0, 1, 2, 3]
    # ICO off never learns w1; ICO on does
    assert all(float(r["w1"]) == 0.0 for r in lanes if r["variant"] == "no_ico")
    assert any(float(r["w1"]) > 0.0 for r in lanes if r["variant"] == "code")
    for name in ("ablations.csv", "ablations.png"):
        assert (full / name).stat().st_size > 0


def test_report_html(full):
    from report_check import check_report

    page = check_report(full / "report.html", n_images=1, per_seed_rows=8,
                        sections=("Variants", "Figures", "Per seed", "Provenance"))
    variants = next(t for t in page.tables if t["head"][:2] == ["variant", "overrides"])
    assert [r[:2] for r in variants["rows"]] == [["code", "(the default)"], ["no_ico", "ico.enabled=false"]]
    text = "".join(page.text)
    assert "online is the same configuration as code" in text
    calls = next(t for t in page.tables if t["head"] == ["variants", "lanes", "device", "wall", "compile"])
    assert calls["rows"][0][:2] == ["code+no_ico", "8"]


def test_seed_ranges_merge_to_the_full_run(full, tmp_path):
    parts = []
    for rng in ("0:2", "2:4"):
        d = tmp_path / rng.replace(":", "_")
        assert ablations.main(["exp1", "--seed-range", rng, "--only", "code", "--only", "no_ico",
                               "--set", "learning.epoch_cap=12", "--out", str(d), "--quiet"]) == 0
        parts.append(d)
    merged = tmp_path / "merged"
    assert ablations.main(["exp1", "--merge", *map(str, parts), "--out", str(merged)]) == 0
    key = lambda r: (r["variant"], int(r["seed"]))  # noqa: E731
    a = sorted(_lanes(full), key=key)
    b = sorted(_lanes(merged), key=key)
    assert [key(r) for r in a] == [key(r) for r in b]
    for ra, rb in zip(a, b):  # same keys, widths >= 2: the same per-seed results
        assert (ra["trials"], ra["epochs"], ra["total_steps"]) == (rb["trials"], rb["epochs"], rb["total_steps"])
    assert (merged / "ablations.md").read_text().split("\n")[4:6] == (full / "ablations.md").read_text().split("\n")[4:6]


def test_bad_seed_range(capsys):
    assert ablations.main(["exp1", "--seed-range", "3:1", "--only", "code"]) == 2
    assert "--seed-range" in capsys.readouterr().err


def test_sequential_variant_is_the_in_order_batch_replay():
    from lmnav.config import config_to_dict, load_config

    for name, default_update in (("exp1", "online"), ("exp2", "batch")):
        base = load_config(name)
        cond = base.conditions[0][0]
        allv = ablations.variants_for(base)
        seq = ablations.variant_config(base, allv["sequential"], cond).learning
        assert (seq.update, seq.replay) == ("batch", "sequential")
        code = ablations.variant_config(base, allv["code"], cond)
        assert (code.learning.update, code.learning.replay) == (default_update, "frozen_sum")
        # in Exp. 2 the `batch` variant is the default itself (run once), `sequential` is not
        batch = ablations.variant_config(base, allv["batch"], cond)
        assert (config_to_dict(batch) == config_to_dict(code)) == (default_update == "batch")
