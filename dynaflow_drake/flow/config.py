"""Training configuration: presets and YAML/JSON files, unknown keys are errors."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import yaml

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.dit import DiTConfig
from dynaflow_drake.flow.methods import Method
from dynaflow_drake.robot import state as S


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (saved beside every checkpoint)."""

    method: str = "dynaflow"
    model: DiTConfig = DiTConfig()
    horizon: int = 16
    batch_size: int = 1024
    steps: int = 25_000
    learning_rate: float = 2e-4
    ema_decay: float = 0.995
    grad_clip: float = 1.0
    seed: int = 0
    held_out_fraction: float = 0.1
    state_weights: dict = dataclasses.field(default_factory=lambda: {g: 1.0 for g in S.GROUPS})
    time_weights: tuple = ()  # empty: uniform over the horizon
    log_every: int = 50
    checkpoint_every: int = 1000

    def __post_init__(self):
        Method(self.method)
        unknown = sorted(set(self.state_weights) - set(S.GROUPS))
        if unknown:
            raise UserInputError(f"state_weights: unknown groups {unknown}; expected a subset of {list(S.GROUPS)}")
        if self.time_weights and len(self.time_weights) != self.horizon:
            raise UserInputError(f"time_weights: expected {self.horizon} values (the horizon), got {len(self.time_weights)}")
        for name in ("batch_size", "steps", "horizon", "log_every", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise UserInputError(f"{name}: expected >= 1, got {getattr(self, name)}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["time_weights"] = list(self.time_weights)
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> "TrainConfig":
        d = dict(d)
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - fields)
        if unknown:
            raise UserInputError(f"{source}: unknown keys {unknown}; expected a subset of {sorted(fields)}")
        model = d.pop("model", {})
        if isinstance(model, str):
            model = DiTConfig.preset(model)
        elif isinstance(model, dict):
            model_fields = {f.name for f in dataclasses.fields(DiTConfig)}
            if set(model) - model_fields:
                raise UserInputError(f"{source}: model: unknown keys {sorted(set(model) - model_fields)}")
            model = DiTConfig(**model)
        if "state_weights" in d:
            d["state_weights"] = {**{g: 1.0 for g in S.GROUPS}, **d["state_weights"]}
        if "time_weights" in d:
            d["time_weights"] = tuple(d["time_weights"])
        try:
            return cls(model=model, **d)
        except TypeError as e:
            raise UserInputError(f"{source}: {e}") from None

    @classmethod
    def load(cls, spec: str) -> "TrainConfig":
        """A preset ('default', 'small', 'gallop') or a YAML/JSON file path."""
        presets = {
            "default": {},
            "small": {"model": "small", "batch_size": 64, "steps": 2000, "log_every": 20, "checkpoint_every": 250},
            # one retargeted clip (docs/mocap.md): no trajectory to hold out; a CPU-sized run
            "gallop": {"model": "small", "batch_size": 64, "steps": 3500, "learning_rate": 5e-4, "held_out_fraction": 0.0,
                       "log_every": 20, "checkpoint_every": 250},
        }
        if spec in presets:
            return cls.from_dict(presets[spec], source=f"preset {spec}")
        path = Path(spec)
        if not path.is_file():
            raise UserInputError(f"--config: {spec!r} is neither a preset {sorted(presets)} nor a file")
        try:
            d = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as e:
            raise UserInputError(f"{path}: not valid YAML/JSON: {str(e).splitlines()[0]}") from None
        if not isinstance(d, dict):
            raise UserInputError(f"{path}: expected a mapping of config keys, got {type(d).__name__}")
        base = presets.get(d.pop("preset", "default"), None)
        if base is None:
            raise UserInputError(f"{path}: preset: expected one of {sorted(presets)}")
        return cls.from_dict({**base, **d}, source=str(path))

    def weights(self):
        """The loss mask W (H, flow_dim): state-group weights x time weights (actions weighted 1 for sa)."""
        import numpy as np

        per_dim = np.ones(S.STATE_DIM)
        for group, w in self.state_weights.items():
            per_dim[S.GROUPS[group]] = w
        method = Method(self.method)
        per_dim = np.concatenate([per_dim, np.ones(method.flow_dim - S.STATE_DIM)])
        time = np.asarray(self.time_weights, dtype=float) if self.time_weights else np.ones(self.horizon)
        return (time[:, None] * per_dim[None, :]).astype(np.float32)


def config_json(cfg: TrainConfig) -> str:
    return json.dumps(cfg.to_dict(), sort_keys=True)
