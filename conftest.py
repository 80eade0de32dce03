"""Root test configuration: the doctests of the packages run with the settings of tests/.

``python -m pytest`` collects ``tests/`` and the docstring examples of ``vntsmc_jax``,
``tuning`` and ``vntsmc_cli`` (``--doctest-modules``, see ``pyproject.toml``).  The
examples show float64 output, as the test suite computes it (``tests/conftest.py``):
float64 and strict rank promotion are switched on here, before any module is imported
for collection.  The library itself leaves both settings to the user.
"""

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


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    del config
    for item in items:
        if item.nodeid in SLOW_DOCTESTS:
            item.add_marker(pytest.mark.slow)
