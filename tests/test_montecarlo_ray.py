"""The Ray backend on a local Ray instance: records identical to the spawn and batched backends whatever the number
of workers, and a run killed mid-way resumes without repeating a trial."""

import contextlib
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="the Ray backend needs the `ray` extra: pip install -e '.[ray]'")

from dynaflow_drake.montecarlo.run import run_montecarlo  # noqa: E402
from dynaflow_drake.montecarlo.runner import RESULTS  # noqa: E402
from dynaflow_drake.robot.config import REPO_ROOT  # noqa: E402

HOLD = (Path(__file__).parent / "data" / "hold_under_pushes.yaml").read_text()
# Strong pushes topple some trials; the payload sweep makes two points per trial (and the batched engine's plant step).
SPEC = """seed: 3
push: {magnitude: [0, 300], start_time: [0.2, 0.4], duration: [0.3, 0.3]}
sweeps:
  payload:
    disturbance: !Payload {com_offset: [!Uniform {min: -0.03, max: 0.03}, !Uniform {min: -0.03, max: 0.03}, 0.0]}
    mass: [0, 4]
"""


def _files(tmp_path):
    (tmp_path / "s.yaml").write_text(HOLD)
    (tmp_path / "mc.yaml").write_text(SPEC)
    return tmp_path / "s.yaml", tmp_path / "mc.yaml"


def _records(out) -> dict:
    """(method, cell, point, trial) -> record without its wall time; no key twice."""
    recs = [json.loads(line) for line in (out / RESULTS).read_text().splitlines()]
    keyed = {(r["method"], r["cell"], r["point"], r["trial"]): {k: v for k, v in r.items() if k != "wall_s"} for r in recs}
    assert len(keyed) == len(recs), "a trial was recorded twice"
    return keyed


def _run(tmp_path, out, trials, **kw):
    scenario, spec = _files(tmp_path)
    return run_montecarlo(scenario, tmp_path / out, spec_path=spec, trials=trials, progress=False, **kw)[0]


def test_ray_with_1_and_2_workers_matches_spawn(tmp_path):
    spawn = _run(tmp_path, "spawn", 6, workers=2)
    one = _run(tmp_path, "ray1", 6, backend="ray", workers=1, chunk=5)
    two = _run(tmp_path, "ray2", 6, backend="ray", workers=2)
    assert _records(tmp_path / "spawn") == _records(tmp_path / "ray1") == _records(tmp_path / "ray2")
    assert spawn["configs"] == one["configs"] == two["configs"] and spawn["curves"] == two["curves"]
    outcomes = [r["survived"] for r in _records(tmp_path / "spawn").values()]
    assert 0 < sum(outcomes) < len(outcomes) == 12


def test_ray_batched_engine_matches_the_batched_backend(tmp_path):
    _run(tmp_path, "batched", 16, backend="batched", chunk=16)
    _run(tmp_path, "ray", 16, backend="ray", engine="batched", workers=2, chunk=16)
    b, r = _records(tmp_path / "batched"), _records(tmp_path / "ray")
    assert b == r and len(b) == 32 and {x["backend"] for x in r.values()} == {"batched"}


def _descendants(pid: int) -> list:
    import psutil

    return psutil.Process(pid).children(recursive=True)


def test_killed_ray_run_resumes_without_repeats(tmp_path):
    scenario, spec = _files(tmp_path)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "dynaflow_drake.cli", "montecarlo", str(scenario), "--spec", str(spec), "--out", str(out),
           "--trials", "16", "--backend", "ray", "--workers", "2", "--chunk", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    family = []
    try:
        deadline = time.monotonic() + 180
        while not ((out / RESULTS).exists() and len((out / RESULTS).read_bytes().splitlines()) >= 2):
            assert proc.poll() is None and time.monotonic() < deadline, "the Ray run ended or stalled before any result"
            time.sleep(0.05)
        family = _descendants(proc.pid)  # the local Ray instance it started
        assert proc.poll() is None, "the run finished before it could be killed"
    finally:
        proc.kill()  # SIGKILL: no clean-up in the driver
        for p in family:
            with contextlib.suppress(Exception):  # already gone
                p.kill()
        proc.wait()
    kept = len((out / RESULTS).read_bytes().splitlines())
    assert 2 <= kept < 32
    _run(tmp_path, "killed", 16, backend="ray", workers=2, chunk=1)
    _run(tmp_path, "reference", 16, workers=2)
    assert _records(out) == _records(tmp_path / "reference")  # every trial once, each as an uninterrupted run has it
