"""Studies on several processes (jax.distributed over loopback, gloo CPU collectives).

Two processes with one CPU device each must give the same ``metrics.npz`` as one process
with two host devices (bit for bit: each device simulates the same rows) and (with
``-m slow``) as one process with one device (1e-12, identical divergence flags); a
missing peer ends with a clear error; a tuning step's loss and gradient on a global batch
equal one process's.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

TIMEOUT = 240  # s, per launch (a 2-core machine compiles slowly under load)
TINY = ["--realizations", "8", "--horizon", "0.05", "--settle-time", "0.01", "--chunk", "4",
        "--bands", "0"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def env(devices: int = 1, cache=None) -> dict:
    """The child's environment: CPU, float64, ``devices`` host devices, and no compilation
    cache (hermetic: every program compiled here) unless ``cache`` names a folder (one
    test's launches sharing it: the later ones load what the first compiled)."""
    e = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    e.update(JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1", PYTHONUNBUFFERED="1",
             VNTSMC_CACHE_DIR="off" if cache is None else str(cache))
    e.pop("JAX_COMPILATION_CACHE_DIR", None)
    # Always explicit: a single-process study otherwise splits the CPU into one device
    # per core.
    e["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    return e


def launch(argv: list[str], devices: int = 1, log=None, cache=None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *argv], env=env(devices, cache), stdout=log or
                            subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def finish(procs: list[subprocess.Popen], timeout: float = TIMEOUT) -> list[tuple[int, str]]:
    """Wait for all (killing all on a timeout); ``[(returncode, output)]``."""
    deadline = time.monotonic() + timeout
    out = []
    try:
        for p in procs:
            text, _ = p.communicate(timeout=max(1.0, deadline - time.monotonic()))
            out.append((p.returncode, text or ""))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return out


def cli(*args: str) -> list[str]:
    return ["-m", "vntsmc_cli", *args]


def distributed(argv_of, n: int = 2, timeout: float = TIMEOUT) -> list[tuple[int, str]]:
    """Run ``argv_of(process_id, coordinator)`` for every process of an ``n``-process run."""
    coordinator = f"127.0.0.1:{free_port()}"
    procs = [launch(argv_of(i, coordinator)) for i in range(n)]
    return finish(procs, timeout)


def study_distributed(out, *args: str) -> list[tuple[int, str]]:
    def argv(i, coordinator):
        return cli("study", *args, "--out", str(out), "--distributed", "--coordinator",
                   coordinator, "--num-processes", "2", "--process-id", str(i),
                   "--join-timeout", "60")
    return distributed(argv)


def study_local(out, devices: int, *args: str) -> tuple[int, str]:
    return finish([launch(cli("study", *args, "--out", str(out)), devices)])[0]


def load(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


# The arm runs in the default test command; the spacecraft (another plant and law, about
# 80 s more on 2 cores) with -m slow, and with it the one-device run (1e-12: a third compile;
# in the default run, test_study_metrics.py checks the sharded batch against the plain one).
@pytest.mark.parametrize("plant, controller, one_device", [
    ("arm", "NTSMC2", False),
    pytest.param("spacecraft", "AVNTSMC", True, marks=pytest.mark.slow)])
def test_two_processes_equal_one_process(tmp_path, plant, controller, one_device):
    args = ["--plant", plant, "--controller", controller, *TINY]
    results = study_distributed(tmp_path / "p2", *args)
    for rc, text in results:
        assert rc == 0, text[-3000:]
    assert "[process 0/2]" in results[0][1] and "[process 1/2]" in results[1][1]
    assert "process 0 writes the outputs" in results[1][1]
    assert sorted(p.name for p in (tmp_path / "p2").iterdir()) == [
        "metrics.npz", "metrics_boxplots.png", "summary.json"]  # process 1 wrote nothing
    for out, devices in (("d2", 2), ("d1", 1))[:2 if one_device else 1]:
        rc, text = study_local(tmp_path / out, devices, *args)
        assert rc == 0, text[-3000:]
    two, host2 = (load(tmp_path / d / "metrics.npz") for d in ("p2", "d2"))
    assert sorted(two) == sorted(host2)
    assert two[f"{controller}/rms_error"].shape[0] == 8
    for k in two:
        np.testing.assert_array_equal(two[k], host2[k], err_msg=k)  # the same per-device batch
    if one_device:
        one = load(tmp_path / "d1" / "metrics.npz")
        assert sorted(one) == sorted(two)
        for k in two:
            if k.endswith("diverged"):
                np.testing.assert_array_equal(two[k], one[k], err_msg=k)
            else:
                np.testing.assert_allclose(two[k], one[k], rtol=1e-12, atol=1e-300, err_msg=k)
    info = json.loads((tmp_path / "p2" / "summary.json").read_text())["info"]
    assert info["processes"] == 2 and info["devices"] == 2


def test_missing_peer_ends_with_a_clear_error(tmp_path):
    coordinator = f"127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    rc, text = finish([launch(cli("study", *TINY, "--out", str(tmp_path), "--distributed",
                                  "--coordinator", coordinator, "--num-processes", "2",
                                  "--process-id", "0", "--join-timeout", "5"))], timeout=90)[0]
    assert rc == 3, text[-3000:]
    assert "could not join the run" in text and coordinator in text
    assert time.monotonic() - t0 < 60
    assert not (tmp_path / "metrics.npz").exists()


