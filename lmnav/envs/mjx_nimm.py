"""MuJoCo MJX physics for the four-wheeled NIMM robot (spec §2.2, §3.2).

Robot (body frame: x forward, y left, z up; SI units: m, kg, s, rad, N m):

* body: a capsule of radius 0.25 m whose cylinder part is 0.5 m long, lying along the forward
  axis (overall length 1.0 m), centre 0.30 m above the ground, 8 kg, on a free joint;
* wheels: four spheres of radius 1/6 m, 1 kg each, centred at +-0.25 m forward and +-0.30 m
  lateral (they touch the ground when the body centre is at 0.30 m), each on a hinge about the
  lateral axis (positive rotation rolls forward) driven by a velocity servo (``<velocity>``
  actuator, ctrl = target wheel speed in rad/s).

Wheel target speeds (rad/s): left = go (0.5 + u) 15, right = go (0.5 - u) 15, so u > 0 turns
RIGHT (clockwise, yaw decreasing), as in the original (spec §2.2).

Calibration (``python -m experiments.calibrate_mjx``). The original ODE robot does not reach its
no-slip kinematics (1.25 m/s, 8.33 u rad/s): the log gives 1.13 m/s and a yaw rate of
-4.12 u rad/s, linear in u, with full speed in ~0.2 s. Three mechanisms reproduce this:

* skid steering: four wheels on a 0.5 m wheelbase must slip sideways to turn; with isotropic
  (elliptic-cone) friction this alone lowers the yaw rate to 8.33 x 0.6^2 / (0.6^2 + 0.5^2)
  = 4.92 u;
* soft tyre friction: ``impratio`` << 1 makes the frictional constraints much softer than the
  normal ones, so below the Coulomb limit the tyres creep like ODE's force-dependent slip
  (viscous, hence the yaw rate is linear in u), and the finite servo gain ``kv`` lets the wheels
  give way a little under that load (4.92 -> 4.2 u);
* rolling radius: ODE's soft contacts let the wheels sink and roll on an effective radius of
  1.13 / 1.25 of 1/6 m; MuJoCo's stiff contacts do not, so the servo tracks ``speed_ratio``
  (1.13 / 1.25) of the commanded wheel speed (actuator gear 1 / speed_ratio).

``forcerange`` (6, i.e. 6.6 N m per wheel at the joint) caps the servo torque: it shapes the
start (95 % of full speed after 0.225 s) and the flattening of the yaw-rate curve above
|u| ~ 0.3 (3.9 per unit u at |u| = 0.4); more torque makes the robot rear up (a wheelie) when it
pushes against a wall. Measured values (MJX, float32) are in the calibration script's docstring.

Collisions: only wheels-ground and chassis/wheels-vs-walls/boxes, as explicit ``<pair>``s (all
robot geoms have contype = conaffinity = 0). The chassis collides through three spheres of its
radius on its axis (a capsule proxy: MJX-JAX compiles sphere-box much faster than capsule-box
and has no cylinder-box at all); the capsule itself only carries mass and inertia. At most
``max_contact_points`` (8) contacts, the nearest ones, enter the solver: the four tyre contacts
plus the four closest obstacle points, which keeps the per-step cost independent of the number
of walls and boxes.

Rays: ``mujoco.mjx.ray`` against geom group 1 (walls and boxes) only, horizontal, at
:data:`RAY_HEIGHT` m, from the planar pose of the body; no hit -> the ray's range.

State: the ``mujoco.mjx.Data`` itself (a pytree; every method is pure and jit/vmap compatible).
Physics: timestep 0.01 s, implicitfast integrator, Newton solver, 5 iterations, 8 line-search
iterations, elliptic friction cones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from lmnav.envs import geometry
from lmnav.envs.mjcf_arena import OBSTACLE_GROUP, arena_worldbody_xml

BODY_RADIUS = 0.25  # m, capsule radius
BODY_HALF_LENGTH = 0.25  # m, half the cylinder part
BODY_HEIGHT = 0.30  # m, body centre above ground
WHEEL_RADIUS = 1.0 / 6.0  # m
WHEEL_X = 0.25  # m, forward offset of the axles
WHEEL_Y = 0.30  # m, lateral offset of the wheels
BODY_MASS = 8.0  # kg
WHEEL_MASS = 1.0  # kg
MAX_WHEEL_SPEED = 15.0  # rad/s per unit motor command
RAY_HEIGHT = 0.25  # m above ground
ROBOT_GROUP = 2  # geom group of the robot geoms (never hit by the rays)
WHEELS = ("fl", "rl", "fr", "rr")  # front/rear left, front/rear right
LANDMARK_SITE_RADIUS = 0.5  # m (sites are cosmetic: Static does not carry the radii)


@dataclass(frozen=True)
class NimmPhysics:
    """Physics constants of the MJX NIMM (hashable).

    kv: velocity-servo gain (N m per rad/s of actuator velocity); forcerange: servo force limit
    (actuator units; joint torque limit = forcerange / speed_ratio N m); speed_ratio: steady
    wheel speed / commanded wheel speed (actuator gear = 1 / speed_ratio); damping: viscous axle
    loss (N m per rad/s);
    armature: rotor inertia added to each wheel hinge (kg m^2); friction: tyre/ground sliding
    friction coefficient; solref / solreffriction: (time constant s, damping ratio) of the normal
    and frictional tyre contact; solimp: MuJoCo impedance; impratio: frictional-to-normal
    impedance ratio (global option; << 1 = soft, creeping tyres); timestep: physics step (s);
    iterations / ls_iterations: solver iterations; cone, integrator, solver, jacobian: MuJoCo
    options; obstacle_geoms: robot geoms tested against every wall/box; max_contact_points: MJX
    cap on the contacts that enter the solver (-1: no cap).
    """

    kv: float = 12.0
    forcerange: float = 6.0
    speed_ratio: float = 1.13 / 1.25
    damping: float = 0.0
    armature: float = 0.01
    friction: float = 1.0
    solref: tuple[float, float] = (0.03, 1.0)
    solreffriction: tuple[float, float] = (0.02, 1.0)
    solimp: tuple[float, float, float] = (0.9, 0.95, 0.001)
    impratio: float = 0.012
    timestep: float = 0.01
    iterations: int = 5
    ls_iterations: int = 8
    cone: str = "elliptic"
    integrator: str = "implicitfast"
    solver: str = "Newton"
    jacobian: str = "auto"
    obstacle_geoms: tuple[str, ...] = ("bump_tail", "bump_mid", "bump_nose", "wheel_fl", "wheel_rl",
                                       "wheel_fr", "wheel_rr")
    max_contact_points: int = 8


NIMM_PHYSICS = NimmPhysics()


def _fmt(*v) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def _landmarks(static):
    return [(f"L{i}", x, y, dz + BODY_HEIGHT, LANDMARK_SITE_RADIUS)
            for i, ((x, y), dz) in enumerate(zip(static.lm_xy, static.lm_dz))]


def make_nimm_mjcf(static, phys: NimmPhysics = NIMM_PHYSICS) -> str:
    """The MJCF (XML string) of the NIMM at ``static.start`` in the arena of ``static``.

    static: an :class:`lmnav.params.Static` (uses obstacles, lm_xy, lm_dz, start, dt,
    control_interval). The physics timestep is ``phys.timestep`` (0.01 s).
    """
    x0, y0, head_deg = static.start
    h = math.radians(head_deg)
    quat = _fmt(math.cos(h / 2), 0.0, 0.0, math.sin(h / 2))
    rob = 'contype="0" conaffinity="0" group="%d"' % ROBOT_GROUP
    wheel_z = WHEEL_RADIUS - BODY_HEIGHT
    wheels, acts, pairs = [], [], []
    for name in WHEELS:
        sx = WHEEL_X if name[0] == "f" else -WHEEL_X
        sy = WHEEL_Y if name[1] == "l" else -WHEEL_Y
        wheels.append(
            f'<body name="wheel_{name}" pos="{_fmt(sx, sy, wheel_z)}">'
            f'<joint name="axle_{name}" type="hinge" axis="0 1 0" damping="{phys.damping:.9g}" '
            f'armature="{phys.armature:.9g}"/>'
            f'<geom name="wheel_{name}" type="sphere" size="{WHEEL_RADIUS:.9g}" mass="{WHEEL_MASS}" '
            f'{rob} rgba="0.1 0.1 0.1 1"/></body>')
        acts.append(f'<velocity name="motor_{name}" joint="axle_{name}" kv="{phys.kv:.9g}" '
                    f'gear="{1.0 / phys.speed_ratio:.9g}" forcelimited="true" '
                    f'forcerange="{_fmt(-phys.forcerange, phys.forcerange)}"/>')
    # the capsule's collision proxy: three spheres of its radius along its axis (MJX-JAX compiles
    # sphere-box collisions much faster than capsule-box); together they cover the capsule ends
    bumpers = [f'<geom name="bump_{n}" type="sphere" size="{BODY_RADIUS:.9g}" pos="{_fmt(px, 0, 0)}" mass="0" '
               f'{rob} rgba="0 0 0 0"/>'
               for n, px in (("tail", -BODY_HALF_LENGTH), ("mid", 0.0), ("nose", BODY_HALF_LENGTH))]
    sr = _fmt(*phys.solref)
    tyre = (f'condim="3" friction="{_fmt(phys.friction, phys.friction, 0.005, 0.0001, 0.0001)}" solref="{sr}" '
            f'solreffriction="{_fmt(*phys.solreffriction)}" solimp="{_fmt(*phys.solimp)}"')
    for name in WHEELS:
        pairs.append(f'<pair geom1="wheel_{name}" geom2="ground" {tyre}/>')
    for i in range(static.obstacles.count):
        for g in phys.obstacle_geoms:
            pairs.append(f'<pair geom1="{g}" geom2="obstacle{i}" condim="3" solref="{sr}"/>')
    arena = arena_worldbody_xml(static.obstacles, _landmarks(static), friction=_fmt(phys.friction, 0.005, 0.0001))
    return f"""<mujoco model="nimm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{phys.timestep:.9g}" iterations="{phys.iterations}" ls_iterations="{phys.ls_iterations}"
          cone="{phys.cone}" integrator="{phys.integrator}" solver="{phys.solver}" jacobian="{phys.jacobian}"
          impratio="{phys.impratio:.9g}"/>
  <custom>
    <numeric name="max_contact_points" data="{phys.max_contact_points}"/>
  </custom>
  <asset>
    <!-- mjx.ray indexes mat_rgba even for geoms without a material: keep one material -->
    <material name="default" rgba="1 1 1 1"/>
  </asset>
  <worldbody>
{arena}
    <body name="nimm" pos="{_fmt(x0, y0, BODY_HEIGHT)}" quat="{quat}">
      <freejoint name="root"/>
      <geom name="chassis" type="capsule" fromto="{_fmt(-BODY_HALF_LENGTH, 0, 0, BODY_HALF_LENGTH, 0, 0)}"
            size="{BODY_RADIUS:.9g}" mass="{BODY_MASS}" {rob} rgba="0.2 0.4 0.8 1"/>
      {''.join(bumpers)}
      {''.join(wheels)}
    </body>
  </worldbody>
  <contact>
    {''.join(pairs)}
  </contact>
  <actuator>
    {''.join(acts)}
  </actuator>
