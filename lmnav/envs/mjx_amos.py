"""AMOS II-like hexapod in MuJoCo MJX, driven by the 2-neuron SO(2) CPG (spec §4.2).

Robot (body frame x forward, y left, z up; SI units):

* trunk: 0.43 m long (a capsule of radius ``trunk_radius`` from x = -0.215 to +0.215 m, plus two
  visual boxes for the front and rear segments), mass ``trunk_mass`` kg;
* six legs R0, R1, R2, L0, L1, L2 (0 front, 1 middle, 2 hind) with hips at x = +hip_x, 0, -hip_x
  and y = -+hip_y; each leg has three hinges TC (protraction, about the body z axis), CTr
  (elevation, about the body x axis) and FTi (about the body x axis), capsule coxa / femur /
  tibia segments and a rubber sphere foot;
* position servos (kp, kv) with reflected-rotor armature. The CPG output
  (:func:`lmnav.envs.cpg.leg_targets`, dimensionless commands |.| <= 0.3) is mapped to joint angles
  as in an LPZRobots servo, angle = command x range: ``tc_range``, ``ctr_range``, ``fti_range``
  rad per unit command (the calibration knobs for speed).

Physics: dt = 0.01 s, ``control_interval`` (10) substeps per control step of 0.1 s, implicitfast
integrator, Newton solver with 5 iterations / 8 line-search iterations, pyramidal cones.
Contacts are explicit ``<pair>`` s only: each foot vs the ground and, for walls and boxes, the
trunk capsule and the feet of the front legs vs every obstacle (all robot geoms have
contype = conaffinity = 0, so nothing else is ever tested). No cylinders.

Sensors: two horizontal ultrasonic rays (``static.rays``: origins (+0.215, -+0.0175) m, +-14 deg,
range 0.4 m) cast with :func:`mujoco.mjx.ray` against geom group 1 (walls/boxes) only, from the
trunk's planar pose at trunk height.

Body protocol (:mod:`lmnav.envs.base`): ``state = AmosState(data: mjx.Data, cpg: (2,))``, all
methods are pure and jit/vmap compatible. ``reset`` teleports the robot back to its start
posture (all joint angles, velocities and warm-starts back to the initial values) but keeps the
CPG state running: the CPG belongs to the controller, which the original does not re-create on
``place()``, and keeping it avoids a 2 s amplitude warm-up after every failure.

Calibration (``python -m experiments.calibrate_amos``; 40 s walks on flat ground, first 10 s
dropped) with the defaults below: speed 0.043 m/s at u = 0 (target 0.041), yaw rate -0.141 u
(|u| = 0.2) and -0.125 u (|u| = 0.4) rad/s, least-squares -0.128 u (target -0.14 u), speed drop
v = v0 (1 - 0.37 |u|) (target 0.29-0.3), yaw drift at u = 0 below 0.001 rad/s. Larger
``ctr_range`` lowers the speed drop towards 0.3 but, through the CPG's mean offset
(mean o1 = +0.03) acting on the tripod with two right legs, adds a yaw drift at u = 0
(-0.009 rad/s at ctr_range 1.6).

Cost on CPU (2 cores, Exp. 3 arena, 38 contact slots): ~3 ms per control step (10 substeps)
for 1 lane, ~2.5 ms per lane-step at 4-16 lanes.

Cost levers (``AmosGeometry`` fields, all off by default; ``python -m experiments.amos_cost``,
docs/mjx_amos_cost.md, docs/fidelity.md): ``walls="plane"`` (perimeter walls as half-space
planes: the same surface from inside the arena), ``max_contact_points`` (the K nearest contacts
enter the solver), ``iterations`` / ``ls_iterations`` / ``substeps`` (physics changes: B =
planes + K16 + ls 4 + it 2 lowers the yaw rate per unit u by 10 %).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from lmnav.envs import cpg as cpgmod
from lmnav.envs import geometry
from lmnav.envs.mjcf_arena import OBSTACLE_GROUP, arena_worldbody_xml


@dataclass(frozen=True)
class AmosGeometry:
    """Geometry, mass, servo and contact constants of the hexapod (m, kg, rad, N m/rad, s)."""

    trunk_length: float = 0.43
    trunk_radius: float = 0.035
    trunk_width: float = 0.12  # visual boxes only
    trunk_mass: float = 2.6
    hip_x: float = 0.15  # front / hind hips at +-hip_x
    hip_y: float = 0.06  # lateral hip offset
    coxa: float = 0.04  # TC -> CTr, lateral
    femur: float = 0.05  # CTr -> FTi, lateral
    tibia: float = 0.11  # FTi -> foot centre, downward
    femur_rise: float = 0.0  # femur elevation in the zero posture (rad)
    tibia_splay: float = 0.0  # tibia tilt outward in the zero posture (rad)
    seg_radius: float = 0.012
    foot_radius: float = 0.02
    coxa_mass: float = 0.05
    femur_mass: float = 0.1
    tibia_mass: float = 0.1
    foot_mass: float = 0.02
    tc_tilt: float = 0.0  # TC axis tilted about the body x axis (rad, top outward > 0)
    tc_range: float = 1.6  # rad per unit TC command (calibrated: speed)
    ctr_range: float = 1.2  # rad per unit CTr command (calibrated: speed drop vs u=0 yaw drift)
    fti_range: float = 1.0  # rad per unit FTi command
    fti_command: float = 0.0  # the constant FTi command (stance)
    kp: float = 30.0  # N m / rad
    kv: float = 1.0  # N m s / rad
    armature: float = 0.02  # kg m^2
    damping: float = 0.1  # N m s / rad (joint)
    force_limit: float = 6.0  # N m
    foot_friction: float = 1.0  # sliding friction of the rubber feet (pair value)
    foot_torsion: float = 0.01
    feet_vs_obstacles: str = "front"  # "front": feet of R0/L0 only; "all": all six feet
    physics_dt: float = 0.01  # at the config's control_interval substeps (0.1 s control step)
    iterations: int = 5
    ls_iterations: int = 8
    solver: str = "Newton"
    cone: str = "pyramidal"
    # cost levers (docs/mjx_amos_cost.md, docs/fidelity.md "MJX AMOS II cost levers"):
    walls: str = "box"  # "plane": the four perimeter walls as half-space planes at their inner faces
    max_contact_points: int = -1  # MJX cap on the contacts entering the solver (nearest first); -1: none
    substeps: int = 0  # physics steps per control step; 0: the config's control_interval

    def n_substeps(self, control_interval: int) -> int:
        return int(self.substeps) or int(control_interval)

    def timestep(self, control_interval: int) -> float:
        """Physics step (s): the control step (control_interval x physics_dt) over the substeps."""
        return control_interval * self.physics_dt / self.n_substeps(control_interval)


DEFAULT_GEOMETRY = AmosGeometry()


def geometry_with(sets=(), base: AmosGeometry = DEFAULT_GEOMETRY) -> AmosGeometry:
    """``base`` with ``KEY=VALUE`` overrides (for the calibration / cost CLIs), each value parsed
    as the field's type; ValueError names a bad key or value."""
    kw = {}
    fields = {f.name: f for f in dataclasses.fields(AmosGeometry)}
    for item in sets:
        key, sep, val = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"--geometry {item!r}: expected KEY=VALUE with KEY one of AmosGeometry's fields")
        typ = type(getattr(base, key))
        try:
            kw[key] = typ(val) if typ is not bool else val.lower() in ("1", "true", "yes")
        except ValueError:
            raise ValueError(f"--geometry {key}: {val!r} is not a {typ.__name__}") from None
    return dataclasses.replace(base, **kw)


