"""`dynaflow benchmark closed-loop`: checkpoints judged by closed-loop behaviour over a grid of cells and seeds.

`grid` defines the cells and their scenarios, `metrics` the per-trial numbers, `run` runs every checkpoint
over the grid (batched or Drake backend) into results.json, `report` writes table.md and speed.png,
`commands` is the CLI.
"""
