"""The benchmark harness runs end to end at a tiny size and reports every figure it promises."""

import json

from experiments import bench


def test_bench_cli_tiny(tmp_path, capsys):
    out = tmp_path / "b.json"
    rc = bench.main(["exp1", "--lanes", "1,2", "--steps", "30", "--repeats", "1", "--loop-lanes", "2",
                     "--numpy-steps", "30", "--skip-stats", "--json", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert [r["lanes"] for r in d["batch"]] == [1, 2]
    for r in d["batch"]:
        assert r["us_per_step"] > 0 and r["compile_s"] > 0 and r["hlo_fusions"] > 0
        assert r["steps_advanced_min"] == 30  # every lane ran the whole window
    assert d["loop"]["lanes"] == 2 and d["loop"]["speedup_batch_vs_loop"] > 0
    assert d["numpy"]["us_per_step"] > 0
    text = capsys.readouterr().out
    assert "(a) Python loop" in text and "(b) NumPy step" in text


def test_bench_rejects_breakdown_without_mjx(capsys):
    assert bench.main(["exp1", "--lanes", "1", "--steps", "5", "--mjx-breakdown", "2", "--skip-stats",
                       "--skip-loop", "--skip-numpy"]) == 2
    assert "--mjx-breakdown needs --physics mjx" in capsys.readouterr().err