TUNING_STEP = textwrap.dedent("""
    import json, sys
    import jax
    coordinator, pid = sys.argv[1], int(sys.argv[2])
    if coordinator != "-":
        from vntsmc_cli.join import join
        join(coordinator, 2, pid, timeout=60)
    import jax.numpy as jnp
    import numpy as np
    import vntsmc_jax as vj
    from vntsmc_jax.distributed import sample_global

    sc = vj.get_scenario("arm")
    loop = vj.study_loop(sc, "AVNTSMC", horizon=0.02)
    cfg = vj.MetricsConfig(settle_time=0.01)
    real = sample_global(vj.default_uncertainty(sc), jax.random.key(4), 4, sc)
    g0 = sc.gains["AVNTSMC"]._replace(varsigma=jnp.asarray([0.5, 0.5]))

    def loss(gains, real):  # a global batch is an argument, never a closed-over constant
        return jnp.mean(vj.batch_metrics(loop, gains, real, cfg).rms_error_settled)

    value, grad = jax.jit(jax.value_and_grad(loss))(g0, real)
    if jax.process_index() == 0:
        print(json.dumps({"processes": jax.process_count(), "loss": float(value),
                          "grad": {k: np.asarray(v).tolist()
                                   for k, v in grad._asdict().items()}}))
""")


# Two processes compiling value_and_grad (~40 s on 2 cores): slow.
@pytest.mark.slow
def test_tuning_step_on_a_global_batch_equals_one_process():
    def argv(i, coordinator):
        return ["-c", TUNING_STEP, coordinator, str(i)]

    (rc0, text0), (rc1, text1) = distributed(argv)
    assert rc0 == 0 and rc1 == 0, (text0 + text1)[-3000:]
    rc, text = finish([launch(["-c", TUNING_STEP, "-", "0"])])[0]
    assert rc == 0, text[-3000:]

    def result(text):
        return json.loads([ln for ln in text.splitlines() if ln.startswith("{")][-1])

    two, one = result(text0), result(text)
    assert two["processes"] == 2 and one["processes"] == 1
    np.testing.assert_allclose(two["loss"], one["loss"], rtol=1e-12)
    for k, v in one["grad"].items():
        np.testing.assert_allclose(two["grad"][k], v, rtol=1e-12, atol=1e-300, err_msg=k)
    assert any(np.any(np.asarray(v) != 0) for v in one["grad"].values())


TUNE_TINY = ["--train", "8", "--validate", "8", "--test", "8", "--stress", "8",
             "--budget-seconds", "3", "--method", "random", "--final-attack-evals", "0"]


# Two processes compiling the tuner's programs, then one more run alone (~2 min): slow.
@pytest.mark.slow
def test_tune_distributed_trains_on_one_global_batch(tmp_path):
    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps({"train_horizon": 0.05, "validate_horizon": 0.05,
                               "weights": {"settle_time": 0.0}}))
    two, one = tmp_path / "two", tmp_path / "one"

    def argv(i, coordinator):
        return cli("tune", "--config", str(cfg), *TUNE_TINY, "--out", str(two),
                   "--distributed", "--coordinator", coordinator, "--num-processes", "2",
                   "--process-id", str(i), "--join-timeout", "60")

    (rc0, text0), (rc1, text1) = distributed(argv)
    assert rc0 == 0 and rc1 == 0, (text0 + text1)[-3000:]
    assert "[process 1/2]" in text1 and "process 0 shows progress" in text1
    rc, text = finish([launch(cli("tune", "--config", str(cfg), *TUNE_TINY, "--out", str(one)))])[0]
    assert rc == 0, text[-3000:]
    s2 = json.loads((two / "summary.json").read_text())
    s1 = json.loads((one / "summary.json").read_text())
    assert (s2["config"]["processes"], s2["config"]["devices"]) == (2, 2)
    assert (s1["config"]["processes"], s1["config"]["devices"]) == (1, 1)
    # The ς widening scores the same 7 candidates on the training set: the global batch's
    # objective (a cross-process mean) equals the single-process one.
    f2 = [r["train_objective"] for r in s2["widening"]["scores"]]
    f1 = [r["train_objective"] for r in s1["widening"]["scores"]]
    np.testing.assert_allclose(f2, f1, rtol=1e-12)
    assert (two / "tuned_gains.json").exists()


def test_tune_distributed_needs_a_training_set_that_splits(tmp_path):
    rc, text = finish([launch(cli("tune", "--train", "3", "--distributed", "--coordinator",
                                  f"127.0.0.1:{free_port()}", "--num-processes", "1",
                                  "--process-id", "0", "--out", str(tmp_path)), devices=2)])[0]
    assert rc == 2, text[-3000:]
    assert "does not split over 2 devices" in text
