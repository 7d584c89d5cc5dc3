"""jaxfc: differentiable, vectorised simulation and tuning of adaptive flight controllers.

The public surface is re-exported here; the larger subsystems are their own modules:
``jaxfc.landing`` (the re-entry vehicle's approach and landing), ``jaxfc.tuning``
(gradient tuning through the closed loop), ``jaxfc.montecarlo`` and ``jaxfc.dispersion``
(dispersion studies), ``jaxfc.trim`` (6-DoF trim and linearisation).

Importing jaxfc sets one XLA option for the CPU backend (see :mod:`jaxfc.xla_setup`):
import it before JAX creates its first array.
"""

from . import xla_setup as xla_setup  # sets XLA_FLAGS when imported: it must come first

# isort: split

from . import adaptation as adaptation
from . import controllers as controllers
from . import plants as plants
from . import vehicles as vehicles
from .actuators import SecondOrderActuator as SecondOrderActuator
from .analysis import loop_margins as loop_margins
from .atmosphere import StandardAtmosphere as StandardAtmosphere
from .closed_loop import PitchClosedLoop as PitchClosedLoop
from .commands import RampCommand as RampCommand
from .commands import TabulatedCommand as TabulatedCommand
from .disturbances import NoWind as NoWind
from .disturbances import SyntheticWind as SyntheticWind
from .estimators import ExtendedKalmanFilter as ExtendedKalmanFilter
from .estimators import PassThrough as PassThrough
from .filters import SlopeBlendingFilter as SlopeBlendingFilter
from .linalg import solve_lyapunov as solve_lyapunov
from .metrics import Status as Status
from .reference import IntegralReference as IntegralReference
from .reference import SecondOrderReference as SecondOrderReference
from .schedule import Schedule as Schedule
from .sensors import PitchSensors as PitchSensors
from .simulate import BatchedSystem as BatchedSystem
from .simulate import SimulationResult as SimulationResult
from .simulate import simulate as simulate
from .system import AbstractSystem as AbstractSystem
from .system import AbstractWrappedSystem as AbstractWrappedSystem

__version__ = "0.1.0"
