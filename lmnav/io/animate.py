"""Learning animations and robot videos (``experiments.replay --animate`` / ``--video``).

* :func:`learning_tests` - the greedy path of one seed at every test trial of its learning run
  (E = 0, 10, 20, ...): the lane is re-run with the per-trial actor weights recorded
  (:func:`lmnav.study.trace_lane`), and the weights in force during each test trial are driven
  greedily (actor only, as in a test trial) from the start, all test trials in one vmapped call.
* :func:`write_learning_gif` - one frame per test trial: the arena with that path (earlier ones
  faint), the trial number and the targets reached, and a strip of targets reached over the tests.
* :func:`render_mujoco` - frames of a MuJoCo model (MJX NIMM or AMOS II) replaying recorded
  ``qpos`` with MuJoCo's offscreen renderer (:class:`mujoco.Renderer`; EGL on a GPU machine,
  OSMesa on a CPU one: set ``MUJOCO_GL``), camera tracking the robot.
* :func:`write_frames` - frames to a GIF (pillow) or an MP4 (an ``ffmpeg`` found on PATH, e.g.
  the Debian package; nothing is downloaded).

Frames are drawn with matplotlib's Agg canvas (no display).
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from lmnav.io.results import atomic_write_bytes

__all__ = ["learning_tests", "write_learning_gif", "render_mujoco", "write_frames", "gl_backend", "setup_gl",
           "VideoError"]


class VideoError(RuntimeError):
    """A video cannot be written here (no GL backend, no ffmpeg for MP4, ...): a user-facing reason."""


# --------------------------------------------------------------------------------------------
# Learning: the greedy path at every test trial
# --------------------------------------------------------------------------------------------


def learning_tests(cfg, trace, lane: int, key, body=None, max_steps: Optional[int] = None) -> dict:
    """Greedy paths of every test trial of one re-run lane.

    ``trace`` = the (batch, final state, trials run, exact) of :func:`lmnav.study.trace_lane`
    (a run with ``record_weights``). Returns dict(tests: list of dict(E, reached (greedy replay),
    reached_learning (the learning run's test trial), pose (T, 3), steps), trials_run, converged,
    trials, exact). The actor weights during test trial E are those after trial E - 1 (none is
    learned inside a test trial); E = first_epoch uses the initial (zero) weights and the initial
    centre of unit 0. The replay's noise key is ``key``, not the learning run's, so its targets
    reached can differ from the learning run's test trial (both are returned).
    """
    import jax

    from lmnav.rollout import greedy_rollouts

    batch, s, n, exact = trace
    static = batch.static
    first = static.first_epoch
    hist = jax.tree_util.tree_map(np.asarray, s.hist)
    if hist.wa.shape[-1] == 0:
        raise ValueError("learning_tests: the trace recorded no weights (record_weights=False)")
    idx = np.flatnonzero(hist.test[:n])
    n_units = static.grid.size
    c_init = np.asarray(static.grid.centre_of(0), np.float32)
    c_final = np.asarray(s.agent.centre0, np.float32)
    W = np.zeros((len(idx), 2, n_units), np.float32)
    C = np.zeros((len(idx),) + c_init.shape, np.float32)
    for k, i in enumerate(idx):
        W[k, 1] = hist.wa[i - 1] if i > 0 else 0.0
        C[k] = c_final if i > 0 else c_init
    p = jax.tree_util.tree_map(lambda a: a[lane], batch.params)
    rolls = greedy_rollouts(static, W, C, p, key, max_steps=max_steps, body=body) if len(idx) else []
    tests = [dict(E=int(i) + first, reached=r["reached"], reached_learning=int(hist.reached[i]), pose=r["pose"],
                  steps=r["steps"]) for i, r in zip(idx, rolls)]
    conv = bool(s.task.converged) and not bool(s.task.diverged)
    return dict(tests=tests, trials_run=int(n), converged=conv, trials=int(s.task.trials) if conv else None,
                exact=bool(exact), n_phases=static.n_phases)


def _fig_rgb(fig) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def learning_frames(cfg, info: dict, title: str, dpi: int = 80) -> list[np.ndarray]:
    """One RGB frame per test trial (see the module docstring)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    from lmnav.io.plots import draw_arena

    seq = list(cfg.arena.sequence)
    nph = info["n_phases"]
    tests = info["tests"]
    E = np.array([t["E"] for t in tests])
    frames = []
    for k, t in enumerate(tests):
        fig = Figure(figsize=(6.4, 7.4), dpi=dpi)
        FigureCanvasAgg(fig)
        gs = fig.add_gridspec(2, 1, height_ratios=(5.2, 1.0), hspace=0.28)
        ax = fig.add_subplot(gs[0])
        ghosts = [u["pose"][:, :2] for u in tests[max(0, k - 5):k]]
        got = ", ".join(seq[:t["reached"]]) or "none"
        status = ""
        if k == len(tests) - 1:
            status = (f"; converged: {info['trials']} trials" if info["converged"]
                      else f"; not converged after {info['trials_run']} trials")
        draw_arena(ax, cfg, t["pose"][:, :2], ghosts=ghosts, legend=False,
                   title=f"{title}\ntest trial E = {t['E']}: greedy path reached {t['reached']}/{nph} ({got})\n"
                         f"the learning run's test trial reached {t['reached_learning']}/{nph}{status}")
        ax.title.set_fontsize(9)
        bx = fig.add_subplot(gs[1])
        bx.step(E[:k + 1], [u["reached_learning"] for u in tests[:k + 1]], where="post", color="#1f3fbf", lw=1.2,
                label="learning's test trials")
        bx.plot(E[:k + 1], [u["reached"] for u in tests[:k + 1]], "o", ms=3, color="#ff7f0e", label="greedy replay")
        bx.set_xlim(E[0] - 1, max(E[-1], E[0] + 10) + 1)
        bx.set_ylim(-0.3, nph + 0.3)
        bx.yaxis.set_major_locator(MaxNLocator(integer=True))
        bx.set_xlabel("trial E")
        bx.set_ylabel("reached")
        bx.grid(True, lw=0.3, alpha=0.5)
        bx.legend(fontsize=7, loc="upper left", frameon=False)
        frames.append(_fig_rgb(fig))
        fig.clear()
    return frames


def write_learning_gif(cfg, info: dict, path, title: str, frame_ms: int = 500, hold_ms: int = 2500) -> Path:
    """The learning animation of :func:`learning_tests` as a GIF (the last frame held longer)."""
    if not info["tests"]:
        raise VideoError("the lane ran no test trial: nothing to animate")
    frames = learning_frames(cfg, info, title)
    durations = [frame_ms] * (len(frames) - 1) + [hold_ms]
    return write_frames(frames, path, durations_ms=durations)


# --------------------------------------------------------------------------------------------
# Writing frames
# --------------------------------------------------------------------------------------------


def write_frames(frames: Sequence[np.ndarray], path, fps: float = 10.0,
                 durations_ms: Optional[Sequence[int]] = None) -> Path:
    """RGB frames (H, W, 3) uint8 to ``path``: .gif with pillow, .mp4 through ffmpeg (on PATH)."""
    path = Path(path)
    if not frames:
        raise VideoError("no frames to write")
    suffix = path.suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        ims = [Image.fromarray(np.asarray(f, np.uint8)) for f in frames]
        pal = [im.quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE) for im in ims]
        buf = io.BytesIO()
        dur = list(durations_ms) if durations_ms is not None else int(round(1000.0 / fps))
        pal[0].save(buf, format="GIF", save_all=True, append_images=pal[1:], duration=dur, loop=0, optimize=True,
                    disposal=1)
        return atomic_write_bytes(path, buf.getvalue())
    if suffix == ".mp4":
        ff = shutil.which("ffmpeg")
        if ff is None:
            raise VideoError(f"{path}: writing MP4 needs an ffmpeg on PATH (Debian: apt-get install -y ffmpeg); "
                             "or give a .gif path")
        h, w = frames[0].shape[:2]
        h2, w2 = h - h % 2, w - w % 2  # yuv420p needs even sizes
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp.mp4")
        cmd = [ff, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w2}x{h2}",
               "-r", f"{fps:g}", "-i", "-", "-an", "-c:v", "libx264", "-pix_fmt", "yuv420p", str(tmp)]
        try:
            proc = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(f[:h2, :w2], np.uint8).tobytes()
                                                      for f in frames), capture_output=True)
            if proc.returncode != 0:
                raise VideoError(f"ffmpeg failed: {' '.join(proc.stderr.decode(errors='replace').split())[:300]}")
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        return path
    raise VideoError(f"{path}: unknown video format {suffix!r} (give .gif or .mp4)")


