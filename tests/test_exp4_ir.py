"""docs/exp4_ir.py: its NumPy ray caster against lmnav's, and its contact reading of a step log."""

import csv

import jax.numpy as jnp
import numpy as np
from conftest import docs_script

from lmnav.envs import geometry


def _mod():
    return docs_script("exp4_ir")


def test_ray_hits_is_lmnavs_caster_for_both_rules():
    m = _mod()
    body = m.body_of([])
    box, rays = m.boxes(body), body.rays
    ranges = np.asarray(rays.ranges, np.float64)
    rng = np.random.default_rng(0)
    # poses all over the arena, some of them with the centre or a ray origin inside a box
    x, y, psi = rng.uniform(-60, 30, 300), rng.uniform(-30, 70, 300), rng.uniform(-np.pi, np.pi, 300)
    o, d = m.world_rays(x, y, psi, rays.offsets, rays.angles)
    for rule in ("zero", "exit"):
        got, inside = m.ray_hits(box, o, d, ranges, rule)
        want = np.stack([np.asarray(geometry.cast_rays(body.obstacles, jnp.asarray(o[i], jnp.float32),
                                                        jnp.asarray(d[i], jnp.float32),
                                                        jnp.asarray(ranges, jnp.float32), rule)) for i in range(len(x))])
        np.testing.assert_allclose(got, want, atol=2e-4, err_msg=rule)
    assert inside.any() and not inside.all()


def test_contacts_reads_stop_distance_incidence_and_punished_steps(tmp_path):
    """A synthetic log: trial 0 drives north at x = 26 into the south face of box b3 (y = 7.5) and
    stops 0.45 m from it; its low-pass passes 0.5 at step 60 and 0.8 at step 90 (the failure)."""
    m = _mod()
    cols = ["E", "stepnumber", "failure", "x", "y", "zx", "zy", *m.CPP_CHANNELS, "irl_lp", "irr_lp"]
    path = tmp_path / "irlog.txt"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for k in range(91):
            y = min(7.05, 7.05 - 1.1 * 0.04 * (50 - k))  # 1.1 m/s until step 50, then stopped
            lp = 0.008 * k if k < 60 else 0.5 + 0.01 * (k - 59)
            w.writerow([0, k + 1, int(k == 90), 26.0, y, 0.0, 1.0, 0, 0, 0.7, 0.7, 0.7, 0.7, lp, lp * 0.5])
        for k in range(5):  # trial 1: ended by a timeout (low-pass 0), not an IR failure: not listed
            w.writerow([4, k + 1, int(k == 4), 26.0, -15.0, 0.0, 1.0, 0, 0, 0, 0, 0, 0, 0.0, 0.0])
    out = tmp_path / "c.csv"
    assert m.main(["contacts", str(path), "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out)))
    assert len(rows) == 1
    r = rows[0]
    assert int(r["trial"]) == 0 and int(r["steps"]) == 91 and int(r["punished"]) == 31
    assert abs(float(r["dist_at_stop"]) - 0.45) < 1e-6 and abs(float(r["incidence_deg"])) < 1e-6
    assert int(r["obstacle"]) == 6  # the 4 walls, then b1, b2, b3
