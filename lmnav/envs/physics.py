"""Choose a physics backend by name: 'kinematic' (default, pure JAX) or 'mjx' (MuJoCo MJX)."""

from __future__ import annotations

from lmnav.config import ConfigError
from lmnav.params import Static

BACKENDS = ("kinematic", "mjx")


def make_body(static: Static, physics: str = "kinematic"):
    """A Body (see lmnav.envs.base) for the robot kind of ``static``."""
    if physics == "kinematic":
        from lmnav.loop import make_body as kin

        return kin(static)
    if physics != "mjx":
        raise ConfigError(f"--physics: unknown backend {physics!r} (have: {', '.join(BACKENDS)})")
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
