"""Root test configuration: the doctests of the packages run with the settings of tests/.

``python -m pytest`` collects ``tests/`` and the docstring examples of ``vntsmc_jax``,
``tuning`` and ``vntsmc_cli`` (``--doctest-modules``, see ``pyproject.toml``).  The
examples show float64 output, as the test suite computes it (``tests/conftest.py``):
float64 and strict rank promotion are switched on here, before any module is imported
for collection.  The library itself leaves both settings to the user.
"""

import os
import shutil
import tempfile

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

# Not collected: ``python -m vntsmc_cli`` runs the command at import, and the scripts of
# benchmarks/ and docs/ are programs, not modules with examples.
collect_ignore = ["vntsmc_cli/__main__.py", "benchmarks", "docs", "notebooks"]

# Examples that are programs in their own right: marked slow, they run with ``-m slow``.
SLOW_DOCTESTS = {
    # compiles the forward and value_and_grad twice each (cold and warm persistent cache)
    # and times them against the NumPy loop
    "vntsmc_cli/jobs/bench.py::vntsmc_cli.jobs.bench",
}


def pytest_configure(config):
    """Give the run a compilation cache of its own, empty at the start, and use it in every
    process of the run.

    ``vntsmc_cli.main`` (called in-process by tests) and the ``vntsmc`` processes the tests
    start switch on JAX's persistent compilation cache and the exported-program cache in
    ``$VNTSMC_CACHE_DIR``, by default ``~/.cache/vntsmc_jax`` (``$JAX_COMPILATION_CACHE_DIR``
    and ``$VNTSMC_EXPORT_CACHE_DIR`` win when set).  A test run uses a new
    temporary folder instead, shared by its workers (pytest-xdist starts them after this
    hook, with this environment) and removed at the end: no result depends on what an
    earlier run, or the user's own jobs, left in a cache, and the run leaves nothing there.

    Every test process (the controller and each worker) then switches that cache on, as
    the ``vntsmc`` command does (:func:`vntsmc_cli._jax_setup.configure_jax`), for the
    library's own programs too: a program that several tests compile (the paper's loops,
    the tuner's evaluators) is compiled once per run, by whichever test comes first, and
    loaded by the others.  The run still starts cold, as a fresh machine does.
    """
    if not hasattr(config, "workerinput"):  # the controller: a new folder for the run
        root = tempfile.mkdtemp(prefix="vntsmc-test-cache-")
        if os.environ.pop("JAX_COMPILATION_CACHE_DIR", None) is not None:
            jax.config.update("jax_compilation_cache_dir", None)  # JAX read it at import
        os.environ.pop("VNTSMC_EXPORT_CACHE_DIR", None)
        os.environ["VNTSMC_CACHE_DIR"] = os.path.join(root, "xla")
        config.add_cleanup(lambda: shutil.rmtree(root, ignore_errors=True))
    from vntsmc_cli._jax_setup import configure_jax

    configure_jax()


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    del config
    for item in items:
        if item.nodeid in SLOW_DOCTESTS:
            item.add_marker(pytest.mark.slow)
