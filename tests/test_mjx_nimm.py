"""The MJX NIMM (lmnav.envs.mjx_nimm): open-loop driving vs the kinematic body, blocking by a
box with the IR failure signal, and the rays against hand-computed distances.

One arena serves every test (Exp. 1 plus a 4 m x 1 m box centred at (-5, -10), so its south face
is y = -10.5) and one jitted 2-lane, 500-step rollout serves both driving tests.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mujoco.mjx")

from lmnav.config import config_from_dict, config_to_dict, load_config  # noqa: E402
from lmnav.envs import geometry  # noqa: E402
from lmnav.envs.mjx_nimm import make_mjx_nimm_body, make_nimm_mjcf  # noqa: E402
from lmnav.loop import make_body  # noqa: E402
from lmnav.params import params_from_config, static_from_config  # noqa: E402

N_STEPS = 500  # 5 s of Exp. 1 control steps (dt 0.01 s)
BOX_FACE_Y = -10.5


def box_config():
    d = config_to_dict(load_config("exp1"))
    d["arena"]["boxes"] = [{"centre": [-5.0, -10.0], "size": [4.0, 1.0], "yaw_deg": 0.0, "height": 1.0}]
    return config_from_dict(d)


def profile():
    """u = 0.1 for 2 s, -0.15 for 2 s, 0 for 1 s (per control step)."""
    return np.concatenate([np.full(200, 0.1), np.full(200, -0.15), np.zeros(100)]).astype(np.float32)


@pytest.fixture(scope="module")
def setup():
    cfg = box_config()
    static = static_from_config(cfg)
    body = make_mjx_nimm_body(static)

    @jax.jit
    def rollout(d0, us):
        """d0: 2 lanes of mjx.Data; us: (N_STEPS, 2) -> poses (N+1, 2, 3), rays (N+1, 2, 6)."""
        def obs(d):
            return jnp.stack(jax.vmap(body.pose)(d), -1), jax.vmap(body.ray_lengths)(d)

        def f(d, u):
            d = jax.vmap(lambda a, b: body.step(a, b, 1.0))(d, u)
            return d, obs(d)

        dn, (poses, rays) = jax.lax.scan(f, d0, us)
        p0, r0 = obs(d0)
        return dn, jnp.concatenate([p0[None], poses]), jnp.concatenate([r0[None], rays])

    return cfg, static, body, rollout


def stack(*ds):
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *ds)


def test_mjcf_geometry(setup):
    """Masses, sizes and collision filtering of the compiled model (spec §2.2)."""
    import mujoco

    _, static, body, _ = setup
    m = body.mj_model
    gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    bid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    assert m.opt.timestep == pytest.approx(0.01)
    assert m.body_mass[bid("nimm")] == pytest.approx(8.0)
    for w in ("fl", "rl", "fr", "rr"):
        assert m.body_mass[bid(f"wheel_{w}")] == pytest.approx(1.0)
        assert m.geom_size[gid(f"wheel_{w}")][0] == pytest.approx(1 / 6)
    np.testing.assert_allclose(m.body_pos[bid("wheel_fl")], [0.25, 0.30, 1 / 6 - 0.3], atol=1e-6)
    np.testing.assert_allclose(m.body_pos[bid("wheel_rr")], [-0.25, -0.30, 1 / 6 - 0.3], atol=1e-6)
    ch = gid("chassis")
    assert m.geom_type[ch] == mujoco.mjtGeom.mjGEOM_CAPSULE
    np.testing.assert_allclose(m.geom_size[ch][:2], [0.25, 0.25], atol=1e-6)
    # no cylinders, no implicit (contype/conaffinity) collisions for robot geoms
    assert mujoco.mjtGeom.mjGEOM_CYLINDER not in set(m.geom_type)
    robot = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    assert all(m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0 for g in robot)
    # explicit pairs: 4 wheels-ground + 7 robot geoms x (4 walls + 1 box)
    assert m.npair == 4 + 7 * static.obstacles.count
    # the body starts at rest on its wheels at the config start pose
    x, y, psi = body.pose(body.init())
    assert (float(x), float(y)) == pytest.approx(static.start[:2])
    assert float(psi) == pytest.approx(math.radians(static.start[2]), abs=1e-6)
    assert "<cylinder" not in make_nimm_mjcf(static)


def test_open_loop_profile_matches_kinematic(setup):
    """5 s open loop ends within 0.5 m and 0.2 rad of the kinematic body; mirror symmetric."""
    cfg, static, body, rollout = setup
    us = profile()
    d0 = stack(body.init(), body.init())
    dn, poses, _ = rollout(d0, jnp.asarray(np.stack([us, -us], 1)))
    poses = np.asarray(poses)
    assert np.all(np.isfinite(poses))
    # kinematic reference (spec §8: v = 1.13 m/s, yaw rate -4.12 u)
    kin, p = make_body(static), params_from_config(cfg).env

    def kstep(s, u):
        s = kin.step(s, u, 1.0, p)
        return s, jnp.stack(kin.pose(s))

    _, kposes = jax.lax.scan(kstep, kin.init(), jnp.asarray(us))
    kx, ky, kpsi = np.asarray(kposes[-1])
    x, y, psi = poses[-1, 0]
    assert math.hypot(x - kx, y - ky) < 0.5, (x, y, kx, ky)
    assert abs(psi - kpsi) < 0.2, (psi, kpsi)
    # the path is not trivial: it moved ~5.6 m and turned right first (u > 0 = clockwise)
    assert math.hypot(x - 5.0, y + 21.0) > 4.5
    assert poses[200, 0, 2] < math.pi / 2 - 0.6
    # steering -u mirrors the path about the start line x = 5 (heading 90 deg)
    xm, ym, psim = poses[-1, 1]
    assert xm - 5.0 == pytest.approx(-(x - 5.0), abs=0.05)
    assert ym == pytest.approx(y, abs=0.05)
    assert psim - math.pi / 2 == pytest.approx(-(psi - math.pi / 2), abs=0.02)
    # the body stays upright on its wheels
    assert np.all(np.abs(np.asarray(dn.qpos[:, 2]) - 0.3) < 0.01)


def test_box_blocks_and_ir_fails(setup):
    """Driving straight into the box stops the robot; the low-passed IR side sum exceeds 0.8."""
    cfg, static, body, rollout = setup
    d0 = stack(body.place(-5.0, -13.0, math.pi / 2), body.place(-5.5, -14.0, math.pi / 2))
    dn, poses, rays = rollout(d0, jnp.zeros((N_STEPS, 2), jnp.float32))
    poses, rays = np.asarray(poses), np.asarray(rays)
    ranges = np.asarray(static.rays.ranges)
    for lane in range(2):
        y = poses[:, lane, 1]
        # stopped at the face: the nose (+0.5 m) at the box, no progress in the last second
        assert BOX_FACE_Y - 0.6 < y[-1] < BOX_FACE_Y - 0.4, y[-1]
        assert abs(y[-1] - y[-101]) < 0.02
        assert y[-101] > y[0] + 1.5  # it did drive there first
        assert abs(poses[-1, lane, 2] - math.pi / 2) < 0.1
        # IR: values (range - len) / range, side sums, low-pass gain 0.99 from 0 (spec §2.2)
        vals = np.maximum(0.0, (ranges - rays[:, lane]) / ranges)
        lp = np.zeros(len(static.rays.groups))
        for v in vals:
            lp = 0.99 * lp + 0.01 * np.array([v[list(g)].sum() for g in static.rays.groups])
        assert lp.max() > 0.8, lp
        # the MJX rays agree with the 2-D ray caster along the whole approach
        ref = jax.vmap(lambda p: geometry.cast_rays(
            static.obstacles, *geometry.ray_world((p[0], p[1], p[2]), static.rays.offsets, static.rays.angles),
            jnp.asarray(ranges, jnp.float32)))(jnp.asarray(poses[:, lane]))
        np.testing.assert_allclose(rays[:, lane], np.asarray(ref), atol=2e-3)
    # reset: back to the start pose at rest
    r = body.reset(jax.tree_util.tree_map(lambda x: x[0], dn))
    x, y, psi = body.pose(r)
    assert (float(x), float(y), float(psi)) == pytest.approx((5.0, -21.0, math.pi / 2), abs=1e-5)
    assert float(jnp.max(jnp.abs(r.qvel))) == 0.0


def _hand(angle, dist_to_face):
    """Length (m) of a ray from an origin dist_to_face (m) in front of a plane face, aimed at
    ``angle`` (rad) from the face normal."""
    return dist_to_face / math.cos(angle)


@pytest.mark.parametrize("x,y,psi_deg,face", [
    (-5.0, -11.5, 90.0, BOX_FACE_Y),  # facing the box, face 0.5 m ahead of the nose
    (23.5, 0.0, 0.0, 25.0),  # facing the east wall (inner face x = 25)
    (-13.8, 5.0, 180.0, -15.0),  # facing the west wall (inner face x = -15)
])
def test_rays_hand_computed(setup, x, y, psi_deg, face):
    _, static, body, _ = setup
    lengths = np.asarray(jax.jit(body.ray_lengths)(body.place(x, y, math.radians(psi_deg))))
    centre_to_face = abs(face - (y if psi_deg == 90.0 else x))
    d18, d45, d30 = math.radians(18), math.radians(45), math.radians(30)
    # front rays from the nose (0.5 m ahead), side rays from the body centre line (0 m ahead)
    front = _hand(d18, centre_to_face - 0.5)
    side45, side30 = _hand(d45, centre_to_face), _hand(d30, centre_to_face)
    # order of static.rays: front_right, front_left, left45, left30, right45, right30
    expect = [front, front, side45, side30, side45, side30]
    expect = np.minimum(expect, static.rays.ranges)
    np.testing.assert_allclose(lengths, expect, atol=1e-3)
    assert np.any(lengths < np.asarray(static.rays.ranges))  # not all out of range


def test_rays_random_poses_match_2d_caster(setup):
    """64 random poses: MJX rays equal the 2-D caster (walls and the box; robot geoms ignored)."""
    _, static, body, _ = setup
    rng = np.random.default_rng(0)
    poses = []
    while len(poses) < 64:
        x, y = rng.uniform(-15, 25), rng.uniform(-24, 16)
        if not bool(geometry.collides(static.obstacles, x, y, 0.6)):
            poses.append((x, y, rng.uniform(-math.pi, math.pi)))
    poses = jnp.asarray(np.array(poses), jnp.float32)
    mj = jax.jit(jax.vmap(lambda p: body.ray_lengths(body.place(p[0], p[1], p[2]))))(poses)
    ranges = jnp.asarray(static.rays.ranges, jnp.float32)
    ref = jax.vmap(lambda p: geometry.cast_rays(
        static.obstacles, *geometry.ray_world((p[0], p[1], p[2]), static.rays.offsets, static.rays.angles),
        ranges))(poses)
    np.testing.assert_allclose(np.asarray(mj), np.asarray(ref), atol=2e-3)
    assert np.mean(np.asarray(mj) < np.asarray(ranges)) > 0.02  # some rays do hit
