"""Meshcat for the MuJoCo Go1 with no Drake model parsing: one meshcat shape per MjModel geom, body poses
from mj_kinematics of the state, recorded into Meshcat's animation (replay HTML via StaticHtml), with the
base path, the commanded velocity and the pushes (systems.replay_overlays).

The camera follows the robot: Meshcat records transforms and properties but not the camera's orbit
target, so the visualizer moves the whole scene (ROOT) by minus the base's xy position at every frame
and the camera looks at ROOT's origin. The scene's floor is a grid drawn under ROOT (Meshcat's own
/Grid would stay behind)."""

from __future__ import annotations

import logging

import mujoco
import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Meshcat, MeshcatParams, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from dynaflow_drake.physics.model import load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.systems.command_source import COMMAND_SIZE
from dynaflow_drake.systems.disturbances import WRENCH_SIZE
from dynaflow_drake.systems.replay_overlays import Arrow, Trail, draw_floor

log = logging.getLogger(__name__)

ROOT = "/dynaflow"
CORRIDOR_LINE = (0.02, 0.005)  # width and height (m) of the lines drawn on the floor
CORRIDOR_RGBA = Rgba(0.9, 0.5, 0.1, 1.0)
CAMERA_DIRECTION = (0.45, -1.0, 0.5)  # from the view target towards the camera (world frame)
CAMERA_MIN_DISTANCE = 1.5  # m, close enough to see the legs of a robot standing still
CAMERA_FIT = 1.1  # camera distance per metre of the path's extent
CHASE_DIRECTION = (-0.8, -1.0, 0.55)  # following the robot: from its base towards the camera, behind on its right
CHASE_DISTANCE = 2.2  # m
FLOOR_PATH = f"{ROOT}/floor"
FLOOR = (15.0, 0.5, 1.0)  # m: half size, line spacing, length of the drawn pieces
FLOOR_RGBA = Rgba(0.55, 0.55, 0.6, 1.0)
PATH_RGBA = Rgba(0.1, 0.35, 0.95, 1.0)
PATH_CHUNK = 5  # frames per drawn piece of the base path
PATH_LINE = (3.0, 0.005)  # width (pixels) and height above the floor (m)
COMMAND_RGBA = Rgba(0.1, 0.8, 0.2, 1.0)
COMMAND_ARROW = (0.5, 0.15)  # m per m/s of the commanded (v_x, v_y); height of its tail above the base (m)
PUSH_RGBA = Rgba(0.95, 0.1, 0.1, 1.0)
PUSH_ARROW = (0.01, 0.12)  # m per N of the applied force; gap between the arrow's tip and the base (m)


def make_meshcat(host: str = "localhost", port: int | None = None) -> Meshcat:
    """A Meshcat server on host (localhost by default) and port (None: the first free one from 7000)."""
    return Meshcat(MeshcatParams(host=host, port=port))


def _shape(m: mujoco.MjModel, g: int):
    size = m.geom_size[g]
    kind = m.geom_type[g]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return Box(*(2 * size))
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return Sphere(size[0])
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return Capsule(size[0], 2 * size[1])
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return Cylinder(size[0], 2 * size[1])
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return Ellipsoid(*size)
    return None


def _pose(pos: np.ndarray, quat_wxyz: np.ndarray) -> RigidTransform:
    q = np.asarray(quat_wxyz, dtype=float)
    return RigidTransform(RotationMatrix(Quaternion(q / np.linalg.norm(q))), np.asarray(pos, dtype=float))


