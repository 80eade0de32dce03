"""Test configuration: float64, strict rank promotion (diffrax-style)."""

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")


#: Files whose tests take longest (subprocess studies, notebook kernels, tuning runs): they
#: are collected first so that the test workers (pytest-xdist, a file per worker) start
#: them first instead of ending on them.
LONG_FIRST = ("test_notebooks.py", "test_study_resume.py", "test_distributed.py",
              "test_tuning_run.py", "test_export_cache.py", "test_surrogate_gradients.py")


def pytest_collection_modifyitems(config, items):
    del config
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(pytest.mark.slow)
    rank = {name: i for i, name in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable otherwise
