"""Losses of 3 training steps on 1 device and on 2 (simulated CPU) devices; prints one JSON line."""

import json

import jax

from dynaflow_drake.benchmark.training import _synthetic_arrays
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow.train import Trainer
from dynaflow_drake.jax_setup import enable_compilation_cache
from dynaflow_drake.robot.config import GO1

enable_compilation_cache()
arrays = _synthetic_arrays(GO1)
config = TrainConfig.from_dict({"method": "dynaflow", "model": "small", "batch_size": 8, "steps": 3})
losses = {}
normalizers = None
for name, devices in (("one", jax.devices()[:1]), ("two", jax.devices()[:2])):
    trainer = Trainer.create(config, arrays, normalizers=normalizers, devices=devices)
    normalizers = (trainer.model.state_norm, trainer.model.cond_norm)
    update = trainer.compiled_step()
    key = jax.random.PRNGKey(config.seed + 1)
    out = []
    for step in range(config.steps):
        trainer.state, m = update(trainer.state, trainer.arrays, jax.random.fold_in(key, step))
        out.append(float(m["loss"]))
    losses[name] = out
print(json.dumps({"devices": jax.device_count(), **losses}))
