"""vntsmc_jax: a differentiable JAX simulator for (adaptive vector) nonsingular terminal
sliding-mode control of n-order nonlinear systems.

The public API is this re-export list.

Precision: importing the library changes no global JAX setting (as in diffrax).  The
reproduction and the reference checks need float64: enable it before creating arrays with
``jax.config.update("jax_enable_x64", True)`` or the environment variable
``JAX_ENABLE_X64=1`` (the ``vntsmc`` command does).  float32 rollouts work too
(``vntsmc bench --dtype float32``); float64-only paths raise :class:`PrecisionError`.
"""

from . import paper as paper  # noqa: E402, I001
from ._precision import PrecisionError as PrecisionError  # noqa: E402
from ._precision import require_float64 as require_float64  # noqa: E402
from ._metrics import trajectory_metrics as trajectory_metrics  # noqa: E402
from ._rollout import DriveResult as DriveResult  # noqa: E402
from ._rollout import drive as drive  # noqa: E402
from . import plants as plants  # noqa: E402
from . import scenarios as scenarios  # noqa: E402
from . import uncertainty as uncertainty  # noqa: E402
from ._batch import batch_metrics as batch_metrics  # noqa: E402
from ._batch import batch_trajectories as batch_trajectories  # noqa: E402
from ._batch import run_metrics as run_metrics  # noqa: E402
from ._batch import study_loop as study_loop  # noqa: E402
from ._controllers import Controller as Controller  # noqa: E402
from ._controllers import ControllerState as ControllerState  # noqa: E402
from ._controllers import LawInfo as LawInfo  # noqa: E402
from ._controllers import avntsmc as avntsmc  # noqa: E402
from ._controllers import controller_for as controller_for  # noqa: E402
from ._controllers import ntsmc as ntsmc  # noqa: E402
from ._controllers import sliding_surface as sliding_surface  # noqa: E402
from ._disturbance import sampled as sampled_disturbance  # noqa: E402, F401
from ._disturbance import sinusoidal as sinusoidal_disturbance  # noqa: E402, F401
from ._gains import AVNTSMCGains as AVNTSMCGains  # noqa: E402
from ._gains import GainsError as GainsError  # noqa: E402
from ._gains import NTSMCGains as NTSMCGains  # noqa: E402
from ._gains import avntsmc_gains as avntsmc_gains  # noqa: E402
from ._gains import ntsmc_gains as ntsmc_gains  # noqa: E402
from ._programs import base_gains as base_gains  # noqa: E402
from ._programs import is_scheduled as is_scheduled  # noqa: E402
from ._programs import law_of as law_of  # noqa: E402
from ._programs import program_key as program_key  # noqa: E402
from ._programs import schedule_of as schedule_of  # noqa: E402
from ._programs import validate_gains as validate_gains  # noqa: E402
from .gains_file import gains_from_dict as gains_from_dict  # noqa: E402
from .gains_file import gains_to_dict as gains_to_dict  # noqa: E402
from .gains_file import load_gains as load_gains  # noqa: E402
from .gains_file import save_gains as save_gains  # noqa: E402
from ._integrators import euler as euler  # noqa: E402
from ._integrators import make_integrator as make_integrator  # noqa: E402
from ._integrators import rk4 as rk4  # noqa: E402
from ._linalg import safe_norm as safe_norm  # noqa: E402
from ._metrics import Failures as Failures  # noqa: E402
from ._metrics import Metrics as Metrics  # noqa: E402
from ._metrics import failures as failures  # noqa: E402
from ._metrics import MetricsConfig as MetricsConfig  # noqa: E402
from ._metrics import window as metrics_window  # noqa: E402, F401 (public name)
from ._plant import Mechanical as Mechanical  # noqa: E402
from ._plant import Plant as Plant  # noqa: E402
from ._plant import PlantState as PlantState  # noqa: E402
from ._plant import check_plant as check_plant  # noqa: E402
from ._powers import abs_pow as abs_pow  # noqa: E402
from ._powers import sig as sig  # noqa: E402
from ._surrogate import check_width as check_surrogate_width  # noqa: E402, F401
from ._surrogate import straight_through as straight_through  # noqa: E402
from ._surrogate import surrogate_saturation as surrogate_saturation  # noqa: E402
from ._reference import ReferenceSample as ReferenceSample  # noqa: E402
from ._reference import from_position as reference_from_position  # noqa: E402, F401
from ._reference import sinusoid as sinusoid_reference  # noqa: E402, F401
from ._rollout import ClosedLoop as ClosedLoop  # noqa: E402
from ._rollout import LoopCarry as LoopCarry  # noqa: E402
from ._rollout import StepRecord as StepRecord  # noqa: E402
from ._rollout import Trajectory as Trajectory  # noqa: E402
from ._rollout import simulate as simulate  # noqa: E402
from ._schedule import ERROR_FLOOR as SCHEDULE_ERROR_FLOOR  # noqa: E402, F401
from ._schedule import SCHEDULABLE as SCHEDULABLE  # noqa: E402
from ._schedule import Schedule as Schedule  # noqa: E402
from ._schedule import ScheduledGains as ScheduledGains  # noqa: E402
from ._schedule import ScheduledState as ScheduledState  # noqa: E402
from ._schedule import basis as schedule_basis  # noqa: E402, F401
from ._schedule import controller_schedule as controller_schedule  # noqa: E402
from ._schedule import gains_at as gains_at  # noqa: E402
from ._schedule import scheduled as scheduled  # noqa: E402
from ._schedule import scheduled_gains as scheduled_gains  # noqa: E402
from ._sharding import batch_mesh as batch_mesh  # noqa: E402
from ._sharding import batch_sharding as batch_sharding  # noqa: E402
from ._sharding import padded_size as padded_size  # noqa: E402
from ._sharding import shard_batch as shard_batch  # noqa: E402
from ._sharding import unpad as unpad  # noqa: E402
from ._summary import summarize as summarize  # noqa: E402
from .scenarios import Scenario as Scenario  # noqa: E402
from .scenarios import get_scenario as get_scenario  # noqa: E402
from .uncertainty import Realizations as Realizations  # noqa: E402
from .uncertainty import Uncertainty as Uncertainty  # noqa: E402
from .uncertainty import UncertaintyBox as UncertaintyBox  # noqa: E402
from .uncertainty import default_uncertainty as default_uncertainty  # noqa: E402
from .uncertainty import load_uncertainty as load_uncertainty  # noqa: E402
from .uncertainty import sample_realizations as sample_realizations  # noqa: E402
from .uncertainty import uncertainty_box as uncertainty_box  # noqa: E402

__version__ = "0.1.0"
