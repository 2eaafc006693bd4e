"""The physics-backend registry: backend name -> Body factory (see lmnav.envs.base).

``BACKENDS`` is the one list of names (the CLIs' ``--physics`` choices); ``DEFAULT`` is the
backend the learner loop builds itself when it is given no body. Adding a backend means adding
one factory here.
"""

from __future__ import annotations

from lmnav.config import ConfigError
from lmnav.envs.kinematic import KinematicBody
from lmnav.params import Static


def _kinematic(static: Static):
    return KinematicBody(static.obstacles, static.rays, static.start, static.dt, static.body_radius,
                         static.collision, static.contact_turn, static.speed_lag, reset_pose=static.reset_pose)


def _mjx(static: Static):
    try:
        if static.kind == "nimm":
            from lmnav.envs.mjx_nimm import make_mjx_nimm_body

            return make_mjx_nimm_body(static)
        from lmnav.envs.mjx_amos import make_mjx_amos_body

        if tuple(static.reset_pose) != tuple(static.start):
            raise ConfigError("robot.reset: the MJX AMOS body teleports to robot.start only; leave robot.reset null")

        return make_mjx_amos_body(static)
    except ImportError as e:  # mujoco / mujoco-mjx not installed
        raise ConfigError(f"--physics mjx: MuJoCo MJX is not available ({e}); pip install -e .[mjx]") from None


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