def _f(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.atleast_1d(v))


def _leg_xml(name: str, right: bool, hip, g: AmosGeometry) -> str:
    """One leg: coxa (TC), femur (CTr), tibia (FTi) bodies and a sphere foot."""
    s = -1.0 if right else 1.0  # lateral direction of the leg
    # semantic joint axes: TC > 0 swings the foot forward, CTr/FTi > 0 lift the foot
    # TC: about +z for right legs, -z for left legs, its top tilted outward by tc_tilt
    tc_axis = np.array([0.0, -math.sin(g.tc_tilt), (1.0 if right else -1.0) * math.cos(g.tc_tilt)])
    lift_axis = np.array([-1.0 if right else 1.0, 0.0, 0.0])
    fe = np.array([0.0, s * g.femur * math.cos(g.femur_rise), g.femur * math.sin(g.femur_rise)])
    ti = np.array([0.0, s * g.tibia * math.sin(g.tibia_splay), -g.tibia * math.cos(g.tibia_splay)])
    r = g.seg_radius
    nc = 'contype="0" conaffinity="0"'
    return f"""
    <body name="{name}_coxa" pos="{_f(hip)}">
      <joint name="{name}_TC" axis="{_f(tc_axis)}"/>
      <geom name="{name}_coxa" type="capsule" fromto="0 0 0 0 {s * g.coxa:.6g} 0" size="{r}" mass="{g.coxa_mass}" {nc} rgba="0.2 0.2 0.2 1"/>
      <body name="{name}_femur" pos="0 {s * g.coxa:.6g} 0">
        <joint name="{name}_CTr" axis="{_f(lift_axis)}"/>
        <geom name="{name}_femur" type="capsule" fromto="0 0 0 {_f(fe)}" size="{r}" mass="{g.femur_mass}" {nc} rgba="0.9 0.5 0.1 1"/>
        <body name="{name}_tibia" pos="{_f(fe)}">
          <joint name="{name}_FTi" axis="{_f(lift_axis)}"/>
          <geom name="{name}_tibia" type="capsule" fromto="0 0 0 {_f(ti)}" size="{r}" mass="{g.tibia_mass}" {nc} rgba="0.2 0.2 0.2 1"/>
          <geom name="{name}_foot" type="sphere" pos="{_f(ti)}" size="{g.foot_radius}" mass="{g.foot_mass}" {nc} rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
    </body>"""


