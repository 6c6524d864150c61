"""`dynaflow mocap demo`: the chain, the closed loop and the before/after comparison from a clip's first state (with
a given checkpoint; the training step is `dynaflow train`'s), and its one-line refusals before anything is written."""

import json

import numpy as np
import pytest

from dynaflow_drake.cli import main
from dynaflow_drake.data.dataset import Dataset, make_meta, save_dataset
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow.train import Trainer


def _checkpoint(arrays, path, scale):
    trainer = Trainer.create(TrainConfig.from_dict({"model": "small", "batch_size": 8, "steps": 1, "action_scale": scale}),
                             arrays, robot=TrainConfig.from_dict({"action_scale": scale}).robot())
    trainer.save(path, "synthetic")
    return path


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory, home, cfg):
    """A folder holding a 10-frame 'clip' (the home pose moving forward at 1 m/s) as the demo's gallop.npz."""
    out = tmp_path_factory.mktemp("demo")
    states = np.tile(home, (1, 10, 1))
    states[..., 0] = np.arange(10) * 0.02
    states[..., 19] = 1.0
    meta = make_meta(cfg, seed=0, source="test", expert="none", precision="none", created_at="2020-01-01T00:00:00+00:00")
    save_dataset(out / "gallop.npz", Dataset(states.astype(np.float32), np.tile([1.0, 0.0, 0.0], (1, 10, 1)).astype(np.float32),
                                             np.full((1, 10), 2, np.int32), None, meta))
    return out


def test_demo_chains_runs_and_compares(clip_dir, arrays, tmp_path, capsys):
    ck = _checkpoint(arrays, tmp_path / "dynaflow", "gallop")
    assert main(["mocap", "demo", str(tmp_path / "not_needed.txt"), "--out", str(clip_dir), "--checkpoint", str(ck),
                 "--seconds", "0.1", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "| chain |" in out and "| closed_loop |" in out
    summary = json.loads((clip_dir / "compare.json").read_text())
    assert list(summary) == ["clip", "chain", "closed_loop"]
    assert summary["chain"]["n_steps"] == 10 + 1  # one action per clip frame, and the state after the last
    assert summary["closed_loop"]["duration_s"] == pytest.approx(0.1)
    assert (clip_dir / "before_after.png").read_bytes().startswith(b"\x89PNG")
    assert set(json.loads((clip_dir / "timing.json").read_text())) == {"retarget", "chain", "closed_loop", "compare"}


def test_demo_without_a_marker_file_writes_nothing(tmp_path, capsys):
    assert main(["mocap", "demo", str(tmp_path / "none.txt"), "--out", str(tmp_path / "out")]) == 2
    assert "none.txt: marker file not found" in capsys.readouterr().err and not (tmp_path / "out").exists()


@pytest.mark.parametrize("args, message", [
    (["--seconds", "0"], "--seconds: expected a positive duration"),
    (["--steps", "0"], "--steps: expected >= 1"),
    (["--config", "small"], "--config small: action scale"),
    (["--checkpoint", "DEFAULT_SCALE"], "action scale [0.3, 0.5"),
])
def test_demo_refuses_bad_input_before_writing(clip_dir, arrays, tmp_path, capsys, args, message):
    out = tmp_path / "out"
    out.mkdir()
    (out / "gallop.npz").write_bytes((clip_dir / "gallop.npz").read_bytes())
    if "DEFAULT_SCALE" in args:
        args = ["--checkpoint", str(_checkpoint(arrays, tmp_path / "default", "default"))]
    assert main(["mocap", "demo", str(tmp_path / "none.txt"), "--out", str(out)] + args) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert [p.name for p in out.iterdir()] == ["gallop.npz"]


def test_demo_default_config_trains_for_the_gallop_scenario(clip_dir):
    from dynaflow_drake.benchmark.mocap_demo import check_demo

    check_demo(clip_dir / "not_needed.txt", clip_dir, "gallop", None, 154, 10.0, None)  # no refusal: the preset's scale is the scenario's
