"""A short description of the machine a figure was measured on."""

from __future__ import annotations

import os
import platform


def machine_info() -> dict:
    """CPU, core count and JAX backend/devices, for benchmark output."""
    import jax  # JAX: only when called (a utility importable anywhere, even where JAX is not)

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    devices = jax.devices()
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "jax_backend": jax.default_backend(),
        "devices": [getattr(d, "device_kind", str(d)) for d in devices],
        "jax": jax.__version__,
        "python": platform.python_version(),
    }
