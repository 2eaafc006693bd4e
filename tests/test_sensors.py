"""Sensor geometry in the original units and ray casting (spec §1.3, §2.1, §2.2, §3.1, §4.1)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lmnav import loop
from lmnav.config import load_config, apply_overrides
from lmnav.envs import geometry, sensors
from lmnav.params import static_from_config, params_from_config, landmark_arrays


def _start_obs(name):
    cfg = load_config(name)
    st = static_from_config(cfg)
    body = loop.make_body(st)
    b = body.init()
    xy, dz = landmark_arrays(st)
    raw = sensors.landmark_channels(body.pose(b), xy, dz, st.kind)
    return cfg, st, raw


def test_exp1_initial_bearings_positive_right():
    _, _, raw = _start_obs("exp1")
    theta = np.arctan2(raw[:, 1], raw[:, 0])
    np.testing.assert_allclose(theta, [-0.611, 0.257, -0.245], atol=1e-3)


def test_exp1_quadratic_distance_units():
    _, st, raw = _start_obs("exp1")
    d = 0.001 * np.hypot(raw[:, 0], raw[:, 1])
    # S1 at (-2,-11) from (5,-21): h = sqrt(49+100); dz = 3.5 - 0.3 = 3.2
    h = math.hypot(7, 10)
    assert d[0] == pytest.approx(0.001 * h * math.sqrt(h * h + 3.2 ** 2), rel=1e-5)


def test_exp2_distance_to_t1_at_start():
    _, st, raw = _start_obs("exp2")
    d = 0.001 * np.hypot(raw[:, 0], raw[:, 1])
    assert d[4] == pytest.approx(0.08525, abs=2e-5)  # spec: 0.08526 logged, 0.08525 predicted


def test_amos_bearing_positive_left_and_linear_distance():
    cfg, st, raw = _start_obs("exp3")
    theta = np.arctan2(raw[:, 1], raw[:, 0])
    assert theta[6] == pytest.approx(1.83, abs=0.01)  # white sphere SW: to the LEFT of a robot facing north
    dist = 0.1 * np.hypot(raw[:, 0], raw[:, 1])
    assert dist[4] == pytest.approx(0.1 * 5.009, abs=1e-3)
    assert dist[5] == pytest.approx(0.1 * 2.5, abs=1e-3)


def test_amos_filter_chain():
    """Component low-pass 0.9 (never reset), distance x0.1 + low-pass 0.9, bearing low-pass 0.98."""
    cfg = load_config("exp3")
    st, p = static_from_config(cfg), params_from_config(cfg).env
    s = sensors.init(8, 2, 2)
    raw = jnp.tile(jnp.array([[3.0, 4.0]]), (8, 1))
    zeros = jnp.zeros(8 * 2 + 2)
    p0 = p.replace(noise=jnp.float32(0.0))
    s1, o1 = sensors.update(s, raw, jnp.zeros(2), zeros, st.rays.groups, p0, "amos")
    np.testing.assert_allclose(s1.comp[0], [0.3, 0.4], rtol=1e-6)
    assert float(o1.d[0]) == pytest.approx(0.1 * 0.5, rel=1e-5)
    assert float(o1.d_f[0]) == pytest.approx(0.1 * 0.1 * 0.5, rel=1e-5)
    assert float(o1.theta[0]) == pytest.approx(0.02 * math.atan2(4, 3), rel=1e-5)
    r = sensors.reset_trial(s1, jnp.ones(8, bool))
    np.testing.assert_allclose(r.comp, s1.comp)  # components carry over
    assert float(r.dist_f[0]) == 0.0 and float(r.bearing[0]) == 0.0
    # sensors.distance_filter_reset=false: d~ carries over like the components
    k = sensors.reset_trial(s1, jnp.ones(8, bool), reset_distance=False)
    assert float(k.dist_f[0]) == pytest.approx(0.1 * 0.1 * 0.5, rel=1e-5) and float(k.rays[0]) == 0.0


def test_noise_is_ar1_with_spec_scale():
    cfg = load_config("exp1")
    p = params_from_config(cfg).env
    s = sensors.init(3, 6, 2)
    keys = jax.random.split(jax.random.PRNGKey(0), 3000)

    def f(s, k):
        u = jax.random.uniform(k, (12,), minval=-1.0, maxval=1.0)
        s, o = sensors.update(s, jnp.ones((3, 2)), jnp.zeros(6), u, ((1, 2, 3), (0, 4, 5)), p, "nimm")
        return s, s.noise

    _, n = jax.lax.scan(f, s, keys)
    sd = float(jnp.std(n[200:]))
    assert sd == pytest.approx(0.021, abs=0.003)  # stationary sd of 0.9 n + sqrt(0.1) 0.05 U(-1,1)


def _box_obstacle(centre, size, yaw_deg):
    arena = apply_overrides(load_config("exp1"), []).arena
    obs = geometry.obstacles_from_arena(arena)
    return geometry.Obstacles(obs.centre + (tuple(centre),), obs.half + ((size[0] / 2, size[1] / 2),),
                              obs.yaw + (math.radians(yaw_deg),), obs.height + (1.0,))


def test_ray_against_wall_and_rotated_box():
    arena = load_config("exp1").arena
    obs = geometry.obstacles_from_arena(arena)
    o = jnp.array([[5.0, -21.0], [5.0, -21.0]])
    d = jnp.array([[0.0, -1.0], [1.0, 0.0]])  # south wall (y=-24) at 3 m; east wall (x=25) at 20 m
    L = geometry.cast_rays(obs, o, d, jnp.array([10.0, 30.0]))
    np.testing.assert_allclose(L, [3.0, 20.0], atol=1e-4)
    # a diagonal ray to the south wall: 3 / cos(45 deg)
    L = geometry.cast_rays(obs, o[:1], jnp.array([[math.sqrt(0.5), -math.sqrt(0.5)]]), jnp.array([10.0]))
    assert float(L[0]) == pytest.approx(3 * math.sqrt(2), abs=1e-4)
    # a 2 x 2 box rotated by 45 deg centred 5 m east: its near vertex is at sqrt(2) from the centre
    ob = _box_obstacle((10.0, -21.0), (2.0, 2.0), 45.0)
    L = geometry.cast_rays(ob, o[1:], d[1:], jnp.array([30.0]))
    assert float(L[0]) == pytest.approx(5.0 - math.sqrt(2), abs=1e-4)
    # out of range -> clipped to the range
    L = geometry.cast_rays(obs, o[1:], d[1:], jnp.array([3.0]))
    assert float(L[0]) == pytest.approx(3.0)


def test_collision_blocks_translation_but_not_rotation():
    cfg = load_config("exp1")
    st, p = static_from_config(cfg), params_from_config(cfg).env
    body = loop.make_body(st)
    s = body.init().replace(y=jnp.float32(15.0), psi=jnp.float32(math.pi / 2))  # 1 m below the north wall
    for _ in range(200):
        s = body.step(s, jnp.float32(0.1), jnp.float32(1.0), p)
    assert float(s.y) < 16.0 - 0.5 + 1e-3  # never inside the wall (body radius 0.5)
    assert float(s.psi) < math.pi / 2  # it still turned (u > 0: clockwise)


def test_nimm_ray_values_and_side_sums_at_a_wall():
    cfg = load_config("exp1")
    st = static_from_config(cfg)
    body = loop.make_body(st)
    s = body.init().replace(y=jnp.float32(15.0))  # facing north, nose 0.5 m from the wall face
    L = np.asarray(body.ray_lengths(s))
    # front rays start at +0.5 m forward: wall at 1.0 - 0.5 = 0.5 m ahead, aimed 18 deg outward
    assert L[0] == pytest.approx(0.5 / math.cos(math.radians(18)), abs=1e-3)
    # side rays from y=15 at 45 deg: 1 / cos(45)
    assert L[2] == pytest.approx(1.0 / math.cos(math.radians(45)), abs=1e-3)


def test_slide_keeps_the_tangential_part_of_a_step():
    arena = load_config("exp1").arena  # walls at x = 25 (east) and y = 16 (north)
    obs = geometry.obstacles_from_arena(arena)
    f = jnp.float32
    # 0.5 m disc touching the east wall, stepping north-east: x is held at 25 - 0.5, y moves on
    x, y = geometry.slide(obs, f(24.5), f(0.0), f(24.6), f(0.1), 0.5)
    assert float(x) == pytest.approx(24.5, abs=1e-3) and float(y) == pytest.approx(0.1, abs=1e-6)
    # a free step is returned unchanged
    x, y = geometry.slide(obs, f(0.0), f(0.0), f(0.1), f(0.1), 0.5)
    assert (float(x), float(y)) == (pytest.approx(0.1), pytest.approx(0.1))
    # into the north-east corner: pushed out of both walls
    x, y = geometry.slide(obs, f(24.49), f(15.49), f(24.6), f(15.6), 0.5)
    assert float(x) <= 24.5 and float(y) <= 15.5
    assert not bool(geometry.collides(obs, x, y, 0.5))
    # a 2 x 2 box rotated by 45 deg at the origin: a disc moving east against its south-west face
    # slides along the face (its distance to the box stays the radius)
    ob = _box_obstacle((0.0, 0.0), (2.0, 2.0), 45.0)
    r = 0.3
    # start on the outward normal of the south-west face, at distance r from it
    n = np.array([-1.0, -1.0]) / math.sqrt(2)
    p0 = (n * (1.0 + r)).astype(np.float32)  # the face is 1 m (half the side) from the centre
    step = np.array([0.05, 0.0], np.float32)  # half into the face, half along it
    x, y = geometry.slide(ob, f(p0[0]), f(p0[1]), f(p0[0] + step[0]), f(p0[1] + step[1]), r)
    moved = np.array([float(x), float(y)]) - p0
    tangent = np.array([1.0, -1.0]) / math.sqrt(2)
    assert float(moved @ tangent) == pytest.approx(float(step @ tangent), abs=1e-4)
    assert float(moved @ n) == pytest.approx(0.0, abs=1e-4)


def test_stop_and_slide_bodies_against_a_wall():
    """Driving obliquely into the north wall: "stop" stays put once in contact, "slide" runs along
    the wall; neither ever overlaps it."""
    cfg = load_config("exp1")
    ends = {}
    for mode in ("stop", "slide"):
        c = apply_overrides(cfg, [f"robot.collision={mode}"])
        st, p = static_from_config(c), params_from_config(c).env
        body = loop.make_body(st)
        s = body.init().replace(x=jnp.float32(0.0), y=jnp.float32(15.0), psi=jnp.float32(math.radians(60)))
        for _ in range(300):  # 3 s at 1.13 m/s, no turning
            s = body.step(s, jnp.float32(0.0), jnp.float32(1.0), p)
            assert float(s.y) <= 15.5 + 1e-3
        ends[mode] = float(s.x)
    assert ends["stop"] < 0.6  # stopped after ~0.5 m of travel (0.29 m of x)
    assert ends["slide"] > 3.0 * 1.13 * math.cos(math.radians(60)) * 0.9


def test_inward_normal_wall_and_rotated_box():
    """Hand cases: a disc overlapping the Exp. 1 west wall (inner face x = -15) points west; one
    overlapping a box yawed 45 deg at its flat face points along the face normal; a free disc
    touches nothing."""
    obs = static_from_config(load_config("exp1")).obstacles
    wx, wy, t = geometry.inward_normal(obs, jnp.float32(-14.8), jnp.float32(0.0), 0.5)
    assert bool(t) and float(wx) == pytest.approx(-1.0, abs=1e-6) and float(wy) == pytest.approx(0.0, abs=1e-6)
    wx, wy, t = geometry.inward_normal(obs, jnp.float32(0.0), jnp.float32(0.0), 0.5)
    assert not bool(t) and float(wx) == 0.0 and float(wy) == 0.0
    box = geometry.Obstacles(centre=((0.0, 0.0),), half=((1.0, 1.0),), yaw=(math.pi / 4,), height=(1.0,))
    # a point 1.2 m from the centre along the face normal (cos 45, sin 45): 0.2 m from the face
    d = 1.2 / math.sqrt(2)
    wx, wy, t = geometry.inward_normal(box, jnp.float32(d), jnp.float32(d), 0.3)
    assert bool(t)
    np.testing.assert_allclose([float(wx), float(wy)], [-1 / math.sqrt(2), -1 / math.sqrt(2)], atol=1e-6)


def test_contact_turn_faces_the_wall_like_the_mjx_hexapod():
    """AMOS walking at 110 deg (20 deg off the wall line) into the west wall of Exp. 3: with the
    config's robot.contact_turn_rate it turns to face the wall (heading -> 180 deg) and stays within
    a metre of where it touched, as the MJX hexapod does (it ends at y = -2.26, heading 180;
    docs/fidelity.md); with rate 0 it slides north along the wall at 110 deg. Each turning step is
    rate * sin(phi) * dt, phi the angle from the heading to the wall normal."""
    rate0 = load_config("exp3").robot.contact_turn_rate
    assert rate0 > 0
    ends = {}
    for rate in (0.0, rate0):
        c = load_config("exp3", ["robot.start=[-0.05, -3.0, 110]", f"robot.contact_turn_rate={rate}"])
        st, p = static_from_config(c), params_from_config(c).env
        body = loop.make_body(st)
        s = body.init()
        for i in range(600):
            prev = s
            s = body.step(s, jnp.float32(0.0), jnp.float32(1.0), p)
            assert float(s.x) >= -0.5 + 0.3 - 1e-3  # never into the wall
            if rate > 0 and float(s.psi) != float(prev.psi):  # one turning step, by hand
                phi = math.pi - float(prev.psi)
                assert float(s.psi) - float(prev.psi) == pytest.approx(rate * math.sin(phi) * 0.1, abs=1e-6)
        ends[rate] = (math.degrees(float(s.psi)), float(s.y))
    assert ends[0.0][0] == pytest.approx(110.0, abs=1e-3) and ends[0.0][1] > -1.0  # slid north
    assert ends[rate0][0] > 175.0 and ends[rate0][1] < -1.9  # turned to the wall, stopped


def test_speed_lag_from_standstill_hand_computed():
    """robot.speed_lag (spec §8, NIMM tau ~ 0.05 s): the drive level follows the command, first order.
    Exp. 2 (dt 0.02 s, 1.13 m/s, 4.33 rad/s per u), u = 0.04 held for the 11 warm-up steps (0.22 s)
    from rest: path 1.13 (0.22 - 0.05 (1 - e^-4.4)) = 0.19279 m instead of 0.2486 m, heading
    change 4.33 * 0.04 * 0.170614 = 0.029551 rad instead of 0.038104 rad, drive 1 - e^-4.4 = 0.98772."""
    for lag, path, turn, drive in ((0.05, 0.192794, 0.029551, 0.987723), (0.0, 0.2486, 0.038104, 0.0)):
        c = load_config("exp2", [f"robot.speed_lag={lag}"])
        st, p = static_from_config(c), params_from_config(c).env
        body = loop.make_body(st)
        assert st.speed_lag == (lag > 0)
        s0 = body.init()
        assert float(s0.drive) == 0.0  # the robot starts at rest
        s = s0
        for _ in range(11):
            s = body.step(s, jnp.float32(0.04), jnp.float32(1.0), p)
        moved = math.hypot(float(s.x - s0.x), float(s.y - s0.y))
        assert moved == pytest.approx(path, abs=2e-4), lag  # the 4e-3 rad turn bends the path by < 1e-6 m
        assert float(s0.psi - s.psi) == pytest.approx(turn, abs=2e-6), lag
        assert float(s.drive) == pytest.approx(drive, abs=1e-6), lag
        assert float(body.reset(s).drive) == 0.0  # a teleport to the start leaves it at rest
    # the wheel command 0 (after the final goal) runs the drive down with the same lag: from 1,
    # one step moves 1.13 * 0.02 * (0.05 / 0.02) (1 - e^-0.4) = 0.018627 m, leaving e^-0.4
    c = load_config("exp2", ["robot.speed_lag=0.05"])
    st, p = static_from_config(c), params_from_config(c).env
    body = loop.make_body(st)
    s0 = body.init().replace(drive=jnp.float32(1.0))
    s = body.step(s0, jnp.float32(0.0), jnp.float32(0.0), p)
    assert float(s.y - s0.y) == pytest.approx(0.018627, abs=4e-6)
    assert float(s.drive) == pytest.approx(math.exp(-0.4), abs=1e-6)


def test_turn_lag_hand_computed():
    """robot.turn_lag (Exp. 4: 0.04 s, fitted to the authors' rebuilt simulation): the yaw rate follows
    the command, first order. dt 0.04 s, 4.35 rad/s per u, u = 0.2 held from rest, full drive: the
    heading after n steps is -0.87 (0.04 n - 0.04 (1 - e^-n)): n = 1: -0.0128022 rad, n = 5:
    -0.139435 rad (instant: -0.0348, -0.174); omega after 5 steps -0.87 (1 - e^-5) = -0.864138."""
    for lag, psi1, psi5, om5 in ((0.04, -0.0128022, -0.139435, -0.864138), (0.0, -0.0348, -0.174, 0.0)):
        c = load_config("exp4", [f"robot.turn_lag={lag}", "robot.speed_lag=0"])
        st, p = static_from_config(c), params_from_config(c).env
        assert st.turn_lag == (lag > 0)
        body = loop.make_body(st)
        s0 = body.init()
        assert float(s0.omega) == 0.0
        s, psis = s0, []
        for _ in range(5):
            s = body.step(s, jnp.float32(0.2), jnp.float32(1.0), p)
            psis.append(float(s.psi - s0.psi))
        assert psis[0] == pytest.approx(psi1, abs=2e-6), lag
        assert psis[4] == pytest.approx(psi5, abs=5e-6), lag
        assert float(s.omega) == pytest.approx(om5, abs=2e-6), lag
        assert float(body.reset(s).omega) == 0.0  # a teleport leaves the robot at rest
        # the path still goes straight ahead at the start of each step: the position uses psi before the step
        assert float(s.x - s0.x) == pytest.approx(0.0, abs=0.02)
    # with the speed lag too, the command itself is scaled by the drive level
    c = load_config("exp4", ["robot.speed_lag=0.05"])
    st, p = static_from_config(c), params_from_config(c).env
    assert st.turn_lag and st.speed_lag and float(p.turn_lag) == pytest.approx(0.04)
    body = loop.make_body(st)
    s = body.step(body.init(), jnp.float32(0.2), jnp.float32(1.0), p)
    g = 1.0 - 1.25 * (1.0 - math.exp(-0.8))  # the drive's mean over the first step (tau 0.05 s)
    assert float(s.psi) - math.pi / 2 == pytest.approx(-0.87 * g * 0.04 * math.exp(-1.0), abs=2e-6)


def test_speed_lag_restarts_at_rest_after_a_teleport():
    """In the loop, the step that ends a trial (ray failure) teleports the robot with drive 0."""
    c = load_config("exp2", ["robot.speed_lag=0.05", "robot.start=[27, -9.5, 90]"])  # 2.5 m south of b3
    st, p = static_from_config(c), params_from_config(c)
    body = loop.make_body(st)
    step = jax.jit(loop.make_step(st, body))
    s = loop.init_state(st, body, jax.random.PRNGKey(0), p)
    drives = []
    for _ in range(400):
        s, _m = step(s, p)
        drives.append(float(s.body.drive))
        if bool(s.task.reset_pending):
            break
    assert bool(s.task.reset_pending), "the robot should have failed at the box"
    assert drives[-1] == 0.0 and max(drives) > 0.9  # it had reached full speed before the teleport


def test_ray_inside_exit_hand_computed():
    """sensors.ray_inside: a ray starting inside a box hits at 0 ("zero") or where it leaves the box
    ("exit", ODE's dCollideRayBox). Box centred at (10, 0), 4 x 2 m."""
    from lmnav import baseline_numpy as bn

    ob = _box_obstacle((10.0, 0.0), (4.0, 2.0), 0.0)
    o = jnp.array([[9.0, 0.0], [9.0, 0.0], [9.0, 0.0], [5.0, 0.0], [10.0, 0.5]])
    d = jnp.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [1.0, 0.0], [-math.sqrt(0.5), math.sqrt(0.5)]])
    ranges = jnp.array([5.0, 5.0, 2.0, 5.0, 5.0])
    # inside: 3 m to the east face, 1 m to the north face, the east face beyond a 2 m range (no
    # hit), from outside the entry at 3 m either way, diagonally to the north face 0.5 sqrt(2)
    want = {"zero": [0.0, 0.0, 0.0, 3.0, 0.0], "exit": [3.0, 1.0, 2.0, 3.0, 0.5 * math.sqrt(2)]}
    boxes = bn._obstacle_arrays(ob)
    for rule, w in want.items():
        L = geometry.cast_rays(ob, o, d, ranges, rule)
        np.testing.assert_allclose(L, w, atol=1e-5, err_msg=rule)
        np.testing.assert_allclose(bn.cast_rays(boxes, np.asarray(o), np.asarray(d), np.asarray(ranges), rule), w,
                                   atol=1e-5, err_msg=rule)
    assert load_config("exp1").sensors.ray_inside == "zero" and load_config("exp4").sensors.ray_inside == "exit"