# --------------------------------------------------------------------------------------------
# MuJoCo offscreen rendering
# --------------------------------------------------------------------------------------------


def gl_backend() -> Optional[str]:
    """The MuJoCo GL backend to use: $MUJOCO_GL if set, else 'egl' where an EGL library exists,
    else 'osmesa' where libOSMesa exists; None when there is none (no video possible)."""
    import ctypes.util

    env = os.environ.get("MUJOCO_GL")
    if env:
        return env
    if ctypes.util.find_library("EGL"):
        return "egl"
    if ctypes.util.find_library("OSMesa"):
        return "osmesa"
    return None


def setup_gl() -> str:
    """Choose the GL backend (:func:`gl_backend`) in MUJOCO_GL; call it before MuJoCo is first
    imported (MuJoCo reads MUJOCO_GL at import)."""
    gl = gl_backend()
    if gl is None:
        raise VideoError("no OpenGL backend for MuJoCo's offscreen renderer: install EGL (GPU drivers) or "
                         "OSMesa (Debian: apt-get install -y libosmesa6) and set MUJOCO_GL=egl|osmesa")
    os.environ.setdefault("MUJOCO_GL", gl)
    if gl in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", gl)
    return gl


def render_model(xml: str):
    """A copy of a robot's MJCF compiled for rendering only: a checker floor (1 m squares, so
    that motion shows), a sky and opaque landmark spheres. Bodies, joints and the qpos layout are
    those of the physics model."""
    import mujoco

    spec = mujoco.MjSpec.from_string(xml)
    spec.add_texture(name="lmnav_floor", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.80, 0.80, 0.76], rgb2=[0.64, 0.66, 0.62],
                     width=256, height=256)
    spec.add_texture(name="lmnav_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.55, 0.70, 0.90], rgb2=[0.95, 0.96, 1.0],
                     width=256, height=256)
    mat = spec.add_material(name="lmnav_floor")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "lmnav_floor"
    mat.texrepeat, mat.texuniform = [1.0, 1.0], True
    for g in spec.geoms:
        if g.type == mujoco.mjtGeom.mjGEOM_PLANE:
            g.material = "lmnav_floor"
    for st in spec.sites:
        st.rgba = [0.85, 0.1, 0.1, 1.0]
    sun = spec.worldbody.add_light()  # the arena MJCF has no light: a sun from above
    sun.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    sun.pos, sun.dir = [0.0, 0.0, 50.0], [0.3, 0.2, -1.0]
    sun.diffuse, sun.ambient, sun.specular = [0.75, 0.75, 0.75], [0.25, 0.25, 0.25], [0.1, 0.1, 0.1]
    sun.castshadow = False  # OSMesa shadow maps speckle the far walls
    m = spec.compile()
    m.vis.headlight.diffuse[:] = [0.35, 0.35, 0.35]
    m.vis.headlight.ambient[:] = [0.15, 0.15, 0.15]
    m.vis.map.zfar = 200.0  # the landmarks are tens of metres away
    return m


