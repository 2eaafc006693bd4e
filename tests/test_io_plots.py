"""lmnav.io.plots: every figure function writes a non-blank PNG atomically."""

import matplotlib.image as mpimg
import numpy as np
import pytest

from lmnav.io import plots


def _check_png(path, min_var=1e-3):
    assert path.is_file() and path.stat().st_size > 2000
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert float(np.var(img[..., :3])) > min_var
    assert not [p for p in path.parent.iterdir() if p.name.endswith(".tmp")]
    return img


@pytest.fixture(scope="module")
def cfg():
    from lmnav.config import load_config

    return load_config("exp1")


def test_plot_arena_exp1(cfg, tmp_path):
    t = np.linspace(0.0, 1.0, 100)
    traj = np.stack([5 - 7 * t, -21 + 28 * t], axis=1)
    p = plots.plot_arena(cfg, traj, tmp_path / "arena.png", title="exp1")
    _check_png(p)
    p2 = plots.plot_arena(cfg, None, tmp_path / "arena_no_traj.png")
    _check_png(p2)
    with pytest.raises(ValueError):
        plots.plot_arena(cfg, np.zeros(5), tmp_path / "bad.png")


def test_plot_arena_boxes_and_outside_transmitters(cfg, tmp_path):
    from lmnav.config import config_from_dict, config_to_dict

    d = config_to_dict(cfg)
    d["arena"]["boxes"] = [{"centre": [5, -10], "size": [13.5, 3], "yaw_deg": 60}]
    d["arena"]["landmarks"].append({"name": "T1", "position": [33, -30], "height": 1, "radius": 0.5, "role": "transmitter"})
    d["inputs"][0] = {"signal": "distance", "landmark": "T1", "range": [0, 1], "bases": 5}
    p = plots.plot_arena(config_from_dict(d), None, tmp_path / "arena2.png")
    _check_png(p)


def test_box_corners_ccw_yaw():
    c = plots.box_corners((16, -22), (13.5, 3), 60)  # spec §3.1 box b1
    expect = np.array([[18.08, -15.40], [11.33, -27.10], [13.92, -28.60], [20.67, -16.90]])
    np.testing.assert_allclose(c, expect, atol=0.01)


def test_plot_weight_traces(tmp_path):
    rng = np.random.default_rng(0)
    wa = np.zeros((32, 625))
    active = rng.choice(625, 40, replace=False)
    wa[:, active] = np.cumsum(rng.normal(0, 0.02, (32, 40)), axis=0)
    p = plots.plot_weight_traces(wa, tmp_path / "wa.png", "actor weights, 32 trials")
    _check_png(p)
    _check_png(plots.plot_weight_traces(np.zeros((5, 10)), tmp_path / "wa0.png", "all zero"))


def test_plot_ico_trace(tmp_path):
    w1 = np.minimum(0.225, np.linspace(0, 0.3, 207))
    _check_png(plots.plot_ico_trace(w1, tmp_path / "w1.png", "ICO weight"))


def test_plot_condition_bars(cfg, tmp_path):
    p = plots.plot_condition_bars({"with_ico": 55.0, "without_ico": 170.0}, {"with_ico": 20.0, "without_ico": 120.0},
                                  cfg.paper, tmp_path / "bars.png")
    _check_png(p)
    _check_png(plots.plot_condition_bars({"a": 10.0, "b": None}, {"a": 2.0}, None, tmp_path / "bars2.png"))


def test_plot_histogram(tmp_path):
    rng = np.random.default_rng(1)
    trials = [int(v) for v in rng.integers(20, 400, 40)] + [None, None, -1]
    p = plots.plot_histogram(trials, tmp_path / "hist.png", paper_mean=258, paper_sd=161, title="exp2")
    _check_png(p)
    _check_png(plots.plot_histogram([None, None], tmp_path / "hist0.png", paper_mean=63))


def test_plot_overwrites_atomically(tmp_path, monkeypatch):
    from lmnav.io import results

    p = plots.plot_ico_trace(np.arange(5.0), tmp_path / "w1.png", "a")
    before = p.read_bytes()

    def boom(src, dst):
        raise OSError("simulated crash")

    monkeypatch.setattr(results.os, "replace", boom)
    with pytest.raises(OSError):
        plots.plot_ico_trace(np.arange(9.0), tmp_path / "w1.png", "b")
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["w1.png"]
