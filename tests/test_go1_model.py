"""The Go1 model's inertials against the published description, and the home keyframe as the PD equilibrium."""

import importlib.util
from pathlib import Path

import mujoco
import numpy as np
import pytest

from dynaflow_drake.physics.model import keyframe_state, load_model
from dynaflow_drake.robot.config import GO1

BODIES = ["trunk"] + [f"{leg}_{part}" for leg in ("FR", "FL", "RR", "RL") for part in ("hip", "thigh", "calf")]


def _playground_go1() -> mujoco.MjModel:
    """MuJoCo Playground's feet-only Go1 with its mesh geoms and assets removed (its inertials are explicit)."""
    spec = importlib.util.find_spec("mujoco_playground")  # locates the package without importing it
    if spec is None:
        pytest.skip("the playground package is not installed (pip install playground)")
    root = Path(spec.submodule_search_locations[0])
    ms = mujoco.MjSpec.from_file(str(root / "_src/locomotion/go1/xmls/go1_mjx_feetonly.xml"))
    for geom in list(ms.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
            ms.delete(geom)
    for mesh in list(ms.meshes):
        ms.delete(mesh)
    return ms.compile()


def _inertia_tensor(m: mujoco.MjModel, body: int) -> np.ndarray:
    """The full 3x3 inertia about the COM in the body frame (principal axes rotated by body_iquat)."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.body_iquat[body])
    R = R.reshape(3, 3)
    return R @ np.diag(m.body_inertia[body]) @ R.T


def test_inertials_equal_the_published_go1():
    ref, ours = _playground_go1(), load_model(GO1)
    for name in BODIES:
        a, b = ours.body(name).id, ref.body(name).id
        assert ours.body_mass[a] == pytest.approx(ref.body_mass[b], abs=1e-9), name
        np.testing.assert_allclose(ours.body_ipos[a], ref.body_ipos[b], atol=1e-9, err_msg=name)
        I_ours, I_ref = _inertia_tensor(ours, a), _inertia_tensor(ref, b)
        assert np.abs(I_ours - I_ref).max() <= 1e-4 * np.abs(I_ref).max(), name
        if name != "trunk":  # the trunk's spawn height differs (0.3 here, 0.445 there)
            np.testing.assert_allclose(ours.body_pos[a], ref.body_pos[b], atol=1e-9, err_msg=name)
    assert ours.body_subtreemass[1] == pytest.approx(12.743, abs=1e-3)


def test_home_keyframe_is_the_pd_equilibrium_of_the_nominal_pose():
    """Hold the nominal pose 6 s from base height 0.288 m (as scene.xml's comment says): the keyframe is where it settles."""
    m = load_model(GO1)
    d = mujoco.MjData(m)
    d.qpos[2], d.qpos[3], d.qpos[7:] = 0.288, 1.0, GO1.nominal_pose
    d.ctrl[:] = GO1.nominal_pose
    for _ in range(round(6.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    settled = d.qpos.copy()
    settled[:2] = 0.0
    np.testing.assert_allclose(keyframe_state(GO1)[:19], settled, atol=2e-4)  # keyframe printed to 4 decimals
