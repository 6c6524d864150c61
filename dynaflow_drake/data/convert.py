"""Convert a plain .npz of states (and optional actions, commands, gait) into the dataset format.

Every problem is reported against the source file before anything is written; the states are checked
against the project's conventions (dynaflow_drake.data.conventions). meta.source_controller records the
settings of the controller that produced the data as the user gives them (default "unknown").
"""

from __future__ import annotations

import datetime
from pathlib import Path

import numpy as np

from dynaflow_drake import yaml_input
from dynaflow_drake.config_schema import quote
from dynaflow_drake.data.conditioning import GAITS, gait_id
from dynaflow_drake.data.conventions import check_states, rotate
from dynaflow_drake.data.dataset import Dataset, make_meta, read_npz, save_dataset
from dynaflow_drake.data.metrics import heading_velocity
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

UNKNOWN = "unknown"
MEAN_VELOCITY = "mean"  # `command`: each trajectory's mean heading-frame velocity and yaw rate
CONTROLLER_KEYS = ("kp", "kd", "action_scale", "nominal_pose", "control_dt")  # Go1Config's names
PER_JOINT = ("action_scale", "nominal_pose")  # 12 values, or 3 (hip, thigh, calf) for every leg


def convert_npz(src, out, cfg: Go1Config, *, gait: str | None = None, command=None, states_key: str = "states",
                actions_key: str = "actions", source: str | None = None, controller: dict | None = None,
                quaternion_order: str = "wxyz", linear_velocity_frame: str = "world", ignore_extra: bool = False) -> Dataset:
    """Read src (.npz with states (N,T,37) or (T,37), optional actions/commands/gait) and write the dataset out.

    Missing gait ids come from `gait` (a name in GAITS or an id); missing commands from `command`: (v_x, v_y, ω_z),
    or MEAN_VELOCITY for each trajectory's mean heading-frame velocity and yaw rate (neither: an error). An array
    of another name is an error (a misspelled one would be ignored), unless `ignore_extra`. `controller`: the
    source controller's settings (source_controller()). `quaternion_order` "xyzw" / `linear_velocity_frame`
    "body" convert such states to this project's. Warnings: meta.convention_warnings (states), meta.actions_warning.
    """
    src = Path(src)
    raw = read_npz(src)
    if states_key not in raw:
        raise UserInputError(f"{src}: no array {quote(repr(states_key))} (have {quote(sorted(raw))}); name the states "
                             "array with --states-key")
    extra = sorted(set(raw) - {states_key, actions_key, "commands", "gait"})
    if extra and not ignore_extra:
        raise UserInputError(f"{src}: unexpected array(s) {quote(extra)}; expected {states_key!r}, and optionally "
                             f"{actions_key!r}, 'commands', 'gait' (--states-key / --actions-key name others; "
                             "--ignore-extra converts without them)")
    one_trajectory = raw[states_key].ndim == 2
    states = _as_trajectories(raw[states_key], S.STATE_DIM, f"{src}: {states_key}")
    n, t = states.shape[:2]
    actions = None
    if actions_key in raw:
        actions = _as_trajectories(raw[actions_key], S.ACTION_DIM, f"{src}: {actions_key}")
        if actions.shape[:2] != (n, t):
            raise UserInputError(f"{src}: {actions_key}: expected shape ({n}, {t}, 12) to match the states, got {actions.shape}")
    if "gait" in raw:
        gaits = _broadcast_gait(raw["gait"], n, t, f"{src}: gait")
    elif gait is not None:
        gaits = np.full((n, t), _gait_value(gait, "--gait"), np.int32)
    else:
        raise UserInputError(f"{src}: no 'gait' array; pass --gait (one of {', '.join(GAITS)})")
    for name in (states_key, actions_key, "commands"):
        _require_finite(raw.get(name), f"{src}: {name}")  # indices as in the file
    if actions is not None and np.abs(actions).max() > 1.0 + 1e-6:
        raise UserInputError(f"{src}: {actions_key}: values up to {np.abs(actions).max():.3g}, outside [-1, 1]: expected "
                             "this project's normalized residual targets (q_target = nominal_pose + action_scale * u); "
                             "convert joint targets with Go1Config.target_to_action, or leave the actions out")
    states, changes = _to_project_conventions(states, quaternion_order, linear_velocity_frame, f"{src}: {states_key}")
    states, warnings = check_states(states, cfg, f"{src}: {states_key}")
    if "commands" in raw:
        commands, commands_from = _commands(raw["commands"], n, t, one_trajectory, f"{src}: commands")
    elif command is None:
        raise UserInputError(f"{src}: no 'commands' array; pass --command VX VY WZ (every step's), or --command "
                             f"{MEAN_VELOCITY} (each trajectory's mean heading-frame velocity and yaw rate)")
    elif isinstance(command, str) and command == MEAN_VELOCITY:
        commands = np.broadcast_to(heading_velocity(states).mean(axis=1, keepdims=True), (n, t, 3))
        commands_from = "mean heading-frame velocity of each trajectory"
    else:
        commands, commands_from = np.broadcast_to(np.asarray(command, np.float32), (n, t, 3)), "argument"
    controller = source_controller(None, cfg) if controller is None else controller
    actions_warning = None
    if actions is not None and controller != source_controller("project", cfg):
        actions_warning = (f"{src}: {actions_key}: the source controller's settings are not all this project's "
                           "(meta.source_controller); Φ replays actions with the project's gains and action map, so they "
                           "may not reproduce the states (`dynaflow data info` says); --controller records them")
    now = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    meta = make_meta(cfg, seed=None, source=source or f"converted from {src.name}", expert="none", precision="unknown",
                     created_at=now, commands_from=commands_from, converted_from=str(src), source_controller=controller,
                     state_changes=changes, convention_warnings=warnings, actions_warning=actions_warning)
    ds = Dataset(states.astype(np.float32), np.ascontiguousarray(commands, np.float32), np.ascontiguousarray(gaits), actions, meta)
    save_dataset(out, ds)
    return ds


