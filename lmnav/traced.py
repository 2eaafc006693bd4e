"""Traced parameter groups: each unit declares its own, under its config section's key names.

A group is a ``flax.struct.dataclass`` of float32 scalars whose fields are named as the config
keys they come from (``exploration.zeta`` -> ``ExplorationParams.zeta``) and declared with
:func:`field`::

    @struct.dataclass
    class Params:                         # lmnav/learner/exploration.py
        section: ClassVar[str] = "exploration"
        zeta: jnp.ndarray = traced.field(alias="zeta")
        gain_min: jnp.ndarray = traced.field(none=-1.0)   # the config's None -> -1 (fixed gain)

A field of another section names its key (``traced.field(key="reward.radius")``, as
:class:`lmnav.envs.nav.EnvParams` does). :func:`build` reads a group from a Config, :func:`keys`
lists what it declares; :mod:`lmnav.params` composes the groups. Adding a traced parameter is a
config key plus one such field in its unit.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import jax.numpy as jnp
from flax import struct


def field(key: Optional[str] = None, *, none: Optional[float] = None, alias: Optional[str] = None):
    """A traced field. ``key``: its dotted config key (default: the group's section + the field
    name); ``none``: the value where the config has None; ``alias``: a short name for sweeps."""
    return struct.field(pytree_node=True, metadata=dict(key=key, none=none, alias=alias))


def keys(group) -> dict[str, str]:
    """{dotted config key: field name} of a group class."""
    out = {}
    for f in dataclasses.fields(group):
        k = f.metadata.get("key") or f"{group.section}.{f.name}"
        out[k] = f.name
    return out


def aliases(group) -> dict[str, str]:
    """{short name: dotted config key} of a group class."""
    return {f.metadata["alias"]: k for (k, _), f in zip(keys(group).items(), dataclasses.fields(group))
            if f.metadata.get("alias")}


def _lookup(cfg, key: str):
    v = cfg
    for part in key.split("."):
        v = getattr(v, part)
    return v


def build(group, cfg):
    """The group's values from a Config (float32 scalars; None -> the field's ``none``; a switch
    -> 1.0 / 0.0)."""
    vals = {}
    for f, (k, name) in zip(dataclasses.fields(group), keys(group).items()):
        v = _lookup(cfg, k)
        if v is None:
            v = f.metadata.get("none")
            if v is None:
                raise ValueError(f"{k}: None has no traced value (declare traced.field(none=...))")
        vals[name] = jnp.asarray(float(v), jnp.float32)
    return group(**vals)
