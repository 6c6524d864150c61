"""Training configuration: presets and YAML/JSON files, unknown keys are errors."""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path
from typing import Annotated

import numpy as np

from dynaflow_drake import yaml_input
from dynaflow_drake.config_schema import NON_NEGATIVE, PLAIN, POSITIVE, SEED, Range, check_fields, hints, quote, violation
from dynaflow_drake.data.conditioning import GAITS, network_columns
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.augment import PERTURBABLE
from dynaflow_drake.flow.dit import DiTConfig
from dynaflow_drake.flow.methods import Method
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import ACTION_SCALES, GO1, Go1Config

NETWORK_DTYPES = ("float32", "bfloat16")
WEIGHT = Range(0.0, 1e4)  # a loss weight: a larger one overflows the float32 loss


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (saved beside every checkpoint)."""

    method: str = "dynaflow"
    model: DiTConfig = DiTConfig()
    horizon: Annotated[int, Range(1, 256)] = 16
    batch_size: Annotated[int, Range(1, 2**20)] = 1024
    steps: Annotated[int, Range(1, 10**9)] = 25_000
    learning_rate: Annotated[float, Range(0.0, 1.0, open="lo")] = 2e-4
    ema_decay: Annotated[float, Range(0.0, 1.0, open="hi")] = 0.995
    grad_clip: Annotated[float, POSITIVE] = 1.0
    seed: Annotated[int, SEED] = 0
    held_out_fraction: Annotated[float, Range(0.0, 1.0, open="hi")] = 0.1
    warmup_steps: Annotated[int, NON_NEGATIVE] = 0  # linear learning-rate warm-up from 0
    state_weights: typing.Dict[str, Annotated[float, WEIGHT]] = dataclasses.field(default_factory=lambda: {g: 1.0 for g in S.GROUPS})  # GROUPS, then SUBGROUPS
    time_weights: typing.Tuple[Annotated[float, WEIGHT], ...] = ()  # empty: uniform over the horizon
    # {gait: {group: weight}}: state_weights overridden key by key for the windows of that gait (their first
    # state's gait); {}: every window weighted by state_weights
    gait_state_weights: typing.Dict[str, typing.Dict[str, Annotated[float, WEIGHT]]] = dataclasses.field(default_factory=dict)
    flow_time_power: Annotated[float, Range(0.0, 100.0, open="lo")] = 1.0  # t = u ** p, u ~ U(0, 1): p > 1 puts more training at t near 0 (1-step sampling)
    state_std_floor: Annotated[float, POSITIVE] = 0.01  # the state normalizer's minimum std (raw units)
    command_error_input: bool = False  # also feed the network (command − body velocity), normalized
    network_dtype: str = "float32"  # the network's compute dtype in training ("bfloat16": faster; Φ stays float32)
    phi_unroll: Annotated[int, Range(1)] = 1  # control steps per iteration of Φ's scan over the horizon
    # uniform x0 noise before Φ, {part: half-width} over flow.augment.PERTURBABLE (rad, m/s, rad/s); {}: off
    initial_state_noise: typing.Dict[str, float] = dataclasses.field(default_factory=dict)
    gait_dropout: Annotated[float, Range(0.0, 1.0, open="hi")] = 0.0  # fraction of training windows whose gait one-hot is zeroed
    conditioning: str = "full"  # what the network reads of c: "full" or "proprioceptive" (no base linear velocity)
    # draw only windows whose command and gait hold until their last action (flow.batches); False: every window
    constant_command_windows: bool = False
    mix_fraction: Annotated[float, Range(0.0, 1.0, open="hi")] = 0.0  # share of every batch drawn from the --mix dataset (e.g. recovery data)
    action_scale: str = "default"  # the robot's action scale, a name of robot.config.ACTION_SCALES (recorded in the checkpoint)
    log_every: Annotated[int, Range(1)] = 50
    checkpoint_every: Annotated[int, Range(1)] = 1000

    def __post_init__(self):
        bad = violation(self)
        if bad:
            raise UserInputError(f"{bad[0]}: expected {bad[1]}, got {quote(repr(bad[2]))}")
        self.model.check("model")
        Method(self.method)
        known = [*S.GROUPS, *S.SUBGROUPS]
        unknown = sorted(set(self.gait_state_weights) - set(GAITS))
        if unknown:
            raise UserInputError(f"gait_state_weights: unknown gaits {quote(unknown)}; expected a subset of {list(GAITS)}")
        for key, weights in (("state_weights", self.state_weights),
                             *((f"gait_state_weights.{g}", w) for g, w in self.gait_state_weights.items())):
            unknown = sorted(set(weights) - set(known))
            if unknown:
                raise UserInputError(f"{key}: unknown groups {quote(unknown)}; expected a subset of {known}")
        if self.time_weights and (len(self.time_weights) != self.horizon or not any(self.time_weights)):
            raise UserInputError(f"time_weights: expected {self.horizon} values (the horizon), not all 0, got "
                                 f"{quote(list(self.time_weights))}")
        if self.network_dtype not in NETWORK_DTYPES:
            raise UserInputError(f"network_dtype: expected one of {list(NETWORK_DTYPES)}, got {quote(repr(self.network_dtype))}")
        unknown = sorted(set(self.initial_state_noise) - set(PERTURBABLE))
        if unknown:
            raise UserInputError(f"initial_state_noise: unknown parts {quote(unknown)}; expected a subset of {sorted(PERTURBABLE)}")
        bad = {k: v for k, v in self.initial_state_noise.items() if not (math.isfinite(v) and v >= 0)}
        if bad:
            raise UserInputError(f"initial_state_noise: expected finite half-widths >= 0, got {quote(repr(bad))}")
        network_columns(self.conditioning)
        if self.action_scale not in ACTION_SCALES:
            raise UserInputError(f"action_scale: expected one of {sorted(ACTION_SCALES)}, got {quote(repr(self.action_scale))}")
        if self.conditioning == "proprioceptive" and self.command_error_input:
            raise UserInputError("command_error_input: needs the base linear velocity, which conditioning 'proprioceptive' "
                                 "leaves out; set one of them")

    def to_dict(self) -> dict:
        """The config as plain JSON values (what the manifest records)."""
        d = dataclasses.asdict(self)
        d["time_weights"] = list(self.time_weights)
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> "TrainConfig":
        d = dict(d)
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(map(str, set(d) - fields))
        if unknown:
            raise UserInputError(f"{source}: unknown keys {quote(unknown)}; expected a subset of {sorted(fields)}")
        if "state_weights" in d:
            d["state_weights"] = {**{g: 1.0 for g in S.GROUPS}, **d["state_weights"]}
        if "time_weights" in d:
            d["time_weights"] = tuple(d["time_weights"])
        try:  # the value checks (here, DiTConfig.preset, __post_init__) name the key, we the source
            model = d.pop("model", {})
            if isinstance(model, str):
                model = DiTConfig.preset(model)
            elif isinstance(model, dict):
                model_fields = {f.name for f in dataclasses.fields(DiTConfig)}
                if set(model) - model_fields:
                    raise UserInputError(f"model: unknown keys {quote(sorted(map(str, set(model) - model_fields)))}")
                model = DiTConfig(**model)
            return cls(model=model, **d)
        except (TypeError, UserInputError) as e:
            raise UserInputError(f"{source}: {e}") from None

    @classmethod
    def load(cls, spec: str) -> "TrainConfig":
        """A preset ('default', 'small', 'gallop', 'default-fast', 'command-fast', 'command-small') or a YAML/JSON file path."""
        presets = {
            "default": {},
            "small": _SMALL,
            # one retargeted clip (docs/mocap.md): no trajectory to hold out; a CPU-sized run; the action scale that
            # reaches the clip's joint targets, as scenarios/gallop_mocap.yaml's robot has it
            "gallop": {**_SMALL, "steps": 3500, "learning_rate": 5e-4, "held_out_fraction": 0.0, "action_scale": "gallop"},
            **FAST_PRESETS,
        }
        if spec in presets:
            return cls.from_dict(presets[spec], source=f"preset {spec}")
        path = Path(spec)
        if not path.is_file():
            raise UserInputError(f"--config: {quote(repr(spec))} is neither a preset {sorted(presets)} nor a file")
        d = yaml_input.load(yaml_input.read_text(path, "training config"), str(path)) or {}
        if not isinstance(d, dict):
            raise UserInputError(f"{path}: expected a mapping of config keys, got {type(d).__name__}")
        # a file may also name a preset to start from, and the model by its preset name; unknown keys: from_dict's
        file_types = {**hints(cls), "preset": str, "model": typing.Union[str, DiTConfig]}
        check_fields(d, file_types, str(path), scalars=PLAIN)
        base = presets.get(d.pop("preset", "default"), None)
        if base is None:
            raise UserInputError(f"{path}: preset: expected one of {sorted(presets)}")
        return cls.from_dict({**base, **d}, source=str(path))

    def robot(self, base: Go1Config = GO1) -> Go1Config:
        """The robot this run trains for: `base` with the config's action scale."""
        return base.with_action_scale(self.action_scale)

    @property
    def mix_windows(self) -> int:
        """Windows per batch drawn from the mix dataset."""
        return int(round(self.mix_fraction * self.batch_size))

    def weights(self, gait: str | None = None):
        """The loss mask W (H, flow_dim): state-group weights (with `gait`'s overrides from gait_state_weights) x
        time weights (actions weighted 1 for sa)."""
        state_weights = {**self.state_weights, **self.gait_state_weights.get(gait, {})}
        per_dim = np.ones(S.STATE_DIM)
        # coarse groups first, then subgroups from the widest, so the finer part's weight wins
        subgroups = sorted(S.SUBGROUPS, key=lambda g: -(S.SUBGROUPS[g].stop - S.SUBGROUPS[g].start))
        for names, slices in ((list(S.GROUPS), S.GROUPS), (subgroups, S.SUBGROUPS)):
            for group in names:
                if group in state_weights:
                    per_dim[slices[group]] = state_weights[group]
        method = Method(self.method)
        per_dim = np.concatenate([per_dim, np.ones(method.flow_dim - S.STATE_DIM)])
        time = np.asarray(self.time_weights, dtype=float) if self.time_weights else np.ones(self.horizon)
        return (time[:, None] * per_dim[None, :]).astype(np.float32)

    def gait_weights(self):
        """(len(GAITS), H, flow_dim): the loss mask of each gait's windows (all equal without gait_state_weights)."""
        return np.stack([self.weights(gait) for gait in GAITS])