class MujocoMeshcatVisualizer(LeafSystem):
    """Inputs `state` (37), `command` (COMMAND_SIZE, optional) and `wrench` (6, the pushes, optional).
    Publishes every body's pose, the scene shift that follows the base, the base path, the command arrow
    (v_x, v_y in the heading frame) and the push arrow (while a force acts) every publish_period from t = 0,
    with time_in_recording = t, so a Meshcat recording captures the run. Planes (the MuJoCo floor) are not
    drawn. Geom types other than box/sphere/capsule/cylinder/ellipsoid are skipped."""

    def __init__(self, cfg: Go1Config, meshcat: Meshcat, publish_period: float, prefix: str = "go1"):
        super().__init__()
        self._meshcat = meshcat
        self._m = load_model(cfg)
        self._d = mujoco.MjData(self._m)
        self._root = f"{ROOT}/{prefix}"
        self._period = publish_period
        self._bodies = self._add_geoms()
        for hidden in ("/Grid", "/Axes"):  # they would stay at the followed base
            meshcat.SetProperty(hidden, "visible", False)
        draw_floor(meshcat, FLOOR_PATH, *FLOOR, FLOOR_RGBA)
        self._trail = Trail(meshcat, f"{ROOT}/path", PATH_RGBA, PATH_CHUNK, *PATH_LINE)
        self._command_arrow = Arrow(meshcat, f"{ROOT}/command", COMMAND_RGBA)
        self._push_arrow = Arrow(meshcat, f"{ROOT}/push", PUSH_RGBA)
        self._in = self.DeclareVectorInputPort("state", S.STATE_DIM)
        self._command = self.DeclareVectorInputPort("command", COMMAND_SIZE)
        self._wrench = self.DeclareVectorInputPort("wrench", WRENCH_SIZE)
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._publish)

    def _add_geoms(self) -> dict[int, str]:
        m = self._m
        bodies = {}
        for g in range(m.ngeom):
            shape = _shape(m, g)
            if shape is None:
                if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE:
                    log.warning("meshcat: geom %d of type %d is not drawn", g, m.geom_type[g])
                continue
            b = int(m.geom_bodyid[g])
            body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            rgba = m.mat_rgba[m.geom_matid[g]] if m.geom_matid[g] >= 0 else m.geom_rgba[g]
            path = f"{self._root}/{body}/{name}"
            self._meshcat.SetObject(path, shape, Rgba(*map(float, rgba)))
            self._meshcat.SetTransform(path, _pose(m.geom_pos[g], m.geom_quat[g]))
            bodies[b] = f"{self._root}/{body}"
        return bodies

    def _publish(self, context) -> None:
        m, d = self._m, self._d
        x = self._in.Eval(context)
        d.qpos[:] = x[: S.NQ]
        mujoco.mj_kinematics(m, d)
        # Drake files time_in_recording under frame floor(t * fps): k * period can land on frame k - 1
        # (0.58 * 50 = 28.99...) and frame k goes missing; a quarter frame later is frame k either way.
        frame = round(context.get_time() / self._period)
        t = (frame + 0.25) * self._period
        base = np.asarray(x[S.BASE_POS], dtype=float)
        self._meshcat.SetTransform(ROOT, RigidTransform([-base[0], -base[1], 0.0]), time_in_recording=t)
        for b, path in self._bodies.items():  # xmat is orthonormal: skip RotationMatrix's check
            X = RigidTransform(RotationMatrix.MakeUnchecked(d.xmat[b].reshape(3, 3)), d.xpos[b])
            self._meshcat.SetTransform(path, X, time_in_recording=t)
        self._trail.add(frame, base, t)
        if self._command.HasValue(context):
            v = RotationMatrix.MakeZRotation(float(S.yaw(x))) @ np.array([*self._command.Eval(context)[1:3], 0.0])
            scale, lift = COMMAND_ARROW
            self._command_arrow.set(base + [0.0, 0.0, lift], scale * v, t)
        if self._wrench.HasValue(context):
            scale, gap = PUSH_ARROW
            self._push_arrow.point_at(base, scale * np.asarray(self._wrench.Eval(context)[3:]), gap, t)


def draw_corridor(meshcat: Meshcat, x0: np.ndarray, length: float, width: float) -> None:
    """Two lines on the floor bounding the corridor that starts at x0's base position along its heading."""
    yaw = float(S.yaw(np.asarray(x0)))
    heading, left = np.array([np.cos(yaw), np.sin(yaw), 0.0]), np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    start = np.array([x0[0], x0[1], 0.0])
    line, height = CORRIDOR_LINE
    for side in (-1, 1):
        path = f"{ROOT}/corridor/{'left' if side > 0 else 'right'}"
        meshcat.SetObject(path, Box(length, line, height), CORRIDOR_RGBA)
        center = start + 0.5 * length * heading + side * 0.5 * width * left + np.array([0.0, 0.0, 0.5 * height])
        meshcat.SetTransform(path, RigidTransform(RotationMatrix.MakeZRotation(yaw), center))


def frame_camera(meshcat: Meshcat, positions: np.ndarray) -> None:
    """Aim the camera for the run whose base path is positions (N, 3). Drawn by MujocoMeshcatVisualizer
    (which keeps the base at ROOT's origin): a chase view of the origin at the path's median base height.
    Otherwise (the Drake plant draws itself): the middle of the path, far enough back to see all of it."""
    positions = np.asarray(positions, dtype=float)
    if meshcat.HasPath(FLOOR_PATH):
        target = np.array([0.0, 0.0, float(np.median(positions[:, 2]))])
        direction = np.asarray(CHASE_DIRECTION) / np.linalg.norm(CHASE_DIRECTION)
        meshcat.SetCameraPose(target + CHASE_DISTANCE * direction, target)
        return
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    target = 0.5 * (lo + hi)
    direction = np.asarray(CAMERA_DIRECTION) / np.linalg.norm(CAMERA_DIRECTION)
    distance = max(CAMERA_MIN_DISTANCE, CAMERA_FIT * float(np.linalg.norm(hi - lo)))
    meshcat.SetCameraPose(target + distance * direction, target)


def start_recording(meshcat: Meshcat, publish_period: float, live: bool) -> None:
    """Record SetTransform calls at 1/publish_period fps; `live` also sends them to connected browsers."""
    meshcat.StartRecording(frames_per_second=1.0 / publish_period, set_visualizations_while_recording=live)


def finish_recording(meshcat: Meshcat) -> str:
    """Stop, publish the animation to the server's viewers and return the self-contained replay HTML."""
    meshcat.StopRecording()
    meshcat.PublishRecording()
    return meshcat.StaticHtml()
