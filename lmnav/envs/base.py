"""The physics-backend interface the learner sees.

A backend ("body") moves one robot in one arena. The learner never looks inside its state; it
calls

    init(key) -> state                      the robot at its start pose
    reset(state) -> state                   teleport to the start pose, velocities zero
    step(state, u, go, params) -> state     one control period with steering u held;
                                            go = 0 stops the motors (final goal reached)
    pose(state) -> (x, y, psi)              body-centre planar pose, psi CCW from +x
    ray_lengths(state) -> (n_rays,)         hit length of each ray of the robot's RayLayout

Backends: :class:`lmnav.envs.kinematic.KinematicBody` (default, pure JAX) and the MuJoCo MJX
bodies (``lmnav.envs.mjx_nimm`` / ``lmnav.envs.mjx_amos``) where installed.
"""

from __future__ import annotations

from typing import Any, Protocol


class Body(Protocol):
    def init(self, key) -> Any: ...

    def reset(self, state) -> Any: ...

    def step(self, state, u, go, params) -> Any: ...

    def pose(self, state): ...

    def ray_lengths(self, state): ...