# The paper's budget (25,000 steps x 1,024 = 25.6 M windows) at 4x the batch: a quarter of the steps, the
# learning rate scaled by sqrt(4) after a short warm-up, the EMA decay per step 0.995 ** 4 (the same
# averaging horizon in windows), bfloat16 network matmuls (Φ stays float32), Φ's scan unrolled.
_FAST = {"batch_size": 4096, "steps": 6250, "learning_rate": 4e-4, "warmup_steps": 200, "ema_decay": 0.98,
         "network_dtype": "bfloat16", "phi_unroll": 4, "log_every": 25, "checkpoint_every": 500}
# The command-following recipe (docs/training.md): speed-carrying dims weighted up, the small-spread dims
# that the 0.01 std floor blows up weighted down, training time skewed toward t = 0 (1-step sampling).
_COMMAND = {"state_weights": {"base_xy": 8.0, "base_linvel_xy": 4.0, "base_angvel": 0.5, "base_height": 0.5,
                              "roll_pitch": 0.5, "base_linvel_z": 0.5},
            "flow_time_power": 2.0, "state_std_floor": 0.02, "command_error_input": True}
_SMALL = {"model": "small", "batch_size": 64, "steps": 2000, "log_every": 20, "checkpoint_every": 250}  # CPU-sized
FAST_PRESETS = {
    "default-fast": _FAST,
    "command-fast": {**_FAST, **_COMMAND},
    "command-small": {**_SMALL, **_COMMAND},
}
