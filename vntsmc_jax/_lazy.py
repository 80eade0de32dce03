"""Array constants of a module built on first use (PEP 562), so that importing builds none.

A module declares its constants (annotations only), keeps a :class:`LazyConstants` of their
builders and delegates its ``__getattr__`` and ``__dir__`` to it.  Each constant is built in
the current precision (float64 arrays while ``jax_enable_x64`` is on, float32 otherwise)
and cached per precision.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax

__all__ = ["LazyConstants"]


class LazyConstants:
    """The lazy constants ``builders`` (``{name: () -> value}``) of the module ``module``."""

    def __init__(self, module: str, builders: dict[str, Callable]):
        self.module, self.builders = module, builders
        # x64 is a cache key only: the builders read the precision themselves
        self._built = functools.cache(lambda name, x64: builders[name]())

    def get(self, name: str):
        """The constant ``name`` in the current precision, built on first use and cached."""
        return self._built(name, bool(jax.config.jax_enable_x64))

    def getattr(self, name: str):
        """The module's ``__getattr__``: a constant, or :class:`AttributeError`."""
        if name in self.builders:
            return self.get(name)
        raise AttributeError(f"module {self.module!r} has no attribute {name!r}")

    def dir(self, names) -> list[str]:
        """The module's ``__dir__`` from its ``globals()`` and the constants."""
        return sorted(set(names) | set(self.builders))
