"""Controller cores shared by the Drake systems and the batched JAX/MJX backends (pure numpy, no pydrake)."""
