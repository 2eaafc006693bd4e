"""experiments.latency: the control-step copy count read from optimised HLO, and the CLI on the CPU."""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp

from experiments.latency import step_body_copies

HLO = """HloModule m

%scatter_body (p.0: (s32[], f32[2])) -> (s32[], f32[2]) {
  %p.0 = (s32[], f32[2]) parameter(0)
  %v = f32[2] get-tuple-element(%p.0), index=1
  %cv = f32[2] copy(%v)
  ROOT %r = (s32[], f32[2]) tuple(%i, %cv)
}

%inner_body (p.1: (f32[2], f32[2])) -> (f32[2], f32[2]) {
  %p.1 = (f32[2], f32[2]) parameter(0)
  %a = f32[2] get-tuple-element(%p.1), index=0
  %b = f32[2] get-tuple-element(%p.1), index=1
  %c1 = f32[2] copy(%a)
  %c2 = f32[2]{0} copy(%b), control-predecessors={%c1}
  %s = (s32[], f32[2]) while(%q), condition=%sc, body=%scatter_body
  ROOT %t = (f32[2], f32[2]) tuple(%c2, %c1)
}

%branch (p.2: (f32[2], f32[2])) -> (f32[2], f32[2]) {
  %p.2 = (f32[2], f32[2]) parameter(0)
  %w2 = (f32[2], f32[2]) while(%p.2), condition=%ic, body=%inner_body
}

%outer_body (p.3: (f32[2], f32[2])) -> (f32[2], f32[2]) {
  %p.3 = (f32[2], f32[2]) parameter(0)
  %c3 = f32[2] copy(%x)
  %k = (f32[2], f32[2]) conditional(%pr, %p.3, %p.3), branch_computations={%branch, %branch}
}

ENTRY %main (x: f32[2]) -> (f32[2], f32[2]) {
  %c4 = f32[2] copy(%x)
  ROOT %w0 = (f32[2], f32[2]) while(%t0), condition=%oc, body=%outer_body
}
"""


def test_copies_are_counted_in_the_inner_body_only():
    # the inner body's two copies; not the outer body's, the entry's, or a loop below the step
    assert step_body_copies(HLO) == 2
    assert step_body_copies("HloModule m\n") == 0


def _nested(swap):
    def inner(c):
        a, b, i = c
        return (b + 1.0, a, i + 1) if swap else (a + 1.0, b * 2.0, i + 1)

    def outer(c):
        a, b, _ = jax.lax.while_loop(lambda c: c[2] < 5, inner, (c[0], c[1], 0))
        return a, b, c[2] + 1

    return jax.jit(lambda a, b: jax.lax.while_loop(lambda c: c[2] < 3, outer, (a, b, 0)))


def test_a_swapped_carry_costs_copies_in_compiled_hlo():
    x = jnp.arange(4.0)
    assert step_body_copies(_nested(False).lower(x, x).compile().as_text()) == 0
    assert step_body_copies(_nested(True).lower(x, x).compile().as_text()) >= 1


def test_cli_block_variant_and_its_profile(tmp_path):
    out = tmp_path / "lat.json"
    r = subprocess.run([sys.executable, "-m", "experiments.latency", "exp1", "--lanes", "2", "--steps", "10",
                        "--rounds", "1", "--variants", "default,block", "--unroll", "1", "--profile", "block:1",
                        "--profile-steps", "5", "--json", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.loads(out.read_text())
    pairs = {p["variant"]: p for p in d["pairs"]}
    assert set(pairs) == {"default", "block"}
    # the scatter-free window update is exact: the same state as the default step
    assert pairs["block"]["same_state"] and pairs["default"]["repeatable"]
    # XLA:CPU expands the window's scatter-add into a loop: the scatter-free step has fewer loops
    assert pairs["block"]["whiles"] < pairs["default"]["whiles"]
    assert all(isinstance(p["body_copies"], int) and p["body_copies"] > 0 for p in pairs.values())
    assert [p["variant"] for p in d["profiles"]] == ["block"]