</mujoco>
"""


def _yaw(quat):
    """Yaw (rad, CCW about +z) of a (w, x, y, z) quaternion."""
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return jnp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class MJXNimmBody:
    """The NIMM as an :class:`lmnav.envs.base.Body` backed by MuJoCo MJX (JAX implementation).

    State: ``mujoco.mjx.Data``. ``step`` holds the wheel command for ``static.control_interval``
    physics steps of ``phys.timestep`` s (one control period ``static.dt``); ``params`` is not
    used (the kinematic speed / turn-rate constants do not apply to a physical robot).
    """

    def __init__(self, static, phys: NimmPhysics = NIMM_PHYSICS):
        sub = static.dt / phys.timestep
        if abs(sub - static.control_interval) > 1e-6:
            raise ValueError(f"static.dt = {static.dt} s is not control_interval ({static.control_interval}) "
                             f"x the physics timestep ({phys.timestep} s)")
        self.static = static
        self.phys = phys
        self.xml = make_nimm_mjcf(static, phys)
        self.mj_model = mujoco.MjModel.from_xml_string(self.xml)
        self.model = mjx.put_model(self.mj_model, impl="jax")
        mjd = mujoco.MjData(self.mj_model)
        mujoco.mj_forward(self.mj_model, mjd)
        self._data0 = mjx.put_data(self.mj_model, mjd, impl="jax")
        self.n_substeps = int(static.control_interval)
        self.body_id = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, "nimm")
        self._group = tuple(int(g == OBSTACLE_GROUP) for g in range(mujoco.mjNGROUP))
        self._ranges = jnp.asarray(static.rays.ranges, jnp.float32)
        reset = getattr(static, "reset_pose", static.start)
        self._reset0 = self._data0 if tuple(reset) == tuple(static.start) else self.place(
            reset[0], reset[1], math.radians(reset[2]))  # robot.reset (Exp. 4: (26, -15) after trial #0)

    # -- Body protocol ---------------------------------------------------------------------
    def init(self, key=None) -> mjx.Data:
        """The robot at ``static.start`` at rest (the start is not randomised: key unused)."""
        return self._data0

    def reset(self, state: mjx.Data) -> mjx.Data:
        """Teleport to the reset pose (robot.reset, else the start) with zero velocities (LPZ
        ``restoreFromFile`` / ``place``)."""
        return self._reset0

    def place(self, x, y, psi) -> mjx.Data:
        """The robot at rest at (x, y) m, heading psi (rad, CCW from +x), body centre 0.3 m high."""
        half = 0.5 * jnp.asarray(psi, jnp.float32)
        q = self._data0.qpos
        pose = jnp.stack([jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32), q[2],
                          jnp.cos(half), jnp.zeros_like(half), jnp.zeros_like(half), jnp.sin(half)])
        return self._data0.replace(qpos=q.at[:7].set(pose))

    def wheel_targets(self, u, go):
        """Target wheel speeds (rad/s) in actuator order (fl, rl, fr, rr)."""
        left = go * (0.5 + u) * MAX_WHEEL_SPEED
        right = go * (0.5 - u) * MAX_WHEEL_SPEED
        return jnp.stack([left, left, right, right]).astype(jnp.float32)

    def step(self, state: mjx.Data, u, go, params=None) -> mjx.Data:
        """One control period with steering u (u > 0 turns right) held; go = 0 stops the wheels."""
        d = state.replace(ctrl=self.wheel_targets(jnp.asarray(u, jnp.float32), jnp.asarray(go, jnp.float32)))
        if self.n_substeps == 1:
            return mjx.step(self.model, d)
        return jax.lax.fori_loop(0, self.n_substeps, lambda _, dd: mjx.step(self.model, dd), d)

    def pose(self, state: mjx.Data):
        """(x, y, psi): body-centre position (m) and heading (rad, CCW from +x)."""
        q = state.qpos
        return q[0], q[1], _yaw(q[3:7])

    def ray_lengths(self, state: mjx.Data):
        """Hit length (m) of each ray of ``static.rays`` against walls/boxes, clipped to its range.

        Rays are horizontal, at RAY_HEIGHT m, from the planar pose (body roll/pitch ignored).
        """
        rays = self.static.rays
        o2, d2 = geometry.ray_world(self.pose(state), rays.offsets, rays.angles)
        pnt = jnp.concatenate([o2, jnp.full_like(o2[:, :1], RAY_HEIGHT)], -1)
        vec = jnp.concatenate([d2, jnp.zeros_like(d2[:, :1])], -1)
        dist, _ = jax.vmap(lambda p, v: mjx.ray(self.model, state, p, v, geomgroup=self._group,
                                                bodyexclude=self.body_id))(pnt, vec)
        length = jnp.where(dist < 0.0, self._ranges, jnp.minimum(dist, self._ranges))
        if self.static.ray_inside == "exit":  # ODE's rule: where the ray leaves the obstacle
            inner = geometry.cast_rays(self.static.obstacles, o2, d2, self._ranges, "exit")
        else:
            inner = 0.0
        return jnp.where(self._inside_obstacle(o2[:, 0], o2[:, 1]), inner, length)

    def _inside_obstacle(self, px, py):
        """True where a point (m) lies inside a wall/box footprint (a sensor pressed into it:
        mjx.ray would report the far side; the 2-D caster and a real IR sensor read 0)."""
        if self.static.obstacles.count == 0:
            return jnp.zeros(px.shape, bool)
        c, h, cs, sn = self.static.obstacles.arrays(px.dtype)
        dx, dy = px[:, None] - c[None, :, 0], py[:, None] - c[None, :, 1]
        lx, ly = cs * dx + sn * dy, -sn * dx + cs * dy
        return jnp.any((jnp.abs(lx) <= h[:, 0]) & (jnp.abs(ly) <= h[:, 1]), axis=1)


def make_mjx_nimm_body(static, phys: NimmPhysics = NIMM_PHYSICS) -> MJXNimmBody:
    """The MJX NIMM body for ``static`` (an :class:`lmnav.params.Static` of a NIMM config)."""
    if static.kind != "nimm":
        raise ValueError(f"make_mjx_nimm_body needs a NIMM config, got robot kind {static.kind!r}")
    return MJXNimmBody(static, phys)
