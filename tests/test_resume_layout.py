"""A checkpointed study with a physics body records the body's geometry and device count, and
--resume refuses another (lmnav.study.body_layout / check_layout); checkpoints without one resume."""

from __future__ import annotations

import dataclasses
import json

import pytest

from lmnav import experiment, runner
from lmnav.config import load_config
from lmnav.envs import physics as physics_registry
from lmnav.envs.kinematic import KinematicBody
from lmnav.io import checkpoint as ckpt
from lmnav.study import body_layout, check_layout, run_with_checkpoints


@dataclasses.dataclass(frozen=True)
class Geom:
    walls: str = "box"
    max_contact_points: int = 64


@dataclasses.dataclass(frozen=True)
class GeomBody(KinematicBody):  # the kinematic body, carrying a geometry as the MJX AMOS body does
    geom: Geom = Geom()


def _body(static, geom):
    k = physics_registry.make_body(static, "kinematic")
    return GeomBody(**{f.name: getattr(k, f.name) for f in dataclasses.fields(k)}, geom=geom)


def test_layout_by_hand(monkeypatch):
    cfg = load_config("exp1", ["learning.epoch_cap=2"])
    batch = experiment.prepare(cfg, 4, 0, None)  # 8 lanes
    assert body_layout(batch, None) == {}  # the default body: bitwise on any device count
    monkeypatch.setattr(runner.jax, "devices", lambda: [0, 1])
    one = body_layout(batch, _body(batch.static, Geom()), 1)
    two = body_layout(batch, _body(batch.static, Geom("plane", 16)), None)  # a body: one device unless asked
    assert one == {"devices": 1, "geometry": {"walls": "box", "max_contact_points": 64}}
    assert two == {"devices": 1, "geometry": {"walls": "plane", "max_contact_points": 16}}
    assert body_layout(batch, _body(batch.static, Geom()), 2)["devices"] == 2
    check_layout(None, one, "ck")  # a checkpoint written before layouts were saved
    check_layout(json.loads(json.dumps(one)), one, "ck")
    with pytest.raises(ckpt.CheckpointError) as e:
        check_layout(one, two, "ck")
    assert "geometry.walls: 'box' (checkpoint) vs 'plane' (now)" in str(e.value)
    assert "max_contact_points: 64 (checkpoint) vs 16 (now)" in str(e.value)
    with pytest.raises(ckpt.CheckpointError, match="devices: 1 .checkpoint. vs 2 .now.*--devices"):
        check_layout(one, dict(one, devices=2), "ck")


def test_resume_with_another_geometry_is_refused(tmp_path):
    cfg = load_config("exp1", ["learning.epoch_cap=3"])
    static = experiment.prepare(cfg, 2, 0, None).static
    ck = tmp_path / "ck"
    kw = dict(seeds=2, chunk_steps=2000, checkpoint_dir=ck, devices=1)
    a = run_with_checkpoints(cfg, body=_body(static, Geom()), stop_after_chunks=1, **kw)
    assert a.extra["stopped_early"]
    meta = ckpt.read_meta(ck, ckpt.latest_step(ck))
    assert meta["user"]["layout"] == {"devices": 1, "geometry": {"walls": "box", "max_contact_points": 64}}
    with pytest.raises(ckpt.CheckpointError, match="another physics layout .geometry.walls"):
        run_with_checkpoints(cfg, body=_body(static, Geom("plane")), resume=True, **kw)
    b = run_with_checkpoints(cfg, body=_body(static, Geom()), resume=True, stop_after_chunks=1, **kw)
    assert b.extra["resumed_from_chunk"] == 0
