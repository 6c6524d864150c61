"""What the replay draws besides the robot: arrows, the base path and a floor grid, all recorded into Meshcat's
animation (SetTransform / SetProperty with time_in_recording; objects themselves are not animated, so a
shape's length is its animated "scale" and its appearance its animated "visible")."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Cylinder, Meshcat, MeshcatCone, Rgba
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

ARROW_RADIUS = 0.012  # m, shaft
ARROW_HEAD = (0.06, 0.03)  # m, head length and radius
MIN_LENGTH = 1e-3  # m: shorter arrows are hidden (a zero scale would be singular)
FLIP = RotationMatrix(RollPitchYaw(np.pi, 0.0, 0.0))  # the cone's apex is its origin, its base at +z


class Arrow:
    """A shaft and a cone under `path`, hidden until set(); set() draws it from tail along vector at time t."""

    def __init__(self, meshcat: Meshcat, path: str, rgba: Rgba):
        self._meshcat, self._path = meshcat, path
        length, radius = ARROW_HEAD
        meshcat.SetObject(f"{path}/shaft", Cylinder(ARROW_RADIUS, 1.0), rgba)
        meshcat.SetObject(f"{path}/head", MeshcatCone(length, radius, radius), rgba)
        meshcat.SetProperty(path, "visible", False)

    def set(self, tail: np.ndarray, vector: np.ndarray, t: float) -> None:
        m, p = self._meshcat, self._path
        length = float(np.linalg.norm(vector))
        shown = length >= MIN_LENGTH
        m.SetProperty(p, "visible", shown, time_in_recording=t)
        if not shown:
            return
        m.SetTransform(p, RigidTransform(RotationMatrix.MakeFromOneVector(vector / length, 2), tail), time_in_recording=t)
        m.SetTransform(f"{p}/shaft", RigidTransform([0.0, 0.0, 0.5 * length]), time_in_recording=t)
        m.SetProperty(f"{p}/shaft/<object>", "scale", [1.0, 1.0, length], time_in_recording=t)
        m.SetTransform(f"{p}/head", RigidTransform(FLIP, [0.0, 0.0, length + ARROW_HEAD[0]]), time_in_recording=t)

    def point_at(self, target: np.ndarray, vector: np.ndarray, gap: float, t: float) -> None:
        """set() with the head's apex `gap` short of target."""
        length = float(np.linalg.norm(vector))
        unit = vector / length if length >= MIN_LENGTH else np.zeros(3)
        self.set(target - (length + ARROW_HEAD[0] + gap) * unit, vector, t)


class Trail:
    """The base path as a polyline on the floor, drawn in pieces of `chunk` frames; each piece appears in the
    animation at the time its last point was reached."""

    def __init__(self, meshcat: Meshcat, path: str, rgba: Rgba, chunk: int, width: float, height: float):
        self._meshcat, self._path, self._rgba = meshcat, path, rgba
        self._chunk, self._width, self._height = chunk, width, height
        self._points: dict[int, np.ndarray] = {}  # frame -> base xy

    def add(self, frame: int, xy: np.ndarray, t: float) -> None:
        self._points[frame] = np.asarray(xy, dtype=float)[:2]
        if frame == 0 or frame % self._chunk:
            return
        piece = [self._points.pop(f) for f in range(frame - self._chunk, frame) if f in self._points] + [self._points[frame]]
        if len(piece) < 2:
            return
        vertices = np.vstack([np.array(piece).T, np.full(len(piece), self._height)])
        path = f"{self._path}/{frame // self._chunk - 1:05d}"
        self._meshcat.SetLine(path, vertices, self._width, self._rgba)
        self._meshcat.SetProperty(path, "visible", False, time_in_recording=0.0)
        self._meshcat.SetProperty(path, "visible", True, time_in_recording=t)


def draw_floor(meshcat: Meshcat, path: str, half_size: float, spacing: float, piece: float, rgba: Rgba) -> None:
    """Grid lines every `spacing` m over [-half_size, half_size]² at z = 0, each cut into pieces of `piece` m
    (a software renderer such as headless Chromium's drops a whole line that passes behind the camera)."""
    ticks = np.arange(-half_size, half_size + 0.5 * spacing, spacing)
    cuts = np.arange(-half_size, half_size + 0.5 * piece, piece)
    across, along = np.repeat(ticks, len(cuts) - 1), np.tile(cuts[:-1], len(ticks))
    zero = np.zeros_like(across)
    start = np.hstack([np.vstack([across, along, zero]), np.vstack([along, across, zero])])
    end = np.hstack([np.vstack([across, along + piece, zero]), np.vstack([along + piece, across, zero])])
    meshcat.SetLineSegments(path, start, end, 1.0, rgba)