def amos_robot_xml(g: AmosGeometry = DEFAULT_GEOMETRY, pos=(0.0, 0.0, 0.2), heading: float = 0.0) -> str:
    """The ``<body name="trunk">`` element (free joint) at ``pos`` (m), yaw ``heading`` (rad, CCW)."""
    q = (math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2))
    half = g.trunk_length / 2 - g.trunk_radius
    legs = []
    for name in cpgmod.LEGS:
        right = name[0] == "R"
        row = int(name[1])
        hip = (g.hip_x * (1 - row), (-1.0 if right else 1.0) * g.hip_y, 0.0)
        legs.append(_leg_xml(name, right, hip, g))
    nc = 'contype="0" conaffinity="0"'
    bx, by, bz = g.trunk_length / 4, g.trunk_width / 2, g.trunk_radius * 0.8
    return f"""
  <body name="trunk" pos="{_f(pos)}" quat="{_f(q)}">
    <freejoint name="root"/>
    <geom name="trunk" type="capsule" fromto="{-half:.6g} 0 0 {half:.6g} 0 0" size="{g.trunk_radius}" mass="{g.trunk_mass}" {nc} rgba="0.3 0.5 0.8 1"/>
    <geom name="trunk_front" type="box" pos="{bx:.6g} 0 0" size="{bx * 0.95:.6g} {by:.6g} {bz:.6g}" mass="0" group="2" {nc} rgba="0.3 0.5 0.8 1"/>
    <geom name="trunk_rear" type="box" pos="{-bx:.6g} 0 0" size="{bx * 0.95:.6g} {by:.6g} {bz:.6g}" mass="0" group="2" {nc} rgba="0.3 0.5 0.8 1"/>
    <site name="us_right" pos="{g.trunk_length / 2:.6g} -0.0175 0" size="0.005"/>
    <site name="us_left" pos="{g.trunk_length / 2:.6g} 0.0175 0" size="0.005"/>
    {''.join(legs)}
  </body>"""


def _actuator_xml(g: AmosGeometry) -> str:
    out = []
    for name in cpgmod.LEGS:
        for j in cpgmod.JOINTS:
            out.append(f'<position name="{name}_{j}" joint="{name}_{j}" kp="{g.kp}" kv="{g.kv}" '
                       f'forcelimited="true" forcerange="{-g.force_limit} {g.force_limit}"/>')
    return "\n    ".join(out)


def _contact_xml(g: AmosGeometry, n_obstacles: int) -> str:
    fr = f"{g.foot_friction} {g.foot_friction} {g.foot_torsion} 0.0001 0.0001"
    out = [f'<pair geom1="{leg}_foot" geom2="ground" condim="3" friction="{fr}"/>' for leg in cpgmod.LEGS]
    for i in range(n_obstacles):
        out.append(f'<pair geom1="trunk" geom2="obstacle{i}" condim="3"/>')
        if g.feet_vs_obstacles != "none":
            for leg in (("R0", "L0") if g.feet_vs_obstacles == "front" else cpgmod.LEGS):
                out.append(f'<pair geom1="{leg}_foot" geom2="obstacle{i}" condim="3"/>')
    return "\n    ".join(out)


