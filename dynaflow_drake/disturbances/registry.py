"""The registry of disturbance kinds, and a scenario's entries realized as the executors apply them.

A kind is a module of this package with: NAME, REPEATABLE, CONFIG (the dataclass behind its YAML tag), check(entry,
key, need), draw(entry, rng) -> the entry with every value drawn, acts_on(entry) -> the attach points it uses, and
one function per attach point:

* "wrench": wrench(drawn, control_dt, ticks) -> (ticks, 6) world [torque; force] on the trunk CoM;
* "observation": observation_delay(drawn) -> ticks, and/or observation_noise(drawn, seed, index, ticks) ->
  (ticks, NOISE_DIM) | None (the controller's input only);
* "command_link": command_arrivals(drawn, seed, index, ticks) -> (ticks,) arrival tick of each command (-1: never);
* "model": edit_model(mujoco.MjModel, drawn) -> changed, with PROBE (an entry that changes every field it edits but
  the model's structure); a kind whose edit may change the structure adds structure(drawn) -> hashable | None and
  STRUCTURE_FIELDS (the MuJoCo model fields whose values then vary per trial).

Every module of this package but `base` and `registry` is a kind (found when the registry is imported; pushes, the
one repeatable kind, first, then by name). The scenario schema, the station, the batched executor and the Monte
Carlo sweeps read this registry, so a new kind is one module plus its test (docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import dataclasses as dc
import importlib
import pkgutil
import typing

import mujoco
import numpy as np

from dynaflow_drake import disturbances
from dynaflow_drake.disturbances.base import ENTRY_STREAM


def _kinds() -> tuple:
    names = [m.name for m in pkgutil.iter_modules(disturbances.__path__) if m.name not in ("base", "registry")]
    kinds = [importlib.import_module(f"{disturbances.__name__}.{name}") for name in names]
    return tuple(sorted(kinds, key=lambda k: (not k.REPEATABLE, k.NAME)))


KINDS = _kinds()
BY_CONFIG = {k.CONFIG: k for k in KINDS}
BY_NAME = {k.NAME: k for k in KINDS}
Disturbance = typing.Union[tuple(k.CONFIG for k in KINDS)]
ATTACH_POINTS = ("wrench", "observation", "command_link", "model")


def kind_of(entry):
    """The kind module of a disturbance entry."""
    return BY_CONFIG[type(entry)]


def entry_rng(entry, random_seed: int, index: int) -> np.random.Generator:
    """The generator of an entry's own draw: its seed, else [random_seed, ENTRY_STREAM, index]."""
    return np.random.default_rng(entry.seed if entry.seed is not None else [random_seed, ENTRY_STREAM, index])


def draw_entries(entries: typing.Sequence, random_seed: int) -> list:
    """Every entry with its values drawn (entry i from entry_rng(entry, random_seed, i))."""
    return [kind_of(d).draw(d, entry_rng(d, random_seed, i)) for i, d in enumerate(entries)]


@dc.dataclass
class Realized:
    """One run's disturbances as the executors apply them (None: nothing at that attach point): the drawn entries,
    the trunk wrench per tick, the observation delay and noise, each command's arrival tick, the model edits."""

    drawn: list
    wrench: np.ndarray | None = None
    observation_delay: int = 0
    observation_noise: np.ndarray | None = None
    command_arrivals: np.ndarray | None = None
    model_edits: tuple = ()

    def pushes(self) -> list:
        """The drawn pushes (the run's summary lists them)."""
        return [d for d in self.drawn if kind_of(d).NAME == "push"]

    def edit(self, m: mujoco.MjModel) -> mujoco.MjModel:
        """m (a model from physics.model.load_model) with the model edits, in place; unchanged values stay bit-exact."""
        return edit_model(m, self.model_edits)


def realize(entries: typing.Sequence, random_seed: int, control_dt: float, ticks: int) -> Realized:
    """The entries of a run of `ticks` control ticks with seed random_seed, drawn and realized per attach point."""
    drawn = draw_entries(entries, random_seed)
    out = Realized(drawn)
    for i, d in enumerate(drawn):
        kind = kind_of(d)
        if hasattr(kind, "wrench"):
            w = kind.wrench(d, control_dt, ticks)
            out.wrench = w if out.wrench is None else out.wrench + w
        if hasattr(kind, "observation_delay"):
            out.observation_delay += kind.observation_delay(d)
        if hasattr(kind, "observation_noise"):
            n = kind.observation_noise(d, random_seed, i, ticks)
            if n is not None:
                out.observation_noise = n if out.observation_noise is None else out.observation_noise + n
        if hasattr(kind, "command_arrivals"):
            out.command_arrivals = kind.command_arrivals(d, random_seed, i, ticks)
        if hasattr(kind, "edit_model"):
            out.model_edits += ((kind, d),)
    return out


def edit_model(m: mujoco.MjModel, edits: typing.Sequence) -> mujoco.MjModel:
    """Apply (kind, drawn entry) model edits to m in place, then the constants MuJoCo derives from them."""
    changed = False
    for kind, d in edits:
        changed |= kind.edit_model(m, d)
    if changed:
        mujoco.mj_setConst(m, mujoco.MjData(m))  # derived constants (subtree masses, ...) of the edited model
    return m


def probe_edits() -> tuple:
    """(kind, PROBE) of every model kind: together they change every model field a disturbance may edit."""
    return tuple((k, k.PROBE) for k in KINDS if hasattr(k, "edit_model"))
