"""Test configuration: float64, strict rank promotion (diffrax-style)."""

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")


#: Files whose tests take longest (tuning runs, subprocess studies and benches), longest
#: first: they are collected first, and the test workers (pytest-xdist, a file per worker,
#: in collection order: ``--no-loadscope-reorder`` in pyproject.toml) start them first
#: instead of ending on them.  xdist's own order (files with the most tests first) would
#: leave a long file of few tests to the end.
LONG_FIRST = ("test_tuning_run.py", "test_study_resume.py", "test_distributed.py",
              "test_bench_cli.py", "test_export_cache.py", "test_surrogate_gradients.py",
              "test_tuning_compare.py", "test_reproduce_cli.py", "test_reproduce_horizons.py",
              "test_tuning_problem.py", "test_two_host_devices.py", "test_schedule.py",
              "test_study_metrics.py",
              "test_uncertainty_box.py", "test_user_plant_docs.py", "test_core_api.py",
              "test_reference_agreement.py")


def pytest_collection_modifyitems(config, items):
    del config
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(pytest.mark.slow)
    rank = {name: i for i, name in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable otherwise