@pytest.mark.parametrize("depth", [0.0, 0.05])
def test_contact_depth_stop_distance_hand_computed(depth):
    """robot.contact_depth: the collision disc sits that far behind the centre, so a body driving
    into a wall stops with its centre 0.5 - depth cos(incidence) from the face (head-on:
    0.45 for 0.05), and turning in place there never lets the disc into the wall. Exp. 1's north
    wall face at y = 16."""
    cfg = load_config("exp1", [f"robot.contact_depth={depth}"])
    st, p = static_from_config(cfg), params_from_config(cfg).env
    body = loop.make_body(st)
    step = jax.jit(lambda s, u: body.step(s, jnp.float32(u), jnp.float32(1.0), p))
    for inc_deg in (0.0, 60.0):
        s = body.init().replace(x=jnp.float32(0.0), y=jnp.float32(15.0), psi=jnp.float32(math.radians(90.0 - inc_deg)))
        for _ in range(150):
            s = step(s, 0.0)
            assert abs(float(s.x)) < 10.0  # still against the same wall, clear of the corners
        gap = 16.0 - float(s.y)
        assert gap == pytest.approx(0.5 - depth * math.cos(math.radians(inc_deg)), abs=2e-4), inc_deg
    for _ in range(60):  # turn on the spot against the wall (u = 1: clockwise), still driving
        s = step(s, 1.0)
        cx, cy = float(s.x) - depth * math.cos(float(s.psi)), float(s.y) - depth * math.sin(float(s.psi))
        assert 16.0 - cy >= 0.5 - 1e-4
    with pytest.raises(Exception, match="robot.contact_depth"):
        load_config("exp1", ["robot.contact_depth=0.5"])
