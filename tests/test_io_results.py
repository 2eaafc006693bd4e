"""lmnav.io.results: atomic writes, statistics, stats.json / trials.csv, the text table."""

import json
import math
import os

import numpy as np
import pytest

from lmnav.io import results as R


def _leftovers(d):
    return sorted(p.name for p in d.iterdir() if p.name.endswith(".tmp"))


def test_atomic_write_replaces_and_keeps_mode(tmp_path):
    p = tmp_path / "sub" / "a.txt"
    R.atomic_write_text(p, "one")
    assert p.read_text() == "one"
    os.chmod(p, 0o640)
    R.atomic_write_text(p, "two")
    assert p.read_text() == "two"
    assert (p.stat().st_mode & 0o777) == 0o640
    R.atomic_write_bytes(p, b"\x00\x01")
    assert p.read_bytes() == b"\x00\x01"
    assert _leftovers(p.parent) == []


def test_atomic_write_crash_in_replace_keeps_previous(tmp_path, monkeypatch):
    p = tmp_path / "stats.json"
    R.atomic_write_text(p, "previous")

    def boom(src, dst):
        raise KeyboardInterrupt("simulated crash before the rename")

    monkeypatch.setattr(R.os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        R.atomic_write_text(p, "new content")
    assert p.read_text() == "previous"
    assert _leftovers(tmp_path) == [] and sorted(x.name for x in tmp_path.iterdir()) == ["stats.json"]


def test_atomic_write_crash_mid_write_keeps_previous(tmp_path, monkeypatch):
    p = tmp_path / "trials.csv"
    R.atomic_write_text(p, "previous")
    real_fsync = os.fsync

    def bad_fsync(fd):  # the data were (partly) written, then the disk fails
        raise OSError(5, "simulated I/O error")

    monkeypatch.setattr(R.os, "fsync", bad_fsync)
    with pytest.raises(OSError):
        R.atomic_write_text(p, "x" * 100000)
    monkeypatch.setattr(R.os, "fsync", real_fsync)
    assert p.read_text() == "previous"
    assert _leftovers(tmp_path) == []


def test_atomic_write_rejects_wrong_types(tmp_path):
    with pytest.raises(TypeError):
        R.atomic_write_text(tmp_path / "a", b"bytes")
    with pytest.raises(TypeError):
        R.atomic_write_bytes(tmp_path / "a", "text")
    assert list(tmp_path.iterdir()) == []


def test_summarize_censored_population_sd():
    s = R.summarize([21, None, 51, 121, None, 31, -1])
    vals = [21, 51, 121, 31]
    mean = sum(vals) / 4  # 56.0
    sd = math.sqrt(sum((v - mean) ** 2 for v in vals) / 4)  # population: divide by n
    assert s["n"] == 7 and s["converged"] == 4 and s["censored"] == 3
    assert s["mean"] == pytest.approx(56.0) and s["mean"] == pytest.approx(mean)
    assert s["sd"] == pytest.approx(sd) and s["sd"] == pytest.approx(39.0512483795, rel=1e-9)
    assert s["median"] == pytest.approx(41.0)
    assert (s["min"], s["max"]) == (21, 121)


def test_summarize_all_censored_and_numpy_input():
    s = R.summarize([None, None])
    assert s["n"] == 2 and s["converged"] == 0
    assert all(s[k] is None for k in ("mean", "sd", "median", "min", "max"))
    s = R.summarize(np.array([11, 31], dtype=np.int32))
    assert s["mean"] == 21.0 and s["sd"] == 10.0 and isinstance(s["min"], int)
    assert R.summarize([])["n"] == 0
    with pytest.raises(ValueError):
        R.summarize([1.5])


def test_write_stats_sorted_strict_json(tmp_path):
    payload = {"b": np.float32(1.5), "a": {"n": np.int64(3), "nan": float("nan"), "arr": np.arange(3)}, "t": (1, 2)}
    p = R.write_stats(tmp_path, payload)
    text = p.read_text()
    assert p.name == "stats.json"
    assert "NaN" not in text and text.index('"a"') < text.index('"b"')
    data = json.loads(text)
    assert data == {"a": {"arr": [0, 1, 2], "n": 3, "nan": None}, "b": 1.5, "t": [1, 2]}
    assert R.read_stats(tmp_path) == data


def test_trials_csv_round_trip(tmp_path):
    rows = [
        {"seed": 0, "condition": "with_ico", "trials": 41},
        {"seed": 1, "condition": "with_ico", "trials": None},
        (2, "without_ico", np.int32(-1)),
        (3, "without_ico", 181),
    ]
    p = R.write_trials_csv(tmp_path, rows)
    lines = p.read_text().splitlines()
    assert lines[0] == "seed,condition,trials,converged"
    assert lines[1:] == ["0,with_ico,41,1", "1,with_ico,,0", "2,without_ico,,0", "3,without_ico,181,1"]
    back = R.read_trials_csv(tmp_path)
    assert [r["trials"] for r in back] == [41, None, None, 181]
    assert [r["converged"] for r in back] == [True, False, False, True]
    import pandas as pd

    df = pd.read_csv(p)
    assert list(df.columns) == ["seed", "condition", "trials", "converged"]
    assert df["trials"].isna().sum() == 2


def test_format_table_with_references():
    from lmnav.config import load_config

    cfg = load_config("exp1")
    conds = {"with_ico": R.summarize([41, 61, None]), "without_ico": [101, 201]}
    text = R.format_table(conds, cfg.paper, cfg.authors)
    assert "condition: with_ico" in text and "condition: without_ico" in text
    assert "63.00" in text and "180.00" in text  # paper
    assert "53.33" in text and "22.01" in text  # authors' files
    assert "51.00" in text and "151.00" in text  # ours
    line = next(l for l in text.splitlines() if l.strip().startswith("converged"))
    assert line.split()[1] == "2"
    plain = R.format_table({"x": [1, 3]}, None, {"x": {"mean": 2.0, "sd": 1.0}})
    assert "x" in plain and "-" in plain
