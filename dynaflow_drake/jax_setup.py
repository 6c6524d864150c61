"""Process-wide JAX settings: the persistent compilation cache (MJX compiles are slow on CPU), CPU devices."""

from __future__ import annotations

import os
from pathlib import Path

import jax

from dynaflow_drake.errors import UserInputError

_done = False


def enable_compilation_cache() -> Path:
    """Turn on JAX's persistent cache (dir: $DYNAFLOW_JAX_CACHE or ~/.cache/dynaflow_drake/jax); idempotent."""
    global _done
    path = Path(os.environ.get("DYNAFLOW_JAX_CACHE", Path.home() / ".cache" / "dynaflow_drake" / "jax"))
    if not _done:
        path.mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", str(path))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
        _done = True
    return path


def use_cpu_devices(n: int) -> int:
    """Split the host CPU into n JAX devices (before JAX's backend starts), so that `dynaflow train` shards its batch
    over them and runs them in parallel: on a 2-core CPU, 2 devices train about twice as many windows per second
    (docs/training.md). Returns the number of local devices; a no-op on an accelerator."""
    if n < 1:
        raise UserInputError(f"--cpu-devices: expected >= 1, got {n}")
    flag = f"--xla_force_host_platform_device_count={n}"
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if not f.startswith("--xla_force_host_platform_device_count")]
    os.environ["XLA_FLAGS"] = " ".join([*flags, flag])
    if jax.default_backend() == "cpu" and jax.local_device_count() != n:
        raise UserInputError(f"--cpu-devices {n}: JAX started before the flag could apply ({jax.local_device_count()} devices)")
    return jax.local_device_count()
