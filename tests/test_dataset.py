"""Dataset format: round trip, hash, schema errors that name the problem, chunk directories, the converter."""

import dataclasses
import json

import numpy as np
import pytest

from dynaflow_drake import cli
from dynaflow_drake.data.convert import convert_npz
from dynaflow_drake.data.dataset import (Dataset, chunk_name, dataset_hash, load_dataset, make_meta, npz_bytes, save_dataset,
                                         write_manifest)
from dynaflow_drake.data.metrics import heading_velocity
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import write_bytes_atomic

N, T = 3, 20


def _dataset(home, cfg, actions=True, n=N) -> Dataset:
    rng = np.random.default_rng(0)
    states = (np.tile(home, (n, T, 1)) + rng.normal(0, 0.01, (n, T, 37))).astype(np.float32)
    meta = make_meta(cfg, seed=1, source="test", expert="none", precision="float32", created_at="2020-01-01T00:00:00+00:00")
    return Dataset(states, rng.uniform(-1, 1, (n, T, 3)).astype(np.float32), np.zeros((n, T), np.int32),
                   rng.uniform(-1, 1, (n, T, 12)).astype(np.float32) if actions else None, meta)


@pytest.fixture
def ds(home, cfg):
    return _dataset(home, cfg)


def _write_raw(path, arrays: dict, meta: dict | None):
    if meta is not None:
        arrays = {**arrays, "meta": np.array([json.dumps(meta)])}
    write_bytes_atomic(path, npz_bytes(arrays))


def test_round_trip_preserves_arrays_and_meta_and_loads_without_pickle(ds, cfg, tmp_path):
    path = tmp_path / "d.npz"
    save_dataset(path, ds)
    with np.load(path, allow_pickle=False) as z:
        assert sorted(z.files) == ["actions", "commands", "gait", "meta", "states"]
    back = load_dataset(path, cfg)
    for k, a in ds.arrays().items():
        assert np.array_equal(getattr(back, k), a) and getattr(back, k).dtype == a.dtype
    assert back.meta == json.loads(json.dumps(ds.meta))
    assert dataset_hash(path) == dataset_hash(ds) == dataset_hash(back)


def test_state_only_dataset_round_trips(home, cfg, tmp_path):
    ds = _dataset(home, cfg, actions=False)
    save_dataset(tmp_path / "s.npz", ds)
    assert load_dataset(tmp_path / "s.npz", cfg).actions is None


def test_hash_changes_with_any_array_value(ds):
    h = dataset_hash(ds)
    ds.actions[0, 0, 0] += 1e-3
    assert dataset_hash(ds) != h


def _bad(ds, cfg, kind):
    a = dict(ds.arrays())
    meta = dict(ds.meta)
    if kind == "missing_states":
        a.pop("states")
    elif kind == "missing_commands":
        a.pop("commands")
    elif kind == "state_dim":
        a["states"] = a["states"][..., :36]
    elif kind == "action_steps":
        a["actions"] = a["actions"][:, :-1]
    elif kind == "dtype":
        a["states"] = a["states"].astype(np.float64)
    elif kind == "gait_range":
        a["gait"] = np.full_like(a["gait"], 7)
    elif kind == "nan":
        a["states"] = a["states"].copy()
        a["states"][1, 3, 5] = np.nan
    elif kind == "unknown_array":
        a["rewards"] = np.zeros((N, T), np.float32)
    elif kind == "missing_meta_key":
        meta.pop("model_hash")
    elif kind == "format_version":
        meta["format_version"] = 99
    elif kind == "conventions":
        meta["conventions"] = dataclasses.replace(cfg, kp=20.0).to_dict()
    elif kind == "model_hash":
        meta["model_hash"] = "0" * 64
    return a, meta


