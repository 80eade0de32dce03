"""Test configuration: float64, strict rank promotion (diffrax-style)."""

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")


def pytest_collection_modifyitems(config, items):
    del config
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(pytest.mark.slow)
