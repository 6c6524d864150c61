"""Recovery data and its use: the phase score, the expert's continuation from foreign states, mixing a second
dataset into training batches, and the coverage of given states by a dataset."""

import jax
import numpy as np
import pytest

from dynaflow_drake.data.coverage import coverage_report, features, nearest_distances, read_states
from dynaflow_drake.data.recovery import FALL_SCORE, continue_with_expert, phase_scores
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow import batches
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.robot import state as S


def _walking(home, vx, n=5):
    x = np.tile(home, (n, 1))
    x[:, 19] = vx  # the keyframe is level to within a milliradian: body v_x = world v_x
    return x[None]


def test_phase_score_prefers_tracking_and_rejects_falls(home):
    commands = np.tile([1.0, 0.0, 0.0], (1, 5, 1))
    on, off = _walking(home, 1.0), _walking(home, 0.2)
    fallen = on.copy()
    fallen[0, 3, 2] = 0.05
    s = phase_scores(np.concatenate([on, off, fallen]), np.repeat(commands, 3, 0), 0.2, 0.5)
    assert s[0] == pytest.approx(0.0, abs=1e-5) and s[1] == pytest.approx(0.64, abs=1e-3) and s[2] == FALL_SCORE


@pytest.mark.slow
def test_expert_continues_from_a_mid_stride_state_and_keeps_it(cfg, mid_stride):
    from dynaflow_drake.data.generation_spec import resolve_expert
    from dynaflow_drake.expert import get_expert

    expert = get_expert(resolve_expert("ppo"), cfg)
    steps = 50
    commands = np.tile([0.5, 0.0, 0.0], (2, steps, 1)).astype(np.float32)
    out = continue_with_expert(expert, cfg, np.stack([mid_stride] * 2), np.zeros((2, 12)), commands,
                               np.zeros((2, steps), np.int32), phases=4, probe_steps=10, batch=8)
    assert out["kept"].all() and out["states"].shape == (2, steps, 37) and out["actions"].shape == (2, steps, 12)
    np.testing.assert_array_equal(out["states"][:, 0], np.stack([mid_stride] * 2).astype(np.float32))
    assert set(out["phase"]) <= {0.0, 0.25, 0.5, 0.75}
    assert S.body_linear_velocity(out["states"][:, -10:])[..., 0].mean() > 0.2  # walking forward by the end


def test_mixed_batches_take_their_share_from_the_second_dataset(arrays):
    mix = jax.tree_util.tree_map(lambda a: a + 0, dict(arrays))
    mix["commands"] = mix["commands"] + 7.0  # mark the second dataset's windows
    both = {**arrays, "mix": mix}
    batch = batches.sample_windows(both, jax.random.PRNGKey(0), 64, 16, mix_windows=16)
    marked = np.asarray(batch["cond"][:, -3]) > 6.0
    assert marked.sum() == 16 and marked[-16:].all()
    plain = batches.sample_windows(both, jax.random.PRNGKey(0), 64, 16)
    assert not (np.asarray(plain["cond"][:, -3]) > 6.0).any()
    assert TrainConfig.from_dict({"batch_size": 64, "mix_fraction": 0.25}).mix_windows == 16
    with pytest.raises(UserInputError, match="mix_fraction"):
        TrainConfig.from_dict({"mix_fraction": 1.0})


def test_train_refuses_mix_without_fraction(random_action_dataset, tmp_path):
    from dynaflow_drake.flow.train import train

    path, _ = random_action_dataset
    with pytest.raises(UserInputError, match="--mix and mix_fraction go together"):
        train(path, TrainConfig.from_dict({"model": "small", "batch_size": 8, "steps": 1}), tmp_path / "r", mix=path)


def test_coverage_is_zero_on_the_data_and_grows_away_from_it(random_action_dataset, home, tmp_path):
    _, ds = random_action_dataset
    inside = ds.states[:2, ::7].reshape(-1, 37)
    np.testing.assert_allclose(nearest_distances(ds.states, inside), 0.0, atol=1e-6)
    far = np.tile(home, (3, 1))
    far[:, S.JOINT_VEL] += [[1.0], [5.0], [20.0]]
    d = nearest_distances(ds.states, far)
    assert 0 < d[0] < d[1] < d[2]
    moved = inside.copy()
    moved[:, :2] += 3.0  # floor position and heading do not matter
    np.testing.assert_allclose(features(moved), features(inside))
    r = coverage_report(ds.states, np.concatenate([inside, far]))
    assert r["queries"] == len(inside) + 3 and r["p50"] == pytest.approx(0.0, abs=1e-6)
    np.savez(tmp_path / "bad.npz", state=inside)
    with pytest.raises(UserInputError, match="expected an array 'states'"):
        read_states(tmp_path / "bad.npz")


def test_draw_ticks_takes_the_last_seconds_before_a_fall_only_where_asked():
    from dynaflow_drake.benchmark.recovery import draw_ticks

    rng = np.random.default_rng(0)
    fell = np.zeros(100, bool)
    fell[80:] = True  # first failed tick 80
    stayed = np.zeros(100, bool)
    uniform = draw_ticks(rng, fell, 400, first=25)
    assert uniform.min() == 25 and uniform.max() == 79
    near = draw_ticks(rng, fell, 400, first=25, before_fall=10)
    assert near.min() == 70 and near.max() == 79
    assert draw_ticks(rng, stayed, 400, first=25, before_fall=10).min() == 25  # no fall: the whole run
    assert draw_ticks(rng, stayed, 400, first=25, before_fall=10).max() == 99
    assert draw_ticks(rng, fell, 400, first=75, before_fall=30).min() == 75  # never before `first`
    early = np.zeros(100, bool)
    early[20:] = True
    assert draw_ticks(rng, early, 4, first=25, before_fall=10) is None  # fell before `first`


def test_recovery_data_refuses_a_non_positive_before_fall(tmp_path, capsys):
    from dynaflow_drake.cli import main

    rc = main(["benchmark", "recovery-data", "--checkpoint", "models/checkpoints/dynaflow_go1", "--out",
               str(tmp_path / "r"), "--before-fall", "-1"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.splitlines() == ["dynaflow: error: --before-fall: expected seconds > 0, got -1.0"]
    assert not (tmp_path / "r").exists()
