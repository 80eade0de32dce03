"""Built-in plants."""

from .._lazy import LazyConstants
from . import arm2dof as _arm2dof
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
_CONSTANTS = LazyConstants(__name__, {name: (lambda name=name: getattr(_arm2dof, name))
                                      for name in ("PAPER_MODEL_PARAMS", "PAPER_TRUE_PARAMS")})
__getattr__ = _CONSTANTS.getattr


def __dir__():
    return _CONSTANTS.dir(globals())
