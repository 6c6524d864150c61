"""Load the Go1 MjModel with the control conventions of a Go1Config applied."""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import mujoco
import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics import instability
from dynaflow_drake.robot.config import Go1Config


def load_model(cfg: Go1Config) -> mujoco.MjModel:
    """MjModel of cfg.model_path with timestep, PD gains and torque limits taken from cfg. MuJoCo's warnings go to
    memory from then on (physics.instability), not to the console and MUJOCO_LOG.TXT."""
    instability.install()
    return _load_cached(cfg).__copy__()


@functools.lru_cache(maxsize=8)
def _load_cached(cfg: Go1Config) -> mujoco.MjModel:
    path = Path(cfg.model_path)
    if not path.is_file():
        raise UserInputError(f"Go1 model file not found: {path} (expected an MJCF scene, e.g. models/go1/scene.xml)")
    try:
        m = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as e:
        raise UserInputError(f"{path}: MuJoCo could not load the model: {e}") from None
    if (m.nq, m.nv, m.nu) != (19, 18, 12):
        raise UserInputError(f"{path}: expected a Go1 with nq=19, nv=18, nu=12, got nq={m.nq}, nv={m.nv}, nu={m.nu}")
    names = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[i, 0]) for i in range(m.nu))
    if names != cfg.joint_names:
        raise UserInputError(f"{path}: actuator joint order {names} does not match the config's {cfg.joint_names}")
    m.opt.timestep = cfg.timestep
    m.actuator_gainprm[:, 0] = cfg.kp
    m.actuator_biasprm[:, :3] = np.array([0.0, -cfg.kp, -cfg.kd])
    m.actuator_forcerange[:] = np.stack([-np.asarray(cfg.torque_limit), np.asarray(cfg.torque_limit)], axis=1)
    m.actuator_forcelimited[:] = 1
    m.jnt_range[1:] = np.stack([cfg.joint_lower, cfg.joint_upper], axis=1)
    m.actuator_ctrlrange[:] = m.jnt_range[1:]
    return m


def keyframe_state(cfg: Go1Config) -> np.ndarray:
    """The 37-d state of the config's keyframe (qvel as stored, usually zero)."""
    m = _load_cached(cfg)
    try:
        key = m.key(cfg.keyframe)
    except KeyError:
        raise UserInputError(f"{cfg.model_path}: no keyframe named {cfg.keyframe!r}") from None
    return np.concatenate([key.qpos, key.qvel]).astype(np.float64)


def model_hash(cfg: Go1Config) -> str:
    """sha256 over the model files (scene and includes) and the dynamics conventions of cfg."""
    h = hashlib.sha256()
    scene = Path(cfg.model_path)
    for path in sorted(scene.parent.glob("*.xml")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(cfg.conventions_json().encode())
    return h.hexdigest()


def body_id(m: mujoco.MjModel, name: str) -> int:
    """Id of a named body, with a clear error."""
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
    if i < 0:
        raise KeyError(f"model has no body named {name!r}")
    return i


FOOT_GEOMS = ("FR_foot", "FL_foot", "RR_foot", "RL_foot")


def foot_geom_ids(m: mujoco.MjModel) -> np.ndarray:
    """Geom ids of the four foot spheres in leg order FR, FL, RR, RL."""
    ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in FOOT_GEOMS])
    if (ids < 0).any():
        raise KeyError(f"model lacks foot geoms {FOOT_GEOMS}")
    return ids


def foot_contact_forces(m: mujoco.MjModel, d: mujoco.MjData, foot_ids: np.ndarray) -> np.ndarray:
    """Normal contact force (N) on each foot geom of foot_ids (leg order FR, FL, RR, RL) in d."""
    forces, wrench = np.zeros(len(foot_ids)), np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        for leg, g in enumerate(foot_ids):
            if g in (c.geom1, c.geom2):
                mujoco.mj_contactForce(m, d, i, wrench)
                forces[leg] += wrench[0]
    return forces