@pytest.mark.parametrize("kind,match", [
    ("missing_states", r"missing array 'states' \(expected shape \(N, T, 37\) float32\)"),
    ("missing_commands", r"missing array 'commands'"),
    ("state_dim", r"states: expected shape \(3, 20, 37\), got \(3, 20, 36\)"),
    ("action_steps", r"actions: expected shape \(3, 20, 12\), got \(3, 19, 12\)"),
    ("dtype", r"states: expected dtype float32, got float64"),
    ("gait_range", r"gait: expected ids in \[0, 2\]"),
    ("nan", r"states: non-finite values in trajectories \[1\]"),
    ("unknown_array", r"unexpected array\(s\) \['rewards'\]"),
    ("missing_meta_key", r"meta: missing key\(s\) \['model_hash'\]"),
    ("format_version", r"meta.format_version: expected 1, got 99"),
    ("conventions", r"meta.conventions differ from the robot config in \['kp'\]: kp is 20.0 in the data, 40.0 in the config"),
    ("model_hash", r"meta.model_hash: expected [0-9a-f]{12}…"),
])
def test_schema_errors_name_the_file_and_the_problem(ds, cfg, tmp_path, kind, match):
    path = tmp_path / f"{kind}.npz"
    _write_raw(path, *_bad(ds, cfg, kind))
    with pytest.raises(UserInputError, match=match) as e:
        load_dataset(path, cfg)
    assert str(e.value).startswith(str(path)) and "\n" not in str(e.value)


def test_check_model_false_loads_data_made_for_another_model(ds, cfg, tmp_path):
    path = tmp_path / "other.npz"
    _write_raw(path, *_bad(ds, cfg, "model_hash"))
    assert load_dataset(path, cfg, check_model=False).n_trajectories == N


def test_missing_and_corrupt_files(tmp_path, cfg):
    with pytest.raises(UserInputError, match="no such dataset file"):
        load_dataset(tmp_path / "nope.npz", cfg)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(UserInputError, match=r"junk.npz: not a .npz dataset \(a .npz is a zip archive of numpy arrays; "
                                             r"this file starts with b'not '\)$"):
        load_dataset(tmp_path / "junk.npz", cfg)
    (tmp_path / "cut.npz").write_bytes(npz_bytes({"states": np.zeros((1, 2, 37), np.float32)})[:60])
    with pytest.raises(UserInputError, match=r"cut.npz: not a readable .npz dataset \(File is not a zip file\)"):
        load_dataset(tmp_path / "cut.npz", cfg)
    np.savez(tmp_path / "objects.npz", states=np.array([{"x": 1}], dtype=object))
    with pytest.raises(UserInputError, match=r"objects.npz: an array holds Python objects \(pickled data\), which are never loaded"):
        load_dataset(tmp_path / "objects.npz", cfg)
    write_bytes_atomic(tmp_path / "nometa.npz", npz_bytes({"states": np.zeros((1, 2, 37), np.float32)}))
    with pytest.raises(UserInputError, match="missing array 'meta'"):
        load_dataset(tmp_path / "nometa.npz", cfg)


def test_save_refuses_non_npz_names_and_bad_arrays(ds, tmp_path):
    with pytest.raises(UserInputError, match="expected a .npz file name"):
        save_dataset(tmp_path / "d.h5", ds)
    ds.states = ds.states[..., :30]
    with pytest.raises(UserInputError, match="states: expected shape"):
        save_dataset(tmp_path / "d.npz", ds)
    assert not (tmp_path / "d.npz").exists()


def test_chunk_directory_loads_as_the_concatenation(home, cfg, tmp_path):
    ds = _dataset(home, cfg, n=5)
    parts = [(0, 2), (2, 5)]
    for i, (a, b) in enumerate(parts):
        write_bytes_atomic(tmp_path / chunk_name(i), npz_bytes(ds.subset(np.arange(a, b)).arrays()))
    manifest = {"meta": ds.meta, "n_trajectories": 5, "n_steps": T, "complete": False,
                "chunks": [{"index": i, "file": chunk_name(i), "trajectories": list(p)} for i, p in enumerate(parts)]}
    write_manifest(tmp_path, manifest)
    with pytest.raises(UserInputError, match="incomplete"):
        load_dataset(tmp_path, cfg)
    write_manifest(tmp_path, {**manifest, "complete": True})
    back = load_dataset(tmp_path, cfg)
    assert dataset_hash(back) == dataset_hash(ds)
    write_manifest(tmp_path, {**manifest, "complete": True, "n_trajectories": 6})
    with pytest.raises(UserInputError, match="n_trajectories is 6 but the chunks hold 5"):
        load_dataset(tmp_path, cfg)


