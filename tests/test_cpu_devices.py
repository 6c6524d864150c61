"""--cpu-devices: the host CPU split into JAX devices before the backend starts, and a clear error after."""

import os
import subprocess
import sys

import jax
import pytest

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.jax_setup import use_cpu_devices


def test_a_fresh_process_gets_the_devices_asked_for():
    code = "from dynaflow_drake.jax_setup import use_cpu_devices; print(use_cpu_devices(3))"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "3"


def test_too_late_or_too_few_is_a_user_error(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))  # restored afterwards, for later subprocesses
    jax.devices()  # the backend of this process is running
    with pytest.raises(UserInputError, match="JAX started before the flag could apply"):
        use_cpu_devices(jax.local_device_count() + 1)
    with pytest.raises(UserInputError, match="expected >= 1"):
        use_cpu_devices(0)
