"""Exp. 4 (docs/exp4.md, cause item 3): how far the MJX NIMM's body tilts while it drives straight and
turns at u = +-0.2 (the ICO's bang-bang command) and 0.05. The authors' relative-position sensor
reads the landmark in the body's local 3D frame (sim/fourwheeledrpos.cpp: local_coordinates true),
and the landmarks sit about 3.2 m above the body, so a tilt of a degree would move the sensed
horizontal position by 5.6 cm; lmnav's sensor uses the planar pose. Run from the repository root:
``python docs/exp4_tilt.py`` (mujoco and mujoco-mjx needed; ~20 s)."""
import numpy as np, jax, jax.numpy as jnp
from lmnav.config import load_config
from lmnav.params import static_from_config
from lmnav.envs.physics import make_body
st = static_from_config(load_config("exp4"))
body = make_body(st, "mjx")
d = body.init()
def rp(q):
    w, x, y, z = q
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    return np.degrees(roll), np.degrees(pitch)
step = jax.jit(lambda d, u: body.step(d, u, jnp.float32(1.0)))
us = [0.0] * 100 + [0.2] * 100 + [0.0] * 50 + [-0.2] * 100 + [0.05] * 100
out = []
for i, u in enumerate(us):
    d = step(d, jnp.float32(u))
    q = np.asarray(d.qpos[3:7]); out.append((u,) + rp(q))
out = np.array(out)
for lo, hi, lab in ((50, 100, "straight"), (150, 200, "u=+0.2 steady"), (100, 115, "u=+0.2 onset"), (300, 350, "u=-0.2 steady"), (400, 450, "u=+0.05 steady")):
    print(f"{lab:>16}: roll {out[lo:hi,1].mean():+.3f} deg (min {out[lo:hi,1].min():+.3f}, max {out[lo:hi,1].max():+.3f}), pitch {out[lo:hi,2].mean():+.3f} deg")