def robot_mjcf(worldbody: str, n_obstacles: int, g: AmosGeometry, pos, heading: float,
               timestep: float | None = None) -> str:
    """A complete MJCF document: options, the given world-body children and the robot
    (physics step ``timestep`` s, default ``g.physics_dt``)."""
    custom = ("" if g.max_contact_points < 0 else
              f'\n  <custom>\n    <numeric name="max_contact_points" data="{int(g.max_contact_points)}"/>\n  </custom>')
    return f"""<mujoco model="amos2">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{g.physics_dt if timestep is None else timestep:.9g}" iterations="{g.iterations}" ls_iterations="{g.ls_iterations}"
          integrator="implicitfast" solver="{g.solver}" cone="{g.cone}">
    <flag eulerdamp="disable"/>
  </option>{custom}
  <default>
    <joint armature="{g.armature}" damping="{g.damping}"/>
  </default>
  <asset>
    <!-- mjx.ray indexes mat_rgba even for geoms without a material: it needs nmat >= 1 -->
    <material name="robot" rgba="0.3 0.5 0.8 1"/>
  </asset>
  <worldbody>
    <light pos="3.5 -3 6" dir="0 0 -1" directional="true"/>
    {worldbody}
    {amos_robot_xml(g, pos, heading)}
  </worldbody>
  <contact>
    {_contact_xml(g, n_obstacles)}
  </contact>
  <actuator>
    {_actuator_xml(g)}
  </actuator>
</mujoco>
"""


def _landmarks(static):
    lms = []
    for i, ((x, y), z) in enumerate(zip(static.lm_xy, static.lm_dz)):
        lms.append((str(i), x, y, z, 0.1))
    return lms


def make_amos_mjcf(static, geom: AmosGeometry = DEFAULT_GEOMETRY, start_z: float = 0.2) -> str:
    """MJCF of the arena of ``static`` (walls, boxes, landmark sites) with the hexapod at
    ``static.start`` (x, y in m, heading in deg CCW from +x), trunk centre at ``start_z`` m."""
    x, y, h = static.start
    world = arena_worldbody_xml(static.obstacles, _landmarks(static), plane_walls=geom.walls == "plane")
    return robot_mjcf(world, static.obstacles.count, geom, (x, y, start_z), math.radians(h),
                      geom.timestep(static.control_interval))


ASSET_PATH = Path(__file__).resolve().parent / "assets" / "amos2.xml"


def standalone_mjcf(geom: AmosGeometry = DEFAULT_GEOMETRY) -> str:
    """The hexapod alone on a ground plane, standing at the origin heading +x (for viewing:
    ``python -m mujoco.viewer --mjcf lmnav/envs/assets/amos2.xml``)."""
    world = arena_worldbody_xml(geometry.Obstacles((), (), (), ()))
    m = mujoco.MjModel.from_xml_string(robot_mjcf(world, 0, geom, (0.0, 0.0, 0.2), 0.0))
    z0 = _standing_height(m, geom)
    head = ("<!-- AMOS II-like hexapod on a plane. Generated by lmnav.envs.mjx_amos.write_asset() from "
            "AmosGeometry defaults; do not edit by hand (tests check it is in sync). -->\n")
    return head + robot_mjcf(world, 0, geom, (0.0, 0.0, round(z0, 4)), 0.0)


