"""Sim2sim: the same controllers on the MuJoCo and the Drake Go1 (closed-loop metrics, one-step gap, figure)."""
