"""The batched executor's plant: one MJX control step per trial, each trial stepping its own edited model.

A disturbance's model edit (disturbances.registry) changes fields of the MuJoCo model; the trials of a batch step
the mjx.Model leaves those edits change as per-trial arrays (vmapped), every other leaf shared. An edit may also
change the model's structure (a joint friction loss adds constraint rows): trials of one structure (`structure`)
share a base model of that structure, and the executor runs each structure as its own batch.
"""

from __future__ import annotations

import functools

import jax
import numpy as np

from dynaflow_drake.disturbances import registry
from dynaflow_drake.physics.mjx_import import mjx
from dynaflow_drake.physics.mjx_rollout import get_physics
from dynaflow_drake.physics.model import load_model
from dynaflow_drake.robot.config import Go1Config

_BASES: dict = {}  # (cfg, structure) -> the mjx.Model trials of that structure share


def _leaf_value(m, path: str) -> np.ndarray:
    for name in path.strip(".").split("."):
        m = getattr(m, name)
    return np.asarray(m)


def structure(realized) -> tuple:
    """The model structure a trial's edits make: (kind, its structure) for each edit that changes it; () for none."""
    return tuple((k.NAME, k.structure(d)) for k, d in realized.model_edits
                 if hasattr(k, "structure") and k.structure(d) is not None)


@functools.lru_cache(maxsize=4)
def _probed_leaves(cfg: Go1Config) -> tuple[str, ...]:
    """Key paths of the mjx.Model leaves that the disturbances' model edits change, found by making every change once
    (registry.probe_edits); each leaf must equal the edited MuJoCo model's field of that name."""
    edited = registry.edit_model(load_model(cfg), registry.probe_edits())
    base = jax.tree_util.tree_flatten_with_path(get_physics(cfg).model)[0]
    put = jax.tree_util.tree_leaves(mjx.put_model(edited, impl="jax"))
    out = []
    for (path, a), b in zip(base, put):
        if not np.array_equal(np.asarray(a), np.asarray(b)):
            name = jax.tree_util.keystr(path)
            if not np.array_equal(np.asarray(b), _leaf_value(edited, name).astype(np.asarray(b).dtype)):
                raise RuntimeError(f"mjx.Model leaf {name} is not the MuJoCo model's field of that name")
            out.append(name)
    return tuple(out)


def base_model(cfg: Go1Config, key: tuple, example=None):
    """The mjx.Model of structure `key` (the unedited model for ()), built from `example`'s edited model the first time."""
    if not key:
        return get_physics(cfg).model
    if (cfg, key) not in _BASES:
        with jax.ensure_compile_time_eval():
            _BASES[(cfg, key)] = mjx.put_model(example.edit(load_model(cfg)), impl="jax")
    return _BASES[(cfg, key)]


def varying_leaves(cfg: Go1Config, key: tuple) -> tuple[tuple[int, str], ...]:
    """(leaf index, key path) in the base model of structure `key` of the leaves that vary per trial: the probed ones,
    and for a structure its kinds' STRUCTURE_FIELDS."""
    names = set(_probed_leaves(cfg)) | {f".{f}" for name, _ in key for f in registry.BY_NAME[name].STRUCTURE_FIELDS}
    paths = jax.tree_util.tree_flatten_with_path(base_model(cfg, key))[0]
    return tuple((i, jax.tree_util.keystr(p)) for i, (p, _) in enumerate(paths) if jax.tree_util.keystr(p) in names)


def trial_fields(cfg: Go1Config, realized: list, key: tuple = ()):
    """The per-trial values (B, ...) of the varying leaves of the trials (all of structure `key`); None when every
    trial steps the base model unchanged (the plain step, bit for bit)."""
    if all(not r.model_edits for r in realized):
        return None
    leaves = jax.tree_util.tree_leaves(base_model(cfg, key, realized[0]))
    fields = varying_leaves(cfg, key)
    models = [r.edit(load_model(cfg)) for r in realized]
    values = tuple(np.stack([_leaf_value(m, name) for m in models]).astype(np.asarray(leaves[i]).dtype) for i, name in fields)
    if not key and all(np.array_equal(v, np.broadcast_to(np.asarray(leaves[i]), v.shape)) for v, (i, _) in zip(values, fields)):
        return None
    return values


@functools.lru_cache(maxsize=8)
def step_fn(cfg: Go1Config, key: tuple, varying: bool, compensation=None):
    """Jitted f(x (B, 37), u (B, 12), wrench (B, 6), fields) -> x' (B, 37): the vmapped MJX control step of the base
    model of structure `key`, with the trials' varying leaves (trial_fields) in its place when `varying`, the motors
    adding `compensation`'s torque (robot.friction_compensation; None: none). One jit, so that every loop traced in a
    process reuses its trace."""
    phys = get_physics(cfg)
    if not varying:
        return jax.jit(lambda x, u, w, fields: jax.vmap(lambda *a: phys.step(*a, compensation=compensation))(x, u, w))
    leaves, treedef = jax.tree_util.tree_flatten(base_model(cfg, key))
    index = [i for i, _ in varying_leaves(cfg, key)]

    def one(x, u, w, values):
        m = list(leaves)
        for i, v in zip(index, values):
            m[i] = v
        return phys.step(x, u, w, jax.tree_util.tree_unflatten(treedef, m), compensation)

    return jax.jit(lambda x, u, w, fields: jax.vmap(one)(x, u, w, fields))
