"""The MJX AMOS II hexapod: walking, steering, standing still, reset, rays, model structure."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

pytest.importorskip("mujoco.mjx")

from lmnav.config import load_config  # noqa: E402
from lmnav.envs import mjx_amos  # noqa: E402
from lmnav.envs.geometry import Obstacles  # noqa: E402
from lmnav.params import static_from_config  # noqa: E402

N_STEPS = 200  # control steps of 0.1 s
NOMINAL = N_STEPS * 0.1 * 0.041  # m, the log-fitted distance at u = 0
START = (3.5, -3.0, 90.0)
LANES = ((0.0, 1.0), (0.4, 1.0), (-0.4, 1.0), (0.0, 0.0))  # (u, go)


def _static(start, obstacles=Obstacles((), (), (), ())):
    return dataclasses.replace(static_from_config(load_config("exp3")), start=start, obstacles=obstacles)


@pytest.fixture(scope="module")
def walk():
    body = mjx_amos.make_mjx_amos_body(_static(START))

    def roll(u, go):
        def f(s, _):
            s = body.step(s, u, go, None)
            x, y, psi = body.pose(s)
            return s, jnp.stack([x, y, psi, s.data.qpos[2]])

        return jax.lax.scan(f, body.init(jax.random.PRNGKey(0)), None, length=N_STEPS)

    u = jnp.asarray([a for a, _ in LANES], jnp.float32)
    go = jnp.asarray([b for _, b in LANES], jnp.float32)
    final, track = jax.jit(jax.vmap(roll))(u, go)
    return body, final, np.asarray(track)


def _lane(final, i):
    return jax.tree_util.tree_map(lambda x: x[i], final)


def test_walks_forward_at_about_the_logged_speed(walk):
    _, _, track = walk
    p = track[0]
    h = math.radians(START[2])
    d = p[-1, :2] - np.array(START[:2])
    along = d @ np.array([math.cos(h), math.sin(h)])
    across = d @ np.array([-math.sin(h), math.cos(h)])
    assert 0.6 * NOMINAL < along < 1.5 * NOMINAL, along
    assert abs(across) < 0.15, across
    assert abs(np.unwrap(p[:, 2])[-1] - h) < 0.15  # no strong drift at u = 0
    assert np.all((p[:, 3] > 0.08) & (p[:, 3] < 0.2))  # trunk stays up (m)


def test_turns_right_for_positive_u_and_left_for_negative_u(walk):
    _, _, track = walk
    h = math.radians(START[2])
    dpsi = {u: np.unwrap(track[i, :, 2])[-1] - h for i, (u, go) in enumerate(LANES) if go}
    # expected |dpsi| ~ 0.14 * 0.4 * 18 s ~ 1 rad; u > 0 is clockwise (psi decreases)
    assert dpsi[0.4] < -0.4, dpsi
    assert dpsi[-0.4] > 0.4, dpsi
    assert abs(dpsi[0.4] + dpsi[-0.4]) < 0.25  # mirror-symmetric steering
    # turning still walks (speed drops roughly as 1 - 0.3 |u|)
    for i in (1, 2):
        path = np.linalg.norm(np.diff(track[i, ::20, :2], axis=0), axis=1).sum()
        assert 0.5 * NOMINAL < path, path


def test_go_zero_stands_still(walk):
    _, _, track = walk
    p = track[3]
    assert np.linalg.norm(p[-1, :2] - np.array(START[:2])) < 0.03
    assert abs(p[-1, 2] - math.radians(START[2])) < 0.05
    assert np.all(p[:, 3] > 0.08)


def test_reset_teleports_to_start_and_keeps_the_cpg(walk):
    body, final, _ = walk
    s = _lane(final, 1)
    r = jax.jit(body.reset)(s)
    x, y, psi = body.pose(r)
    np.testing.assert_allclose([float(x), float(y), float(psi)], [START[0], START[1], math.radians(START[2])],
                               atol=1e-5)
    assert float(jnp.abs(r.data.qvel).max()) == 0.0
    np.testing.assert_array_equal(np.asarray(r.cpg), np.asarray(s.cpg))
    # the reset state is a drop-in replacement (same pytree structure, shapes and dtypes)
    assert jax.tree_util.tree_structure(r) == jax.tree_util.tree_structure(s)
    for a, b in zip(jax.tree_util.tree_leaves(r), jax.tree_util.tree_leaves(s)):
        assert jnp.shape(a) == jnp.shape(b) and jnp.result_type(a) == jnp.result_type(b)


def test_rays_read_the_hand_computed_distance_to_a_wall_in_front():
    # wall face at x = 0.515 m (box centre 0.615, half depth 0.1), robot at the origin heading 10 deg
    face, psi_deg = 0.515, 10.0
    wall = Obstacles(((face + 0.1, 0.0),), ((0.1, 1.0),), (0.0,), (0.5,))
    body = mjx_amos.make_mjx_amos_body(_static((0.0, 0.0, psi_deg), wall))
    s = body.init()
    psi = math.radians(psi_deg)
    want = []
    for (fwd, left), ang in zip(body.rays.offsets, body.rays.angles):
        ox = fwd * math.cos(psi) - left * math.sin(psi)
        want.append((face - ox) / math.cos(psi + ang))
    assert body.rays.names == ("us_right", "us_left")
    rl = jax.jit(body.ray_lengths)
    got = np.asarray(rl(s))
    np.testing.assert_allclose(got, want, atol=2e-4)
    assert got[0] < got[1]  # the right ray (-14 deg) is closer to the wall normal at psi = +10 deg
    # 0.3 m further back the wall is out of the 0.4 m range
    back = s.replace(data=s.data.replace(qpos=s.data.qpos.at[0].add(-0.3)))
    np.testing.assert_allclose(np.asarray(rl(back)), [0.4, 0.4])
    # the robot's own legs and the ground are never hit (group filter): open arena reads 0.4
    free = mjx_amos.make_mjx_amos_body(_static((0.0, 0.0, 0.0)))
    np.testing.assert_allclose(np.asarray(jax.jit(free.ray_lengths)(free.init())), [0.4, 0.4])


def test_model_structure():
    st = static_from_config(load_config("exp3"))
    m = mujoco.MjModel.from_xml_string(mjx_amos.make_amos_mjcf(st))
    assert m.opt.timestep == pytest.approx(0.01) and st.control_interval == 10
    assert m.nu == 18 and m.njnt == 19  # free joint + 6 legs x (TC, CTr, FTi)
    assert not np.any(m.geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER)
    robot = m.body_rootid[m.geom_bodyid] != 0
    assert np.all(m.geom_contype[robot] == 0) and np.all(m.geom_conaffinity[robot] == 0)
    name = lambda i: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i)  # noqa: E731
    # (robot geom, world geom) per explicit pair; MuJoCo may store either order
    pairs = {tuple(sorted((name(a), name(b)), key=lambda g: g == "ground" or g.startswith("obstacle")))
             for a, b in zip(m.pair_geom1, m.pair_geom2)}
    assert len(pairs) == m.npair == 6 + 3 * len(st.obstacles.yaw)
    assert all(a.endswith("_foot") or a == "trunk" for a, _ in pairs)
    assert all(b == "ground" or b.startswith("obstacle") for _, b in pairs)
    assert {f"{leg}_foot" for leg in ("R0", "R1", "R2", "L0", "L1", "L2")} <= {a for a, b in pairs if b == "ground"}
    assert 2.0 < m.body_subtreemass[1] < 8.0  # kg
    trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "trunk")
    assert 2 * (m.geom_size[trunk, 0] + m.geom_size[trunk, 1]) == pytest.approx(0.43)


def test_shipped_asset_is_in_sync():
    assert mjx_amos.ASSET_PATH.read_text() == mjx_amos.standalone_mjcf()
    m = mujoco.MjModel.from_xml_path(str(mjx_amos.ASSET_PATH))
    assert m.nu == 18


def test_walking_into_a_wall_is_blocked():
    face = 0.515  # wall face (m) in front of the robot at the origin heading +x
    wall = Obstacles(((face + 0.1, 0.0),), ((0.1, 1.0),), (0.0,), (0.5,))
    body = mjx_amos.make_mjx_amos_body(_static((0.0, 0.0, 0.0), wall))

    def roll(s):
        def f(s, _):
            s = body.step(s, 0.0, 1.0, None)
            return s, s.data.qpos[0]

        return jax.lax.scan(f, s, None, length=N_STEPS)

    s, x = jax.jit(roll)(body.init())
    x = np.asarray(x)
    assert np.all(np.isfinite(np.asarray(s.data.qpos)))
    assert x.max() > 0.15  # it did walk towards the wall ...
    assert x.max() + 0.215 < face + 0.01  # ... but the trunk nose never entered it
    assert float(s.data.qpos[2]) > 0.05
    rays = np.asarray(jax.jit(body.ray_lengths)(s))
    assert rays.min() < 0.05 and rays.max() < 0.4  # now nose to the wall (it may have yawed a bit)


# --------------------------------------------------------------------------------------------
# Cost levers (docs/mjx_amos_cost.md): MJCF-level checks, no MJX compile
# --------------------------------------------------------------------------------------------


def test_perimeter_walls_are_found_only_for_an_enclosing_four():
    from lmnav.envs.mjcf_arena import perimeter_walls

    st = static_from_config(load_config("exp3"))
    walls = perimeter_walls(st.obstacles)
    assert sorted(walls) == [0, 1, 2, 3]  # obstacles_from_arena puts the walls first; boxes are not walls
    (x0, x1), (y0, y1) = load_config("exp3").arena.x_range, load_config("exp3").arena.y_range
    faces = {i: (c, n) for i, (c, n, _) in walls.items()}
    assert faces[0] == ((x0, (y0 + y1) / 2), (1.0, 0.0)) and faces[1] == ((x1, (y0 + y1) / 2), (-1.0, 0.0))
    assert faces[2] == (((x0 + x1) / 2, y0), (0.0, 1.0)) and faces[3] == (((x0 + x1) / 2, y1), (0.0, -1.0))
    lone = Obstacles(((0.615, 0.0),), ((0.1, 1.0),), (0.0,), (0.5,))
    assert perimeter_walls(lone) == {} and perimeter_walls(Obstacles((), (), (), ())) == {}


def test_plane_walls_are_the_same_surface_seen_from_inside():
    st = static_from_config(load_config("exp3"))
    models = {w: mujoco.MjModel.from_xml_string(
        mjx_amos.make_amos_mjcf(st, dataclasses.replace(mjx_amos.DEFAULT_GEOMETRY, walls=w))) for w in ("box", "plane")}
    box, plane = models["box"], models["plane"]
    assert plane.npair == box.npair and plane.ngeom == box.ngeom
    assert np.sum(plane.geom_type == mujoco.mjtGeom.mjGEOM_PLANE) == 1 + 4  # ground + four walls
    rng = np.random.default_rng(0)
    group = np.array([0, 1, 0, 0, 0, 0], np.uint8)
    datas = {w: mujoco.MjData(m) for w, m in models.items()}
    for w, m in models.items():
        mujoco.mj_forward(m, datas[w])
    gid = np.zeros(1, np.int32)
    n_hit_wall = 0
    for _ in range(400):  # horizontal rays from random points inside the arena, at trunk height
        p = np.array([rng.uniform(-0.45, 7.45), rng.uniform(-6.95, 0.95), 0.1])
        a = rng.uniform(0, 2 * math.pi)
        v = np.array([math.cos(a), math.sin(a), 0.0])
        hb = mujoco.mj_ray(box, datas["box"], p, v, group, 1, -1, gid)
        idb = int(gid[0])
        hp = mujoco.mj_ray(plane, datas["plane"], p, v, group, 1, -1, gid)
        assert int(gid[0]) == idb and hp == pytest.approx(hb, abs=1e-9)
        n_hit_wall += idb in [mujoco.mj_name2id(box, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle{i}") for i in range(4)]
    assert n_hit_wall > 50  # the walls were really hit, not only the boxes


def test_contact_cap_substeps_and_solver_options_reach_the_model():
    st = static_from_config(load_config("exp3"))
    g = mjx_amos.geometry_with(["max_contact_points=12", "substeps=5", "ls_iterations=3", "iterations=2",
                                "cone=elliptic"])
    m = mujoco.MjModel.from_xml_string(mjx_amos.make_amos_mjcf(st, g))
    k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "max_contact_points")
    assert k >= 0 and m.numeric_data[m.numeric_adr[k]] == 12
    assert m.opt.timestep == pytest.approx(0.02) and g.n_substeps(st.control_interval) == 5
    assert (m.opt.ls_iterations, m.opt.iterations, m.opt.cone) == (3, 2, mujoco.mjtCone.mjCONE_ELLIPTIC)
    m0 = mujoco.MjModel.from_xml_string(mjx_amos.make_amos_mjcf(
        st, mjx_amos.geometry_with(["max_contact_points=-1"])))
    assert mujoco.mj_name2id(m0, mujoco.mjtObj.mjOBJ_NUMERIC, "max_contact_points") == -1
    with pytest.raises(ValueError, match="nope"):
        mjx_amos.geometry_with(["nope=1"])
    with pytest.raises(ValueError, match="substeps"):
        mjx_amos.geometry_with(["substeps=abc"])