def _yaw_deg(q: np.ndarray) -> float:
    w, x, y, z = q[3], q[4], q[5], q[6]
    return float(np.degrees(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))))


def render_mujoco(model, qpos: np.ndarray, width: int = 480, height: int = 360, every: int = 1,
                  track_body: Optional[str] = None, distance: float = 6.0, elevation: float = -20.0,
                  follow: bool = True, overlay: Optional[Callable[[int], str]] = None) -> list[np.ndarray]:
    """RGB frames of a MuJoCo model posed at ``qpos[::every]`` (kinematics only: mj_forward).

    ``model``: an MjModel, or an MJCF string (then decorated by :func:`render_model`). The camera
    tracks ``track_body`` (default: the body of the first free joint, whose qpos[3:7] give the
    heading) from ``distance`` m at ``elevation`` degrees, behind the robot (``follow``: its
    azimuth follows the heading, low-passed) or from a fixed side. ``overlay(i)`` gives the text
    drawn on the frame of qpos[i] (pillow). Raises :class:`VideoError` where no GL backend exists.
    """
    setup_gl()
    try:
        import mujoco
    except ImportError as e:
        raise VideoError(f"MuJoCo is not installed ({e}): pip install -e '.[mjx]'") from None
    m = render_model(model) if isinstance(model, str) else model
    m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
    m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
    d = mujoco.MjData(m)
    free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if track_body is None:
        bid = int(m.jnt_bodyid[free[0]]) if free else 0
    else:
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, track_body)
    qadr = int(m.jnt_qposadr[free[0]]) if free else None
    try:
        r = mujoco.Renderer(m, height, width)
    except Exception as e:  # noqa: BLE001 - GL context creation fails in many ways
        raise VideoError(f"MuJoCo's offscreen renderer did not start (MUJOCO_GL={os.environ.get('MUJOCO_GL')}; "
                         f"MuJoCo reads it when first imported): {' '.join(str(e).split())[:200]}") from None
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = bid
    cam.distance, cam.elevation, cam.azimuth = distance, elevation, 90.0
    frames, az = [], None
    try:
        for i in range(0, len(qpos), max(1, int(every))):
            d.qpos[:] = qpos[i]
            mujoco.mj_forward(m, d)
            if follow and qadr is not None:
                yaw = _yaw_deg(np.asarray(qpos[i][qadr:qadr + 7]))
                az = yaw if az is None else az + 0.3 * (((yaw - az + 180.0) % 360.0) - 180.0)
                cam.azimuth = az
            r.update_scene(d, camera=cam)
            img = r.render().copy()
            if overlay is not None:
                img = _text(img, overlay(i))
            frames.append(img)
    finally:
        r.close()
    return frames


def _text(img: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw, ImageFont

    im = Image.fromarray(img)
    dr = ImageDraw.Draw(im)
    font = ImageFont.load_default(size=max(10, img.shape[0] // 28))
    x0, y0, x1, y1 = dr.multiline_textbbox((6, 6), text, font=font)
    dr.rectangle((x0 - 3, y0 - 3, x1 + 3, y1 + 3), fill=(255, 255, 255))
    dr.multiline_text((6, 6), text, fill=(0, 0, 0), font=font)
    return np.asarray(im)
