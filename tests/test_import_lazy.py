"""Importing the library builds nothing: no JAX array, no backend, no global setting changed.

The array constants (``paper.X0``, ``paper.GAINS``, the paper's and the spacecraft's
params, the scenarios) are built on first use, in the precision JAX runs in at that
moment.  So ``jax.distributed.initialize()`` may come after ``import vntsmc_jax``, and
float64 may be switched on after the import.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

TIMEOUT = 120  # s per subprocess (a loaded 2-core machine imports JAX slowly)

#: Imports the library, the tuning package and every submodule of both.
IMPORT_ALL = """
import importlib, pkgutil
import vntsmc_jax, tuning
for pkg in (vntsmc_jax, tuning):
    for mod in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        importlib.import_module(mod.name)
"""

#: Whether a JAX backend has been initialized (public-ish helper where it exists).
BACKEND_UP = """
def backend_up():
    from jax._src import xla_bridge
    check = getattr(xla_bridge, "backends_are_initialized", None)
    return check() if check is not None else bool(xla_bridge._backends)
"""


def run_python(code: str, *, x64: bool | None = None, timeout: float = TIMEOUT,
               extra_env: dict | None = None) -> str:
    """Run ``code`` in a fresh interpreter; its stdout (the run must succeed)."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    env["JAX_PLATFORMS"] = "cpu"
    if x64 is not None:
        env["JAX_ENABLE_X64"] = "1" if x64 else "0"
    env.update(extra_env or {})
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout.strip()


# One fresh interpreter per precision (each start imports JAX: seconds on a loaded machine).
@pytest.mark.parametrize("x64", [False, True])
def test_importing_starts_no_backend_and_changes_no_precision_setting(x64):
    """Importing the packages, then every submodule of both: no backend started, the
    precision setting unchanged.  The check is not vacuous: one array then starts the
    backend."""
    out = run_python("import jax\nbefore = jax.config.jax_enable_x64\n" + BACKEND_UP
                     + "import vntsmc_jax, tuning\nprint(backend_up())\n" + IMPORT_ALL
                     + "print(backend_up(), before, jax.config.jax_enable_x64)\n"
                     + "import jax.numpy as jnp\njnp.zeros(2)\nprint(backend_up())", x64=x64)
    assert out.splitlines() == ["False", f"False {x64} {x64}", "True"]


