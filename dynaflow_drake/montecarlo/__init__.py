"""Robustness Monte Carlo: seeded disturbances over methods x controller-setting cells x disturbance sweep points.

`spec` reads the Monte Carlo spec (its own YAML file, see docs/montecarlo.md), `runner` keeps results.jsonl
resumable and runs the Drake engine in spawned workers, `batched` runs chunks of trials as JAX/MJX batches,
`ray_backend` runs chunks as Ray tasks, `report` writes summary.json and the figures, `commands` is the
`dynaflow montecarlo` CLI.
"""
