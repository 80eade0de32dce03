"""Built-in plants."""

from .arm2dof import (
    ArmParams as ArmParams,
)
from .arm2dof import (
    arm_energy as arm_energy,
)
from .arm2dof import (
    two_link_arm as two_link_arm,
)
from .spacecraft import (
    SpacecraftParams as SpacecraftParams,
)
from .spacecraft import (
    rigid_spacecraft as rigid_spacecraft,
)
from .spacecraft import (
    spacecraft_params as spacecraft_params,
)

# PAPER_TRUE_PARAMS and PAPER_MODEL_PARAMS are built on first use (importing builds no array).
_LAZY = ("PAPER_MODEL_PARAMS", "PAPER_TRUE_PARAMS")


def __getattr__(name: str):
    if name in _LAZY:
        from . import arm2dof

        return getattr(arm2dof, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
