"""Frames to GIF/MP4 and MuJoCo's offscreen renderer (experiments.replay --video).

The renderer test needs MuJoCo and a GL backend (EGL, or OSMesa: apt-get install -y libosmesa6 with
MUJOCO_GL=osmesa); without one it is skipped, and --video refuses with one line."""

from __future__ import annotations

import numpy as np
import pytest

from lmnav.io import animate


def _frames(n=4, h=64, w=80):
    rng = np.random.default_rng(0)
    return [np.clip(rng.normal(120, 40, (h, w, 3)) + 20 * i, 0, 255).astype(np.uint8) for i in range(n)]


def test_gif_round_trip(tmp_path):
    from PIL import Image, ImageSequence

    p = animate.write_frames(_frames(), tmp_path / "a.gif", fps=5)
    ims = list(ImageSequence.Iterator(Image.open(p)))
    assert len(ims) == 4 and ims[0].size == (80, 64) and ims[0].info["duration"] == 200
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]


def test_mp4_needs_ffmpeg_and_other_formats_are_refused(tmp_path, monkeypatch):
    with pytest.raises(animate.VideoError, match="unknown video format"):
        animate.write_frames(_frames(), tmp_path / "a.avi")
    monkeypatch.setattr(animate.shutil, "which", lambda name: None)
    with pytest.raises(animate.VideoError, match="needs an ffmpeg on PATH"):
        animate.write_frames(_frames(), tmp_path / "a.mp4")
    assert not (tmp_path / "a.mp4").exists()


def test_mp4_with_ffmpeg(tmp_path):
    import shutil

    if shutil.which("ffmpeg") is None:
        pytest.skip("no ffmpeg on PATH")
    p = animate.write_frames(_frames(6, 65, 81), tmp_path / "a.mp4")
    assert p.stat().st_size > 500 and p.read_bytes()[4:8] == b"ftyp"


RENDER = r"""
import sys
import numpy as np
from lmnav.io import animate
try:
    animate.setup_gl()
except animate.VideoError as e:
    print("SKIP", e); sys.exit(0)
import mujoco
from lmnav.config import load_config
from lmnav.envs.mjx_nimm import make_nimm_mjcf
from lmnav.params import static_from_config

xml = make_nimm_mjcf(static_from_config(load_config("exp1")))
q0 = np.asarray(mujoco.MjModel.from_xml_string(xml).qpos0, np.float64)
q1 = q0.copy()
q1[0] += 0.5  # the robot 0.5 m further along x: the tracking camera follows, the checker floor moves
frames = animate.render_mujoco(xml, np.stack([q0, q1]), width=160, height=120, overlay=lambda i: f"frame {i}")
np.save(sys.argv[1], np.stack(frames))
animate.write_frames(frames, sys.argv[2])
print("OK")
"""


def test_render_the_mjx_nimm_arena(tmp_path):
    """In a fresh process (MuJoCo picks its GL backend when first imported)."""
    import os
    import subprocess
    import sys

    pytest.importorskip("mujoco")
    if animate.gl_backend() is None:
        pytest.skip("no OpenGL backend (EGL or OSMesa) for MuJoCo's offscreen renderer")
    from conftest import ROOT

    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", RENDER, str(tmp_path / "f.npy"), str(tmp_path / "v.gif")], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    if r.stdout.startswith("SKIP"):
        pytest.skip(r.stdout)
    frames = np.load(tmp_path / "f.npy")
    assert frames.shape == (2, 120, 160, 3) and frames.dtype == np.uint8
    for f in frames:
        assert f.std() > 5 and len(np.unique(f.reshape(-1, 3), axis=0)) > 20  # a picture, not a blank
        assert (f[:20, :40] > 200).mean() > 0.3  # the overlay's white label box
    assert not np.array_equal(frames[0][40:], frames[1][40:])  # the scene moved under the camera
    assert (tmp_path / "v.gif").stat().st_size > 1000
