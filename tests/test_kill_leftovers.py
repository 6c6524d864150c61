"""What a kill -9 leaves is cleaned by the next run: the temporary file of an interrupted atomic write, and shards of a
checkpoint whose manifest was never written (benchmarks/kill_resume.py kills real runs at each write and resumes them)."""

import json

import numpy as np

from dynaflow_drake.flow.checkpoint import MANIFEST, load_checkpoint, save_checkpoint
from dynaflow_drake.io import remove_temporaries, write_bytes_atomic

META = {"train_config": {}, "conventions": {}, "model_hash": "x", "state_normalizer": {}, "cond_normalizer": {}}


def test_the_next_save_removes_a_killed_saves_leftovers(tmp_path):
    save_checkpoint(tmp_path, {**META, "step": 2}, {"w": np.ones(3, np.float32)})
    (tmp_path / ".weights.msgpack.00000004.000.abc123.tmp").write_bytes(b"half")  # killed mid-write of step 4
    (tmp_path / "weights.msgpack.00000004.000").write_bytes(b"shard")  # written, but the manifest never was
    assert load_checkpoint(tmp_path).meta["step"] == 2  # the last whole checkpoint still loads
    save_checkpoint(tmp_path, {**META, "step": 6}, {"w": np.zeros(3, np.float32)})
    assert sorted(p.name for p in tmp_path.iterdir()) == [MANIFEST, "weights.msgpack.00000006.000"]
    assert json.loads((tmp_path / MANIFEST).read_text())["step"] == 6


def test_remove_temporaries_takes_only_those_of_the_named_target(tmp_path):
    write_bytes_atomic(tmp_path / "data.npz", b"whole")
    for name in (".data.npz.x1.tmp", ".other.npz.x2.tmp", "data.npz.tmp"):
        (tmp_path / name).write_bytes(b"")
    assert [p.name for p in remove_temporaries(tmp_path, "data.npz")] == [".data.npz.x1.tmp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.npz.x2.tmp", "data.npz", "data.npz.tmp"]