def write_asset(path: Path = ASSET_PATH) -> Path:
    """(Re)write the shipped standalone asset ``lmnav/envs/assets/amos2.xml``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(standalone_mjcf())
    return path


@struct.dataclass
class AmosState:
    """Pytree state of :class:`MJXAmosBody`: the MJX data and the CPG output o = (o1, o2)."""

    data: mjx.Data
    cpg: jnp.ndarray


def _standing_height(m: mujoco.MjModel, g: AmosGeometry) -> float:
    """Trunk height (m) at which the lowest foot just touches the ground in the zero posture."""
    d = mujoco.MjData(m)
    d.qpos[2] = 1.0
    mujoco.mj_forward(m, d)
    zs = [d.geom_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot")][2] for leg in cpgmod.LEGS]
    return 1.0 - (min(zs) - g.foot_radius) + 0.002


class MJXAmosBody:
    """The hexapod as a :class:`lmnav.envs.base.Body` (see the module docstring).

    step(state, u, go, params): one control step of ``control_interval`` x ``physics_dt`` s
    (0.1 s). The CPG is stepped once, the 18 position targets are set from
    ``leg_targets(o, u)`` (u clipped to +-1; u > 0 turns right) and held for the substeps. With
    go = 0 the CPG keeps running but all targets are the zero posture (the robot stands still).
    ``params`` is not used (the physics is fixed by the model).
    """

    def __init__(self, static, geom: AmosGeometry = DEFAULT_GEOMETRY):
        self.static = static
        self.geom = geom
        if geom.walls not in ("box", "plane") or geom.feet_vs_obstacles not in ("front", "all", "none"):
            raise ValueError(f"AmosGeometry: walls {geom.walls!r} / feet_vs_obstacles {geom.feet_vs_obstacles!r}")
        self.control_interval = geom.n_substeps(static.control_interval)  # physics steps per control step
        self.rays = static.rays
        xml = make_amos_mjcf(static, geom)
        m0 = mujoco.MjModel.from_xml_string(xml)
        z0 = _standing_height(m0, geom)
        self.xml = make_amos_mjcf(static, geom, start_z=z0)
        self.mj_model = mujoco.MjModel.from_xml_string(self.xml)
        mj_data = mujoco.MjData(self.mj_model)
        ctrl0 = self._ctrl(cpgmod.leg_targets(cpgmod.cpg_init(), 0.0, geom.fti_command), 1.0)
        mj_data.ctrl[:] = np.asarray(ctrl0)
        mujoco.mj_forward(self.mj_model, mj_data)
        self.model = mjx.put_model(self.mj_model)
        self._data0 = mjx.put_data(self.mj_model, mj_data)
        self.trunk_id = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
        self._geomgroup = tuple(int(i == OBSTACLE_GROUP) for i in range(6))

    # -- helpers ---------------------------------------------------------------------------------
    def _ctrl(self, cmd, go):
        """Joint-angle targets (rad) from the 18 normalised commands; go = 0: zero posture."""
        g = self.geom
        rng = jnp.tile(jnp.asarray([g.tc_range, g.ctr_range, g.fti_range], jnp.float32), 6)
        fti0 = jnp.tile(jnp.asarray([0.0, 0.0, g.fti_command * g.fti_range], jnp.float32), 6)
        go = jnp.asarray(go, jnp.float32)
        return go * rng * cmd + (1.0 - go) * fti0

    # -- Body protocol ---------------------------------------------------------------------------
    def init(self, key=None) -> AmosState:
        return AmosState(data=self._data0, cpg=cpgmod.cpg_init())

    def reset(self, state: AmosState) -> AmosState:
        d0 = self._data0
        d = d0.replace(time=state.data.time)
        return AmosState(data=d, cpg=state.cpg)

    def step(self, state: AmosState, u, go, params=None) -> AmosState:
        o = cpgmod.cpg_step(state.cpg)
        cmd = cpgmod.leg_targets(o, u, self.geom.fti_command)
        d = state.data.replace(ctrl=self._ctrl(cmd, go).astype(state.data.ctrl.dtype))
        m = self.model
        d = jax.lax.fori_loop(0, self.control_interval, lambda _, dd: mjx.step(m, dd), d)
        return AmosState(data=d, cpg=o)

    def pose(self, state: AmosState):
        q = state.data.qpos
        w, x, y, z = q[3], q[4], q[5], q[6]
        psi = jnp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return q[0], q[1], psi

    def ray_lengths(self, state: AmosState):
        """Hit length (m) of each ultrasonic ray against walls/boxes, clipped to its range."""
        pose = self.pose(state)
        o2, d2 = geometry.ray_world(pose, self.rays.offsets, self.rays.angles)
        z = state.data.qpos[2]
        o3 = jnp.concatenate([o2, jnp.broadcast_to(z, o2[:, :1].shape)], -1)
        d3 = jnp.concatenate([d2, jnp.zeros_like(d2[:, :1])], -1)
        m, d = self.model, state.data
        dist, _ = jax.vmap(lambda p, v: mjx.ray(m, d, p, v, geomgroup=self._geomgroup))(o3, d3)
        rng = jnp.asarray(self.rays.ranges, dist.dtype)
        return jnp.clip(jnp.where(dist < 0, rng, dist), 0.0, rng)


def make_mjx_amos_body(static, geom: AmosGeometry = DEFAULT_GEOMETRY) -> MJXAmosBody:
    """Factory: the MJX hexapod in the arena of ``static`` (start pose, obstacles, control_interval)."""
    return MJXAmosBody(static, geom)
