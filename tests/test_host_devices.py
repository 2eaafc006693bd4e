"""A study's lanes sharded over the CPU's host devices (lmnav._xla_cpu.apply_host_devices,
runner.study_devices): bitwise the one-device results, also across a resume on another device
count; the device-count rules by hand."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from conftest import ROOT
from lmnav import _xla_cpu, runner
from lmnav.config import ConfigError


def test_host_device_count_from_the_environment(monkeypatch):
    monkeypatch.setenv("LMNAV_CPU_DEVICES", "3")
    assert _xla_cpu.host_device_count() == 3
    for bad in ("x", "0", "-2", "2000"):
        monkeypatch.setenv("LMNAV_CPU_DEVICES", bad)
        with pytest.raises(ValueError, match="LMNAV_CPU_DEVICES"):
            _xla_cpu.host_device_count()
    monkeypatch.delenv("LMNAV_CPU_DEVICES")
    assert 1 <= _xla_cpu.host_device_count() <= min(len(os.sched_getaffinity(0)), _xla_cpu.MAX_HOST_DEVICES)


def test_apply_host_devices_leaves_a_users_flag_alone(monkeypatch):
    monkeypatch.setenv("LMNAV_CPU_DEVICES", "4")
    monkeypatch.setenv("XLA_FLAGS", "--xla_foo=1")
    assert _xla_cpu.apply_host_devices() == "--xla_foo=1 --xla_force_host_platform_device_count=4"
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=7")
    assert _xla_cpu.apply_host_devices() == "--xla_force_host_platform_device_count=7"
    monkeypatch.setenv("LMNAV_CPU_DEVICES", "1")
    monkeypatch.setenv("XLA_FLAGS", "")
    assert _xla_cpu.apply_host_devices() == ""  # one device: nothing added


@pytest.mark.parametrize("lanes,avail,devices,want", [
    (60, 2, None, 2), (60, 8, None, 6), (6, 8, None, 3), (10, 8, None, 5), (4, 2, None, 2),
    (3, 2, None, 1),  # 3 // 2 = 1: a device needs 2 lanes
    (7, 2, None, 1),  # 2 does not divide 7: no padding lanes, one device
    (60, 2, 1, 1), (60, 8, 4, 4), (1, 8, None, 1),
])
def test_study_devices(monkeypatch, lanes, avail, devices, want):
    monkeypatch.setattr(runner.jax, "devices", lambda: list(range(avail)))
    assert runner.study_devices(lanes, devices) == want


def test_study_devices_refuses_more_than_available(monkeypatch):
    monkeypatch.setattr(runner.jax, "devices", lambda: [0, 1])
    for bad in (3, 0, True, 1.5):
        with pytest.raises(ConfigError, match="devices"):
            runner.study_devices(60, bad)


def test_compact_width_keeps_two_lanes_per_device():
    assert runner.compact_width(1, 60, multiple=2) == 4
    assert runner.compact_width(5, 60, multiple=2) == 8
    assert runner.compact_width(1, 60, multiple=1) == 2
    assert runner.compact_width(1, 6, multiple=3) == 6


_PROBE = textwrap.dedent("""
    import json, sys, tempfile
    import numpy as np
    import jax
    from lmnav import experiment
    from lmnav.config import load_config
    from lmnav.study import run_with_checkpoints
    assert jax.device_count() == 2, jax.devices()
    cfg = load_config("exp1", ["learning.epoch_cap=8"])
    def fields(r):
        return dict(trials=[-1 if t is None else t for t in r.trials], epochs=np.asarray(r.epochs).tolist(),
                    steps=np.asarray(r.total_steps).tolist(), w=np.asarray(r.weights).tobytes().hex(),
                    w1=np.asarray(r.w1).tobytes().hex(), reached=np.asarray(r.history["reached"]).tolist())
    one = experiment.run_study(cfg, seeds=4, chunk_steps=3000, devices=1)
    two = experiment.run_study(cfg, seeds=4, chunk_steps=3000)
    ck = tempfile.mkdtemp()
    a = run_with_checkpoints(cfg, seeds=4, chunk_steps=3000, checkpoint_dir=ck, stop_after_chunks=2, devices=1)
    b = run_with_checkpoints(cfg, seeds=4, chunk_steps=3000, checkpoint_dir=ck, resume=True)
    json.dump(dict(one=fields(one), two=fields(two), resumed=fields(b), devices=[one.device, two.device, b.device],
                   stopped=bool(a.extra["stopped_early"]), widths=two.extra["widths_compiled"]), open(sys.argv[1], "w"))
""")


def test_two_host_devices_give_the_one_device_bits(tmp_path):
    """8 lanes (exp1, 4 seeds per condition) on 2 forced host devices: the same bits as on one,
    and a run checkpointed on one device and resumed on two equals both."""
    env = dict(os.environ, LMNAV_CPU_DEVICES="2", JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                                if not f.startswith("--xla_force_host_platform_device_count"))
    out = tmp_path / "probe.json"
    p = subprocess.run([sys.executable, "-c", _PROBE, str(out)], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    d = json.loads(out.read_text())
    assert d["devices"] == ["cpu:cpu", "cpu:cpu x2", "cpu:cpu x2"]
    assert d["stopped"] and sorted(d["widths"]) == [4, 8]  # compacted, never below 2 lanes per device
    assert d["one"] == d["two"] == d["resumed"]
    assert max(d["one"]["steps"]) > 2 * 3000  # more than the two chunks before the stop


def test_study_devices_keeps_a_layout_dependent_step_on_one_device(monkeypatch):
    monkeypatch.setattr(runner.jax, "devices", lambda: [0, 1])
    assert runner.study_devices(60, None, layout_independent=False) == 1
    assert runner.study_devices(60, 2, layout_independent=False) == 2  # asked for: sharded