def source_controller(spec: str | Path | None, cfg: Go1Config) -> dict:
    """The source controller's settings for meta: None -> all "unknown"; "project" -> this project's (cfg);
    else a YAML file with any of CONTROLLER_KEYS (the rest "unknown")."""
    if spec is None:
        return dict.fromkeys(CONTROLLER_KEYS, UNKNOWN)
    if str(spec) == "project":
        return {k: list(getattr(cfg, k)) if k in PER_JOINT else getattr(cfg, k) for k in CONTROLLER_KEYS}
    path = Path(spec)
    data = yaml_input.load(yaml_input.read_text(path, "controller file"), str(path))
    if not isinstance(data, dict):
        raise UserInputError(f"{path}: expected a mapping with any of {list(CONTROLLER_KEYS)}, got {type(data).__name__}")
    unknown = sorted(set(map(str, data)) - set(CONTROLLER_KEYS))
    if unknown:
        raise UserInputError(f"{path}: unknown key(s) {quote(unknown)}; expected any of {list(CONTROLLER_KEYS)}")
    return {k: _setting(data[k], k, path) if k in data else UNKNOWN for k in CONTROLLER_KEYS}


def _setting(value, key: str, path: Path):
    numbers = value if isinstance(value, list) else [value]
    if not numbers or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in numbers):
        raise UserInputError(f"{path}: {key}: expected a number{' or a list of 3 or 12' if key in PER_JOINT else ''}, got {value!r}")
    if key not in PER_JOINT:
        if isinstance(value, list):
            raise UserInputError(f"{path}: {key}: expected one number, got a list")
        return float(value)
    if len(numbers) not in (1, 3, 12):
        raise UserInputError(f"{path}: {key}: expected 1, 3 (hip, thigh, calf) or 12 values, got {len(numbers)}")
    return [float(v) for v in numbers] * (12 // len(numbers))


def _to_project_conventions(states: np.ndarray, quaternion_order: str, linear_velocity_frame: str, where: str):
    """States with the quaternion w first and the linear velocity in the world frame, and what was changed."""
    if quaternion_order not in ("wxyz", "xyzw") or linear_velocity_frame not in ("world", "body"):
        raise ValueError(f"quaternion_order {quaternion_order!r}, linear_velocity_frame {linear_velocity_frame!r}")
    x, changes = np.array(states), []
    if quaternion_order == "xyzw":
        x[..., S.BASE_QUAT] = x[..., S.BASE_QUAT][..., [3, 0, 1, 2]]
        changes.append("base quaternion reordered from x, y, z, w")
    if linear_velocity_frame == "body":
        q = x[..., S.BASE_QUAT] / np.linalg.norm(x[..., S.BASE_QUAT], axis=-1, keepdims=True)
        x[..., S.BASE_LINVEL] = rotate(q, x[..., S.BASE_LINVEL])
        changes.append("base linear velocity rotated from the body to the world frame")
    return x, changes


def _require_finite(a: np.ndarray | None, where: str) -> None:
    if a is None or not np.issubdtype(a.dtype, np.number) or np.isfinite(a).all():
        return
    bad = np.argwhere(~np.isfinite(a))
    raise UserInputError(f"{where}: {len(bad)} non-finite value(s) (NaN or inf), the first at index {bad[0].tolist()}; "
                         "drop or fill those steps before converting")


def _commands(c: np.ndarray, n: int, t: int, one_trajectory: bool, where: str) -> tuple[np.ndarray, str]:
    """(N, T, 3) commands from per-step (N, T, 3) / (T, 3) for one trajectory, per-trajectory (N, 3) or one (3,)."""
    if not np.issubdtype(c.dtype, np.number):
        raise UserInputError(f"{where}: expected numbers, got {c.dtype}")
    if c.shape == (n, t, 3) or (one_trajectory and c.shape == (t, 3)):
        return c.reshape(n, t, 3), "file (per step)"
    if c.shape == (n, 3):
        return np.broadcast_to(c[:, None], (n, t, 3)), "file (per trajectory)"
    if c.shape == (3,):
        return np.broadcast_to(c, (n, t, 3)), "file (one command)"
    per_step = f"({t}, 3)" if one_trajectory else f"({n}, {t}, 3)"
    raise UserInputError(f"{where}: expected shape {per_step} per step, ({n}, 3) per trajectory or (3,), got {c.shape}")


def _gait_value(g, where: str) -> int:
    """A gait id from a name or an id (int or digits)."""
    text = str(g)
    if text.lstrip("-").isdigit():
        if not 0 <= int(text) < len(GAITS):
            raise UserInputError(f"{where}: expected a gait id in [0, {len(GAITS) - 1}] ({list(GAITS)}), got {text}")
        return int(text)
    try:
        return gait_id(text)
    except UserInputError as e:
        raise UserInputError(f"{where}: {e}") from None


def _broadcast_gait(g: np.ndarray, n: int, t: int, where: str) -> np.ndarray:
    """(N, T) int32 gait ids from names or ids: a scalar, (N,) per trajectory, (T,) per step of each, or (N, T)."""
    if g.dtype.kind in "US":
        names, inverse = np.unique(g.astype(str), return_inverse=True)
        g = np.array([_gait_value(name, where) for name in names], np.int32)[inverse].reshape(g.shape)
    elif np.issubdtype(g.dtype, np.integer):
        bad = g[(g < 0) | (g >= len(GAITS))]
        if bad.size:
            raise UserInputError(f"{where}: expected gait ids in [0, {len(GAITS) - 1}] ({list(GAITS)}), got {int(bad[0])}")
    else:
        raise UserInputError(f"{where}: expected gait names ({', '.join(GAITS)}) or integer ids, got {g.dtype}")
    if g.ndim == 1 and g.shape[0] == n:
        g = g[:, None]
    try:
        out = np.broadcast_to(g, (n, t))
    except ValueError:
        raise UserInputError(f"{where}: expected shape ({n}, {t}), ({n},) or a scalar, got {g.shape}") from None
    return np.ascontiguousarray(out, np.int32)


def _as_trajectories(a: np.ndarray, dim: int, where: str) -> np.ndarray:
    """(N, T, dim) float32 from (N, T, dim) or (T, dim), with a clear error otherwise."""
    if a.ndim not in (2, 3) or a.shape[-1] != dim or not np.issubdtype(a.dtype, np.number):
        raise UserInputError(f"{where}: expected a numeric array of shape (N, T, {dim}) or (T, {dim}), got {a.dtype} {a.shape}")
    return np.ascontiguousarray(a[None] if a.ndim == 2 else a, np.float32)
