"""``vntsmc bench``: host devices, result keys, and float32 end to end.

Each run is a fresh ``vntsmc`` process (the host-device flag must be set before JAX creates
its CPU backend).  The float32 run is compared with the float64 run on the same realizations
over at most 0.05 s (100 samples), and never past the deterministic window of the paper's
AVNTSMC loop on the bench's realizations, measured at run time on the NumPy reference: the
initial angles perturbed by 1e-7 rad (float32's resolution of an angle near 0.5 rad), the
last sample before the perturbation is amplified tenfold (at least 50 samples).  Past the
window the loop is chaotic at round-off level and the two precisions differ like two
realizations.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import jax
import pytest
from chaos import realization_arguments, reference_window
from reference_numpy import PAPER_GAINS

from vntsmc_jax import Uncertainty, default_uncertainty, get_scenario, sample_realizations

#: Keys of every result (``grad_*``, ``value_and_grad_s`` only without ``--no-grad``).
KEYS = {"batch", "steps", "dtype", "devices", "compile_s", "compile_warm_s",
        "compile_warm_from_cache", "compile_warm_trace_s", "forward_s",
        "forward_realization_steps_per_s",
        "numpy_realization_steps_per_s", "speedup_vs_numpy", "forward_peak_bytes",
        "metrics_dtype", "recompiled", "loss", "study_s", "study_realization_steps_per_s",
        "study_over_forward", "study_disturbance", "scheduled_knots", "scheduled_forward_s",
        "scheduled_realization_steps_per_s", "scheduled_over_forward"}
GRAD_KEYS = {"grad_compile_s", "grad_compile_warm_s", "grad_compile_warm_from_cache",
             "grad_compile_warm_trace_s", "value_and_grad_s", "grad_over_forward",
             "grad_peak_bytes",
             "grad_compile_warm_retrace_s", "grad_compile_warm_from_export",
             "schedule_knots", "schedule_grad_compile_s", "schedule_grad_compile_warm_s",
             "schedule_grad_compile_warm_trace_s", "schedule_grad_compile_warm_from_cache",
             "schedule_grad_compile_warm_retrace_s", "schedule_grad_compile_warm_from_export",
             "schedule_forward_s", "schedule_value_and_grad_s", "schedule_grad_over_forward"}
MAX_STEPS = 100
FLOAT32_RTOL = 2e-5


@pytest.fixture(scope="module")
def steps():
    """Samples the bench simulates: up to MAX_STEPS, inside the measured window of each of
    its realizations (``run_benchmark``: key 1, true parameters and initial state perturbed;
    the batch of 3 starts with the batch of 2)."""
    sc = get_scenario("arm")
    base = default_uncertainty(sc)
    unc = Uncertainty(true_params=base.true_params, x1_spread=base.x1_spread,
                      x2_spread=base.x2_spread)
    r = sample_realizations(unc, jax.random.key(1), 3, sc)
    windows = [reference_window("avntsmc", PAPER_GAINS["AVNTSMC"], MAX_STEPS * 5e-4,
                                perturbation=1e-7, tol=1e-6,
                                **realization_arguments(r, b, sc.model_params))[1]
               for b in range(3)]
    return min(windows)


def _bench(tmp_path, steps, *extra, batch=("3", "2")):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    code = "import sys; from vntsmc_cli import main; sys.exit(main(sys.argv[1:]))"
    cmd = [sys.executable, "-c", code, "bench", "--batch", *batch,
           "--horizon", repr(steps * 5e-4), "--json", "--out", str(tmp_path), *extra]
    # The timeout is a safety net, not a timing: a run with gradients compiles four programs
    # cold and warm, minutes on a loaded 2-core machine.
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1200, check=True)
    return [json.loads(line) for line in out.stdout.splitlines()]


@pytest.fixture(scope="module")
def float64_two_devices(tmp_path_factory, steps):
    return _bench(tmp_path_factory.mktemp("b64"), steps, "--host-devices", "2", "--no-grad")


def _check_rows(rows, batches, devices):
    assert [r["devices"] for r in rows] == devices
    for r, batch in zip(rows, batches, strict=True):
        assert set(r) == KEYS, set(r) ^ KEYS
        assert r["batch"] == batch and r["dtype"] == "float64"
        assert r["metrics_dtype"] == "float64"
        assert r["forward_realization_steps_per_s"] > 0 and not r["recompiled"]
        assert r["compile_s"] > 0 and r["compile_warm_s"] > 0 and r["compile_warm_from_cache"]
        assert r["study_disturbance"] == "rotation" and r["study_s"] > 0
        assert r["study_realization_steps_per_s"] == pytest.approx(
            r["batch"] * r["steps"] / r["study_s"])
        assert r["study_over_forward"] == pytest.approx(
            r["study_realization_steps_per_s"] / r["forward_realization_steps_per_s"])
        assert r["scheduled_knots"] == 16 and r["scheduled_over_forward"] == pytest.approx(
            r["scheduled_realization_steps_per_s"] / r["forward_realization_steps_per_s"])


def test_bench_on_one_device_writes_every_documented_key(tmp_path, steps):
    one = _bench(tmp_path, steps, "--host-devices", "1", "--no-grad", batch=("3",))
    _check_rows(one, [3], [1])
    assert one[0]["steps"] == steps


# Two bench processes, one of them on two host devices (about 100 s of compiling on 2
# cores): slow; the default run checks one process on one device (above).
@pytest.mark.slow
def test_bench_uses_requested_host_devices(tmp_path, steps, float64_two_devices):
    two = float64_two_devices
    one = _bench(tmp_path, steps, "--host-devices", "1", "--no-grad", batch=("3",))
    _check_rows(two + one, [3, 2, 3], [2, 2, 1])
    assert all(r["steps"] == steps for r in two + one)
    # the same realizations, whatever the sharding (batch 3 is padded to 4 on two devices)
    assert two[0]["loss"] == pytest.approx(one[0]["loss"], rel=1e-12)


# Four gradient programs compiled cold and warm in float32 (~1 min on 2 cores): slow; the
# float64 runs above keep the bench's forward, study and sharding keys in the default run.
@pytest.mark.slow
def test_bench_float32_end_to_end(tmp_path, steps, float64_two_devices):
    (r,) = _bench(tmp_path, steps, "--host-devices", "2", "--dtype", "float32",
                  "--schedule-knots", "2", batch=("2",))
    assert set(r) == KEYS | GRAD_KEYS, set(r) ^ (KEYS | GRAD_KEYS)
    assert r["dtype"] == "float32" and r["metrics_dtype"] == "float32"
    assert r["batch"] == 2 and r["devices"] == 2 and not r["recompiled"]
    for k in ("value_and_grad_s", "grad_over_forward", "grad_compile_s", "grad_compile_warm_s",
              "speedup_vs_numpy", "schedule_grad_compile_s", "schedule_grad_compile_warm_s",
              "schedule_forward_s", "schedule_value_and_grad_s", "schedule_grad_over_forward"):
        assert math.isfinite(r[k]) and r[k] > 0, k
    assert r["schedule_knots"] == 2 and r["schedule_grad_compile_warm_from_cache"]
    assert r["grad_compile_warm_from_export"] and r["schedule_grad_compile_warm_from_export"]
    assert r["grad_compile_warm_retrace_s"] > 0 and r["schedule_grad_compile_warm_retrace_s"] > 0
    assert r["grad_compile_warm_from_cache"] and r["grad_peak_bytes"] > 0
    # the warm compile loads the executable instead of compiling it again
    assert r["grad_compile_warm_s"] < r["grad_compile_s"]
    assert 0 < r["grad_compile_warm_trace_s"] < r["grad_compile_warm_retrace_s"]
    (ref,) = [x for x in float64_two_devices if x["batch"] == 2]
    assert r["loss"] == pytest.approx(ref["loss"], rel=FLOAT32_RTOL)
    assert r["loss"] != ref["loss"]  # really computed in float32