def test_convert_plain_states_file(home, cfg, tmp_path):
    rng = np.random.default_rng(2)
    states = np.tile(home, (T, 1)) + rng.normal(0, 0.01, (T, 37))
    states[:, 19] = 0.7  # walking forward in the world x direction, facing x
    np.savez(tmp_path / "mine.npz", qpos_qvel=states)
    ds = convert_npz(tmp_path / "mine.npz", tmp_path / "out.npz", cfg, gait="gallop", states_key="qpos_qvel", command="mean")
    back = load_dataset(tmp_path / "out.npz", cfg)
    assert back.states.shape == (1, T, 37) and back.states.dtype == np.float32 and back.actions is None
    assert (back.gait == 2).all()
    np.testing.assert_allclose(back.commands[0, :, 0], heading_velocity(states)[:, 0].mean(), rtol=1e-5)
    assert back.meta["commands_from"].startswith("mean heading-frame velocity")
    assert ds.meta["expert"] == "none"


def test_convert_with_actions_and_constant_command(home, cfg, tmp_path):
    np.savez(tmp_path / "sa.npz", states=np.tile(home, (2, T, 1)), actions=np.zeros((2, T, 12)), gait=np.array([0, 1]))
    convert_npz(tmp_path / "sa.npz", tmp_path / "out.npz", cfg, command=(0.5, 0.0, 0.1))
    back = load_dataset(tmp_path / "out.npz", cfg)
    assert back.actions.shape == (2, T, 12) and back.gait[:, 0].tolist() == [0, 1]
    np.testing.assert_allclose(back.commands, np.broadcast_to([0.5, 0.0, 0.1], (2, T, 3)), rtol=1e-6)


@pytest.mark.parametrize("arrays,kwargs,match", [
    ({"x": np.zeros((T, 37))}, {"gait": "trot"}, r"no array 'states' \(have \['x'\]\)"),
    ({"states": np.zeros((T, 36))}, {"gait": "trot"}, r"states: expected a numeric array of shape \(N, T, 37\) or \(T, 37\), got float64 \(20, 36\)"),
    ({"states": np.zeros((T, 37))}, {}, r"no 'gait' array; pass --gait"),
    ({"states": np.zeros((T, 37))}, {"gait": "pace"}, r"gait: expected one of \['trot', 'bound', 'gallop'\], got 'pace'"),
    ({"states": np.zeros((2, T, 37)), "actions": np.zeros((2, T - 1, 12))}, {"gait": "trot"}, r"actions: expected shape \(2, 20, 12\)"),
])
def test_convert_errors(tmp_path, cfg, arrays, kwargs, match):
    np.savez(tmp_path / "in.npz", **arrays)
    with pytest.raises(UserInputError, match=match):
        convert_npz(tmp_path / "in.npz", tmp_path / "out.npz", cfg, **kwargs)
    assert not (tmp_path / "out.npz").exists()


def test_cli_convert_and_its_one_line_error(home, tmp_path, capsys):
    np.savez(tmp_path / "in.npz", states=np.tile(home, (T, 1)))
    assert cli.main(["data", "convert", str(tmp_path / "in.npz"), "--out", str(tmp_path / "o.npz"), "--gait", "bound",
                     "--command", "mean"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert cli.main(["data", "convert", str(tmp_path / "in.npz"), "--out", str(tmp_path / "o2.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dynaflow: error:") and "--gait" in err and "\n" not in err


def test_command_gap_on_a_hand_case(home):
    """Base yawed by 90°: world velocity (0, 1, 0) is body v_x = 1; body ω_z = 0.5. Windows are t = 0 … T−H−1."""
    from dynaflow_drake.data.command_gap import body_velocity, command_gap, informative_fraction

    x = np.tile(home, (1, 6, 1))
    x[..., 3:7] = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]
    x[..., 19:22] = [0.0, 1.0, 0.0]
    x[..., 24] = 0.5
    np.testing.assert_allclose(body_velocity(x)[0, 0], [1.0, 0.0, 0.5], atol=1e-12)
    commands = np.tile([1.0, 0.0, 0.5], (1, 6, 1))
    commands[0, 1] = [1.15, 0.1, 0.4]  # within 0.2 in every component
    commands[0, 2] = [1.0, 0.0, 0.8]  # omega_z off by 0.3
    commands[0, 3] = [0.5, 0.0, 0.5]  # v_x off by 0.5
    commands[0, 4] = [0.0, 0.0, 0.0]  # the last start for H = 1 is t = 4; t = 5 has no window
    np.testing.assert_allclose(command_gap(x, commands, 1)[0], [0.0, 0.15, 0.3, 0.5, 1.0], atol=1e-9)
    assert informative_fraction(x, commands, 1) == pytest.approx(3 / 5)
    assert informative_fraction(x, commands, 3) == pytest.approx(1 / 3)
    assert np.isnan(informative_fraction(x, commands, 6))
