"""The physics-backend registry: backend name -> Body factory (see lmnav.envs.base).

``BACKENDS`` is the one list of names (the CLIs' ``--physics`` choices); ``DEFAULT`` is the
backend the learner loop builds itself when it is given no body. Adding a backend means adding
one factory here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Optional

from lmnav.config import ConfigError
from lmnav.envs.kinematic import KinematicBody
from lmnav.params import Static


def _kinematic(static: Static):
    return KinematicBody(static.obstacles, static.rays, static.start, static.dt, static.body_radius,
                         static.collision, static.contact_turn, static.speed_lag, reset_pose=static.reset_pose,
                         turn_lag=static.turn_lag, contact_depth=static.contact_depth,
                         ray_inside=static.ray_inside)


@dataclass(frozen=True)
class MJXRobot:
    """One robot kind of the MJX backend: its default physics settings, its body factory
    ``make(static, settings=defaults) -> Body``, the camera distance (m) of its videos and, where
    the CLIs' ``--geometry KEY=VALUE`` applies, ``geometry(sets) -> settings`` (ValueError if bad)."""

    defaults: Any
    make: Callable
    camera_distance: float
    geometry: Optional[Callable] = None


def _mjx_nimm() -> MJXRobot:
    from lmnav.envs import mjx_nimm as m

    return MJXRobot(m.NIMM_PHYSICS, m.make_mjx_nimm_body, 6.0)


def _mjx_amos() -> MJXRobot:
    from lmnav.envs import mjx_amos as m

    def make(static: Static, geom=m.DEFAULT_GEOMETRY):
        if tuple(static.reset_pose) != tuple(static.start):
            raise ConfigError("robot.reset: the MJX AMOS body teleports to robot.start only; leave robot.reset null")
        return m.make_mjx_amos_body(static, geom)

    return MJXRobot(m.DEFAULT_GEOMETRY, make, 2.5, m.geometry_with)


# robot kind (robot.kind) -> its MJX robot; modules imported on first use (MuJoCo is an extra)
MJX_ROBOTS = {"nimm": _mjx_nimm, "amos": _mjx_amos}


def mjx_robot(kind: str) -> MJXRobot:
    """The MJX entry of robot kind ``kind`` (ConfigError when MuJoCo MJX is not installed)."""
    if kind not in MJX_ROBOTS:
        raise ConfigError(f"robot.kind: no MJX body for {kind!r} (have: {', '.join(MJX_ROBOTS)})")
    try:
        return MJX_ROBOTS[kind]()
    except ImportError as e:
        raise _no_mjx(e) from None


def _no_mjx(e: ImportError) -> ConfigError:  # mujoco / mujoco-mjx not installed
    return ConfigError(f"--physics mjx: MuJoCo MJX is not available ({e}); pip install -e .[mjx]")


def _mjx(static: Static):
    robot = mjx_robot(static.kind)
    try:
        return robot.make(static)
    except ImportError as e:
        raise _no_mjx(e) from None


_FACTORIES = {"kinematic": _kinematic, "mjx": _mjx}
BACKENDS = tuple(_FACTORIES)
DEFAULT = "kinematic"


def make_body(static: Static, physics: str = DEFAULT):
    """A Body (see lmnav.envs.base) of backend ``physics`` for the robot kind of ``static``."""
    if physics not in _FACTORIES:
        raise ConfigError(f"--physics: unknown backend {physics!r} (have: {', '.join(BACKENDS)})")
    return _FACTORIES[physics](static)


def body_unless_default(static: Static, physics: str = DEFAULT, body=None):
    """``body`` if given; None for the default backend (the loop then builds its own); else the
    backend's Body."""
    if body is not None or physics == DEFAULT:
        return body
    return make_body(static, physics)