def test_constants_follow_the_precision_of_their_first_use():
    # Imported (and even used) in float32, switched to float64 afterwards: the constants
    # and the scenarios are then float64, and the float64 paths accept the run.
    out = run_python("""
        import jax
        import vntsmc_jax
        from vntsmc_jax import PrecisionError, get_scenario, paper, require_float64
        from vntsmc_jax.plants import spacecraft
        try:
            require_float64("x")
        except PrecisionError:
            print("refused")
        print(paper.X0.x1.dtype, get_scenario("spacecraft").true_params.inertia.dtype)
        jax.config.update("jax_enable_x64", True)
        require_float64("x")
        dtypes = {str(a.dtype) for a in jax.tree.leaves(
            (paper.X0, paper.GAINS, paper.TRUE_PARAMS, paper.MODEL_PARAMS,
             spacecraft.TRUE_PARAMS, spacecraft.MODEL_PARAMS, get_scenario("arm").x0,
             get_scenario("spacecraft").true_params))}
        print(sorted(dtypes))
    """, x64=False)
    assert out.splitlines() == ["refused", "float32 float32", "['float64']"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_distributed_initialize_may_follow_the_import():
    code = textwrap.dedent("""
        import sys
        import jax
        import vntsmc_jax
        from vntsmc_jax import paper
        from vntsmc_jax.distributed import process_info
        jax.distributed.initialize(coordinator_address=sys.argv[1], num_processes=2,
                                   process_id=int(sys.argv[2]), initialization_timeout=60)
        print(process_info().count, paper.X0.x1.dtype)
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    env.update(JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1",
               XLA_FLAGS="--xla_force_host_platform_device_count=1")
    address = f"127.0.0.1:{free_port()}"
    procs = [subprocess.Popen([sys.executable, "-c", code, address, str(i)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for i in range(2)]
    try:
        outs = [p.communicate(timeout=TIMEOUT)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for p, out in zip(procs, outs, strict=True):
        assert p.returncode == 0, out
        assert out.strip().splitlines()[-1] == "2 float64", out


def test_lazy_constants_keep_their_names_values_and_dtypes():
    # conftest switches float64 on.
    from vntsmc_jax import get_scenario, paper, plants
    from vntsmc_jax.paper import GAINS, MODEL_PARAMS, SCENARIO, TRUE_PARAMS, X0
    from vntsmc_jax.plants import PAPER_MODEL_PARAMS, PAPER_TRUE_PARAMS, spacecraft
    from vntsmc_jax.plants.arm2dof import PAPER_TRUE_PARAMS as ARM_TRUE

    assert jax.config.jax_enable_x64
    assert TRUE_PARAMS is PAPER_TRUE_PARAMS is ARM_TRUE is paper.TRUE_PARAMS
    assert MODEL_PARAMS is PAPER_MODEL_PARAMS is plants.PAPER_MODEL_PARAMS
    assert X0 is paper.X0 and GAINS is paper.GAINS and SCENARIO is get_scenario("arm")
    assert SCENARIO.true_params is TRUE_PARAMS and SCENARIO.x0 is X0
    assert paper.CONTROLLERS == tuple(GAINS) == ("NTSMC1", "NTSMC2", "NTSMC3", "AVNTSMC")
    assert paper.arguments("NTSMC2") == (GAINS["NTSMC2"], TRUE_PARAMS, MODEL_PARAMS, X0)

    np.testing.assert_array_equal(X0.x1, [0.5, 0.5])
    np.testing.assert_array_equal(X0.x2, [2.2, 0.0])
    assert [float(v) for v in TRUE_PARAMS[:5]] == [8.77, 0.51, 0.76, 74.48, 6.174]
    assert float(MODEL_PARAMS.k4) == 97.0
    np.testing.assert_array_equal(spacecraft.TRUE_PARAMS.inertia, [25.0, 10.0, 2.5])
    np.testing.assert_array_equal(spacecraft.MODEL_PARAMS.products, [0.0, 0.0, 0.0])
    assert get_scenario("spacecraft").true_params is spacecraft.TRUE_PARAMS
    for leaf in jax.tree.leaves((X0, GAINS, TRUE_PARAMS, MODEL_PARAMS, spacecraft.TRUE_PARAMS,
                                 spacecraft.MODEL_PARAMS)):
        assert isinstance(leaf, jax.Array) and leaf.dtype == np.float64

    for module in (paper, plants, plants.arm2dof, spacecraft):
        names = getattr(module, "__all__", ("PAPER_TRUE_PARAMS", "PAPER_MODEL_PARAMS"))
        assert set(names) <= set(dir(module))
        with pytest.raises(AttributeError, match="no attribute 'NOPE'"):
            module.NOPE  # noqa: B018


def test_arm_params_default_damping_is_zero():
    import jax.numpy as jnp

    from vntsmc_jax.plants import PAPER_TRUE_PARAMS, ArmParams, two_link_arm

    params = ArmParams(*PAPER_TRUE_PARAMS[:5])
    np.testing.assert_array_equal(params.damping, [0.0, 0.0])
    with pytest.raises(ValueError):
        params.damping[0] = 1.0  # the shared default is read-only
    arm = two_link_arm()
    x1, x2 = jnp.asarray([0.3, -0.2]), jnp.asarray([1.0, 0.5])
    want = arm.f2(PAPER_TRUE_PARAMS, x1, x2)
    np.testing.assert_array_equal(jax.jit(arm.f2)(params, x1, x2), want)


def test_tuning_exports_load_on_first_use():
    # `import tuning` imports nothing else; each public name loads its module when read,
    # and loading them all starts no backend either.
    out = run_python(BACKEND_UP + "import sys\nimport tuning\nprint('jax' in sys.modules)\n"
                     "missing = [n for n in tuning.__all__ if getattr(tuning, n, None) is None]\n"
                     "print(missing, backend_up())")
    assert out.splitlines() == ["False", "[] False"]
