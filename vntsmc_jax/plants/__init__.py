"""Built-in plants."""

from .arm2dof import (
    PAPER_MODEL_PARAMS as PAPER_MODEL_PARAMS,
)
from .arm2dof import (
    PAPER_TRUE_PARAMS as PAPER_TRUE_PARAMS,
)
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
from .spacecraft import (
    spacecraft_scenario as spacecraft_scenario,
)

