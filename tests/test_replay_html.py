"""The replay HTML: opened from file:// in headless Chromium at the end of a trot, the camera has followed the
robot (it is in the middle of the view), and the base path and the command arrow are drawn; the recorded
animation shows the push arrow exactly while the push acts and moves the scene by minus the base position."""

import base64
import re
import shutil
import subprocess
import tempfile

import msgpack
import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.robot.config import REPO_ROOT
from dynaflow_drake.composition.station import build_diagram
from dynaflow_drake.composition import runner
from dynaflow_drake.systems.visualization import PUSH_ARROW, ROOT, make_meshcat

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="needs Debian `chromium` (.ci/run: apt-get install -y chromium)")
SIZE = (800, 600)
CHANGED = 40 / 255  # a pixel differs between two screenshots when a channel differs by more than this
MIN_ROBOT_PIXELS = 0.005  # fraction of the view; the trotting Go1 covers about 2 % in the chase view
CENTRE_TOLERANCE = 0.15  # the robot's pixel centroid within this fraction of the view from its centre
MIN_OVERLAY_PIXELS = 300  # path (blue) and command arrow (green) pixels at the end of the run


def _screenshot(html_path, png_path, budget_ms):
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                        "--disable-background-networking", "--disable-component-update", "--disable-sync",
                        "--use-angle=swiftshader", f"--user-data-dir={profile}", f"--screenshot={png_path}",
                        f"--window-size={SIZE[0]},{SIZE[1]}", f"--virtual-time-budget={budget_ms}", f"file://{html_path}"],
                       capture_output=True, timeout=180, check=True)
    from PIL import Image

    return np.asarray(Image.open(png_path).convert("RGB"), dtype=float) / 255


def _tracks(html: str) -> tuple[float, dict]:
    """(fps, {path: {track name: {frame: value}}}) of the animation in a StaticHtml page."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    (anim,) = [m for m in map(msgpack.unpackb, map(base64.b64decode, blobs)) if m["type"] == "set_animation"]
    fps = {a["clip"]["fps"] for a in anim["animations"]}
    assert len(fps) == 1
    return fps.pop(), {a["path"]: {t["name"]: {k["time"]: k["value"] for k in t["keys"]} for t in a["clip"]["tracks"]}
                       for a in anim["animations"]}


def _dominant(image, channel):
    others = np.delete(image, channel, axis=2)
    return (image[..., channel] > others.max(axis=2) + 0.25).sum()


@needs_chromium
def test_replay_follows_the_trot_to_its_end_with_path_and_command(tmp_path):
    duration = 3.0
    scenario = sc.load_scenario(REPO_ROOT / "scenarios" / "trot_closed_loop.yaml", overrides=[f"duration={duration}"])
    built = build_diagram(scenario, meshcat=make_meshcat(), progress=False)
    result = runner.simulate(built, progress=False)
    _, X = result.states()
    assert X[-1, 0] - X[0, 0] > 1.0  # it walked well out of a camera fixed at the start
    replay, no_robot = tmp_path / "replay.html", tmp_path / "no_robot.html"
    replay.write_text(result.html)
    built.meshcat.SetProperty(f"{ROOT}/go1", "visible", False)  # the same replay without the robot
    no_robot.write_text(built.meshcat.StaticHtml())
    budget = int(1000 * (duration + 7))  # the animation plays once and stays at its last frame
    full, hidden = (_screenshot(p, tmp_path / f"{p.stem}.png", budget) for p in (replay, no_robot))
    assert full.shape == hidden.shape == (SIZE[1], SIZE[0], 3) and full.std() > 0.02
    robot = (np.abs(full - hidden) > CHANGED).any(axis=2)
    assert robot.mean() > MIN_ROBOT_PIXELS, f"only {robot.mean():.4f} of the pixels show the robot"
    rows, cols = np.nonzero(robot)
    centre = np.array([rows.mean() / SIZE[1], cols.mean() / SIZE[0]])
    assert np.abs(centre - 0.5).max() < CENTRE_TOLERANCE, f"robot centroid at {centre} of the view"
    assert 0.05 * SIZE[1] < rows.min() < rows.max() < 0.95 * SIZE[1] and 0.05 * SIZE[0] < cols.min() < cols.max() < 0.95 * SIZE[0]
    # the whole path is shown only once the animation reached its end (each piece appears when walked)
    assert _dominant(full, 2) > MIN_OVERLAY_PIXELS and _dominant(full, 1) > MIN_OVERLAY_PIXELS


def test_push_arrow_shows_while_the_push_acts_and_the_scene_follows_the_base():
    push = "disturbances:\n- !Push {start_time: 0.2, duration: 0.2, magnitude: 60.0, direction_deg: 90.0}\n"
    scenario = sc.load_scenario(REPO_ROOT / "scenarios" / "stand.yaml", scenario_text=push, overrides=["duration=0.6"])
    built = build_diagram(scenario, meshcat=make_meshcat(), progress=False)
    result = runner.simulate(built, progress=False)
    fps, tracks = _tracks(result.html)
    assert fps * built.cfg.control_dt == pytest.approx(1.0)  # frame k is control tick k
    shown = tracks[f"{ROOT}/push"][".visible"]
    assert sorted(k for k, v in shown.items() if v) == list(range(10, 20)) and len(shown) == 31
    scale = tracks[f"{ROOT}/push/shaft/<object>"][".scale"]
    assert scale[15] == pytest.approx([1.0, 1.0, PUSH_ARROW[0] * 60.0])
    x, y, z, w = tracks[f"{ROOT}/push"][".quaternion"][15]
    assert Quaternion(w, x, y, z).rotation()[:, 2] == pytest.approx([0.0, 1.0, 0.0], abs=1e-9)  # along the push, +y
    assert not any(tracks[f"{ROOT}/command"][".visible"].values())  # standing: zero command, no arrow
    _, X = result.states()
    follow = tracks[ROOT][".position"]
    assert sorted(follow) == list(range(31))
    assert np.array([follow[k] for k in range(31)]) == pytest.approx(np.c_[-X[:31, :2], np.zeros(31)], abs=1e-9)
    assert np.abs(X[30, 1] - X[0, 1]) > 1e-3  # the push moved the base, and the scene with it
