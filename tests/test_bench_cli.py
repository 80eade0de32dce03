"""``vntsmc bench``: host devices, result keys, and float32 end to end.

Each run is a fresh ``vntsmc`` process (the host-device flag must be set before JAX creates
its CPU backend).  The float32 run is compared with the float64 run on the same realizations
at a 0.05 s horizon (100 samples), inside the deterministic window of the paper's AVNTSMC
loop: measured relative differences of the streamed metrics there are at most 2e-6 (1.5e-7
for this loss).  Past the window the loop is chaotic at round-off level and the two
precisions differ like two realizations (8 % at 0.5 s, 40 % at 2 s per run).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

#: Keys of every result (``grad_*``, ``value_and_grad_s`` only without ``--no-grad``).
KEYS = {"batch", "steps", "dtype", "devices", "compile_s", "compile_warm_s",
        "compile_warm_from_cache", "compile_warm_trace_s", "forward_s",
        "forward_realization_steps_per_s",
        "numpy_realization_steps_per_s", "speedup_vs_numpy", "forward_peak_bytes",
        "metrics_dtype", "recompiled", "loss"}
GRAD_KEYS = {"grad_compile_s", "grad_compile_warm_s", "grad_compile_warm_from_cache",
             "grad_compile_warm_trace_s", "value_and_grad_s", "grad_over_forward", "grad_peak_bytes"}
HORIZON = "0.05"
FLOAT32_RTOL = 2e-5


def _bench(tmp_path, *extra, batch=("3", "2")):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    code = "import sys; from vntsmc_cli import main; sys.exit(main(sys.argv[1:]))"
    cmd = [sys.executable, "-c", code, "bench", "--batch", *batch, "--horizon", HORIZON,
           "--json", "--out", str(tmp_path), *extra]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, check=True)
    return [json.loads(line) for line in out.stdout.splitlines()]


@pytest.fixture(scope="module")
def float64_two_devices(tmp_path_factory):
    return _bench(tmp_path_factory.mktemp("b64"), "--host-devices", "2", "--no-grad")


def test_bench_uses_requested_host_devices(tmp_path, float64_two_devices):
    two = float64_two_devices
    one = _bench(tmp_path, "--host-devices", "1", "--no-grad", batch=("3",))
    assert [r["devices"] for r in two] == [2, 2] and [r["devices"] for r in one] == [1]
    for r, batch in zip(two + one, [3, 2, 3], strict=True):
        assert set(r) == KEYS, set(r) ^ KEYS
        assert r["batch"] == batch and r["steps"] == 100 and r["dtype"] == "float64"
        assert r["metrics_dtype"] == "float64"
        assert r["forward_realization_steps_per_s"] > 0 and not r["recompiled"]
        assert r["compile_s"] > 0 and r["compile_warm_s"] > 0 and r["compile_warm_from_cache"]
    # the same realizations, whatever the sharding (batch 3 is padded to 4 on two devices)
    assert two[0]["loss"] == pytest.approx(one[0]["loss"], rel=1e-12)


def test_bench_float32_end_to_end(tmp_path, float64_two_devices):
    (r,) = _bench(tmp_path, "--host-devices", "2", "--dtype", "float32", batch=("2",))
    assert set(r) == KEYS | GRAD_KEYS, set(r) ^ (KEYS | GRAD_KEYS)
    assert r["dtype"] == "float32" and r["metrics_dtype"] == "float32"
    assert r["batch"] == 2 and r["devices"] == 2 and not r["recompiled"]
    for k in ("value_and_grad_s", "grad_over_forward", "grad_compile_s", "grad_compile_warm_s",
              "speedup_vs_numpy"):
        assert math.isfinite(r[k]) and r[k] > 0, k
    assert r["grad_compile_warm_from_cache"] and r["grad_peak_bytes"] > 0
    # the warm compile loads the executable instead of compiling it again
    assert r["grad_compile_warm_s"] < r["grad_compile_s"]
    assert 0 < r["grad_compile_warm_trace_s"] < r["grad_compile_warm_s"]
    (ref,) = [x for x in float64_two_devices if x["batch"] == 2]
    assert r["loss"] == pytest.approx(ref["loss"], rel=FLOAT32_RTOL)
    assert r["loss"] != ref["loss"]  # really computed in float32
