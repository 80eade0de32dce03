"""Run a test's code in a fresh Python process with several XLA host (CPU) devices.

XLA reads ``--xla_force_host_platform_device_count`` when JAX creates its CPU backend, so a
test process that already has one device checks multi-device code in a child process.
"""

import os
import subprocess
import sys


def run_on_host_devices(code: str, count: int = 2, timeout: float = 300) -> None:
    """Run ``code`` (float64, ``count`` CPU devices) and assert that it exits 0 having
    printed ``OK``; the child's stderr tail is the failure message."""
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={count}",
               JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=timeout)
    assert res.returncode == 0 and "OK" in res.stdout, res.stderr[-3000:]
