"""The 2-neuron SO(2)-type CPG of AMOS II and its tripod leg mapping (spec §4.2).

The CPG is stepped once per control step (0.1 s for AMOS, controlinterval 10 x 0.01 s):

    a1 = 1.5 o1 + 0.4 o2 + 0.01
    a2 = 1.5 o2 - 0.4 o1 + 0.01
    o1, o2 = tanh(a1), tanh(a2),          o starts at (0.001, 0.001)

It settles within ~20 steps on a limit cycle of period ~31.7 control steps (3.17 s, 0.32 Hz) and
amplitude ~0.93. In the linear approximation (o1, o2) rotates clockwise, so o1 leads o2 by a
quarter period: o1 ~ cos(w t), o2 ~ -sin(w t), do2/dt ~ -w o1.

:func:`leg_targets` turns o and the steering command u into 18 normalised motor commands (the
values the original controller sent to the LPZRobots servos, dimensionless, |.| <= 0.3), six legs
x (TC, CTr, FTi), in the *semantic* convention used by :mod:`lmnav.envs.mjx_amos`:

* TC  > 0 swings the foot forward (protraction), < 0 backward;
* CTr > 0 lifts the leg (elevation), < 0 presses the foot down;
* FTi is a fixed stance command (``fti``, default 0: the tibia stays in its zero posture).

Tripod gait: legs R0, L1, R2 get sign +1 and L0, R1, L2 get sign -1 on both TC and CTr:

    TC  = sign S 0.3 o2
    CTr = sign S (-0.3 o1)

For the +1 tripod the leg is lifted while o1 < 0, which is exactly when o2 (hence TC) increases,
i.e. the foot swings forward in the air and pushes backward on the ground; the -1 tripod does the
same half a period later. Steering scales the amplitude of one side: u > 0 gives the right side
S_R = 1 - u (turn RIGHT, clockwise), u < 0 gives the left side S_L = 1 + u, the other side keeps
S = 1; u is clipped to [-1, 1] so S stays in [0, 1].

Leg order everywhere: ``LEGS = (R0, R1, R2, L0, L1, L2)`` (0 = front, 1 = middle, 2 = hind), and
the flat target vector is ``[leg0 TC, leg0 CTr, leg0 FTi, leg1 TC, ...]`` (18 values).
"""

from __future__ import annotations

import jax.numpy as jnp

LEGS = ("R0", "R1", "R2", "L0", "L1", "L2")
JOINTS = ("TC", "CTr", "FTi")
# tripod sign per leg, in LEGS order: R0, L1, R2 -> +1; L0, R1, L2 -> -1
TRIPOD_SIGN = (1.0, -1.0, 1.0, -1.0, 1.0, -1.0)
RIGHT = (True, True, True, False, False, False)

W_SELF = 1.5  # self connection of each neuron
W_CROSS = 0.4  # o2 -> a1 (+0.4), o1 -> a2 (-0.4)
BIAS = 0.01
O_INIT = 0.001
TC_GAIN = 0.3  # TC command = +-S 0.3 o2
CTR_GAIN = 0.3  # CTr command = +-S (-0.3 o1)


def cpg_init(dtype=jnp.float32) -> jnp.ndarray:
    """CPG state o = (o1, o2) = (0.001, 0.001), shape (2,)."""
    return jnp.full((2,), O_INIT, dtype)


def cpg_step(o: jnp.ndarray) -> jnp.ndarray:
    """One CPG update (one control step of 0.1 s); o has shape (..., 2)."""
    o1, o2 = o[..., 0], o[..., 1]
    a1 = W_SELF * o1 + W_CROSS * o2 + BIAS
    a2 = W_SELF * o2 - W_CROSS * o1 + BIAS
    return jnp.stack([jnp.tanh(a1), jnp.tanh(a2)], -1)


def side_scales(u) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(S_R, S_L) amplitude scales for steering u (clipped to [-1, 1]; u > 0 turns right)."""
    u = jnp.clip(jnp.asarray(u, jnp.float32), -1.0, 1.0)
    s_r = jnp.where(u > 0, 1.0 - u, 1.0)
    s_l = jnp.where(u < 0, 1.0 + u, 1.0)
    return s_r, s_l


def leg_targets(o: jnp.ndarray, u, fti: float = 0.0) -> jnp.ndarray:
    """18 normalised motor commands (6 legs x TC, CTr, FTi in LEGS order) for CPG output o, steering u.

    o: (2,) CPG output; u: scalar steering in [-1, 1] (clipped), u > 0 turns right; fti: the
    constant FTi command. Returns shape (18,), dimensionless commands (see module docstring for
    the sign convention; the body maps them to joint angles through its servo ranges).
    """
    o = jnp.asarray(o)
    s_r, s_l = side_scales(u)
    sign = jnp.asarray(TRIPOD_SIGN, o.dtype)
    scale = jnp.where(jnp.asarray(RIGHT), s_r, s_l).astype(o.dtype)
    tc = sign * scale * TC_GAIN * o[..., 1]
    ctr = sign * scale * (-CTR_GAIN * o[..., 0])
    ft = jnp.full_like(tc, fti)
    return jnp.stack([tc, ctr, ft], -1).reshape(-1)
