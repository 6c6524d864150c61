"""The settings that determine a generated dataset (no JAX here, so the CLI can read the defaults cheaply)."""

from __future__ import annotations

import dataclasses

from dynaflow_drake.data.conditioning import gait_id
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.config import REPO_ROOT, Go1Config

SHIPPED_EXPERT = REPO_ROOT / "models" / "expert" / "expert_policy.npz"  # what --expert ppo loads
# Named settings for `data generate --preset`; flags given on the command line override them.
PRESETS = {
    # command_rich switches gaits at v_x in [-1, 2] m/s, where the shipped expert (fine-tuned with mid-episode switches)
    # switches trot -> bound -> trot without a fall in 64 episodes (models/expert/gait_switch.json, docs/expert.md)
    "command_rich": {"expert": "ppo", "command_period": (0.5, 1.0), "standing_start_prob": 0.25, "gait_switch_prob": 0.2,
                     "gait_switch_vx": (-1.0, 2.0)},
}


@dataclasses.dataclass(frozen=True)
class GenerationSpec:
    """Everything that determines a generated dataset (stored in the manifest; a resume must match it)."""

    trajectories: int
    seconds: float = 5.0
    seed: int = 0
    expert: str = "ppo"  # "ppo" (the shipped trained policy), "scripted" (CPG) or a policy path
    batch: int = 64
    warmup_seconds: float = 1.0
    change_prob: float = 0.5
    init_noise: float = 0.02  # rad, uniform joint offsets added to the keyframe
    command_low: tuple[float, float, float] = (-1.0, -0.5, -1.0)
    command_high: tuple[float, float, float] = (2.0, 0.5, 1.0)
    gaits: tuple[str, ...] = ("trot", "bound")
    # None: one command per trajectory, a second one with change_prob. (A, B): a new command (and, with
    # gait_switch_prob, another gait) every U(A, B) seconds; change_prob must then be 0.
    command_period: tuple[float, float] | None = None
    gait_switch_prob: float = 0.0
    # m/s: gaits switch only between commands with v_x in this range (the default: where the first PPO expert switched without falls)
    gait_switch_vx: tuple[float, float] = (-0.5, 1.0)
    standing_start_prob: float = 0.0  # fraction of trajectories recorded from the keyframe (t = 0, no warm-up)

    def to_dict(self) -> dict:
        """JSON-able settings (tuples as lists), as stored in the manifest and meta.generation."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    def differences(self, stored: dict | None) -> list[str]:
        """Settings in which a stored to_dict() differs from this spec; settings added since (absent there) read as their defaults."""
        stored = {**ADDED_SETTINGS, **(stored or {})}
        return sorted(k for k, v in self.to_dict().items() if stored.get(k) != v)

    def steps(self, cfg: Go1Config) -> tuple[int, int]:
        """(warm-up steps, recorded steps) at cfg.control_dt."""
        return _n_steps(self.warmup_seconds, cfg, "--warmup-seconds", allow_zero=True), _n_steps(self.seconds, cfg, "--seconds")

    def check(self, expert) -> None:
        """Raise UserInputError on an impossible spec."""
        if self.trajectories < 1:
            raise UserInputError(f"--trajectories: expected >= 1, got {self.trajectories}")
        if self.batch < 1:
            raise UserInputError(f"--batch: expected >= 1, got {self.batch}")
        if not 0.0 <= self.change_prob <= 1.0:
            raise UserInputError(f"--change-prob: expected a probability in [0, 1], got {self.change_prob}")
        for flag, p in (("--gait-switch-prob", self.gait_switch_prob), ("--standing-start-prob", self.standing_start_prob)):
            if not 0.0 <= p <= 1.0:
                raise UserInputError(f"{flag}: expected a probability in [0, 1], got {p}")
        if self.command_period is None:
            if self.gait_switch_prob > 0:
                raise UserInputError("--gait-switch-prob: gaits switch where commands are resampled; also pass --command-period A B")
        else:
            a, b = self.command_period
            if not 0 < a <= b:
                raise UserInputError(f"--command-period: expected 0 < A <= B seconds, got {a} {b}")
            if self.gait_switch_vx[0] > self.gait_switch_vx[1]:
                raise UserInputError(f"--gait-switch-vx: expected LO <= HI, got {self.gait_switch_vx[0]} {self.gait_switch_vx[1]}")
            if self.change_prob > 0:
                raise UserInputError(f"--change-prob: applies without --command-period only; with it pass 0, got {self.change_prob}")
        if self.init_noise < 0:
            raise UserInputError(f"--init-noise: expected >= 0, got {self.init_noise}")
        for g in self.gaits:
            gait_id(g)
            if g not in expert.gaits:
                raise UserInputError(f"--gaits: expert {expert.name} supports {list(expert.gaits)}, got {g!r}")
        if any(lo > hi for lo, hi in zip(self.command_low, self.command_high)):
            raise UserInputError(f"command range: expected low <= high, got low {list(self.command_low)}, high {list(self.command_high)}")


# Settings that datasets generated before they existed do not record, with the value those datasets used.
ADDED_SETTINGS = {"command_period": None, "gait_switch_prob": 0.0, "gait_switch_vx": [-0.5, 1.0], "standing_start_prob": 0.0}


def make_spec(preset: str | None = None, **settings) -> GenerationSpec:
    """GenerationSpec from a preset's settings overridden by `settings` (None values are left out);
    change_prob defaults to 0 when a command_period is set."""
    if preset is not None and preset not in PRESETS:
        raise UserInputError(f"--preset: expected one of {sorted(PRESETS)}, got {preset!r}")
    kw = {**PRESETS.get(preset, {}), **{k: v for k, v in settings.items() if v is not None}}
    if kw.get("command_period") is not None:
        kw.setdefault("change_prob", 0.0)
    return GenerationSpec(**kw)


def resolve_expert(name: str):
    """What get_expert takes for an --expert value: "ppo" is the shipped policy file, anything else as it is."""
    return str(SHIPPED_EXPERT) if name == "ppo" else name


def _n_steps(seconds: float, cfg: Go1Config, flag: str, allow_zero: bool = False) -> int:
    n = seconds / cfg.control_dt
    if not (n >= 1 or (allow_zero and n == 0)) or abs(n - round(n)) > 1e-6:
        raise UserInputError(f"{flag}: expected a {'non-negative' if allow_zero else 'positive'} multiple of control_dt "
                             f"{cfg.control_dt} s, got {seconds}")
    return int(round(n))
