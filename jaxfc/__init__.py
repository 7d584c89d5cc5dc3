"""jaxfc: differentiable, vectorised simulation and tuning of adaptive flight controllers.

The package is layered; each layer imports only from the layers below it:

* :mod:`jaxfc.sim` - the engine: system protocol, simulation, solvers, metrics, tables;
* :mod:`jaxfc.components` - actuators, sensors, commands, winds, filters, estimators,
  reference models, atmosphere;
* :mod:`jaxfc.vehicles`, :mod:`jaxfc.adaptation`, :mod:`jaxfc.plants`,
  :mod:`jaxfc.controllers` - vehicle descriptions, update laws, equations of motion,
  autopilots;
* :mod:`jaxfc.analysis` - margins, trim and linearisation;
* :mod:`jaxfc.loops` - the pitch-plane and approach-and-landing closed loops;
* :mod:`jaxfc.config` - validated configs and the builders from config to loop;
* :mod:`jaxfc.studies` - runs, comparisons, dispersions, Monte Carlo, reports;
* :mod:`jaxfc.tuning` - tuning through the closed loop;
* :mod:`jaxfc.app` - the command line.

The most used names are re-exported here. Importing jaxfc sets one XLA option for the CPU
backend (see :mod:`jaxfc.xla_setup`): import it before JAX creates its first array.
"""

from . import xla_setup as xla_setup  # sets XLA_FLAGS when imported: it must come first

# isort: split

from . import adaptation as adaptation
from . import analysis as analysis
from . import components as components
from . import config as config
from . import controllers as controllers
from . import loops as loops
from . import plants as plants
from . import sim as sim
from . import studies as studies
from . import tuning as tuning
from . import vehicles as vehicles
from .analysis import loop_margins as loop_margins
from .components import ExtendedKalmanFilter as ExtendedKalmanFilter
from .components import IntegralReference as IntegralReference
from .components import NoWind as NoWind
from .components import PassThrough as PassThrough
from .components import PitchSensors as PitchSensors
from .components import RampCommand as RampCommand
from .components import SecondOrderActuator as SecondOrderActuator
from .components import SecondOrderReference as SecondOrderReference
from .components import SlopeBlendingFilter as SlopeBlendingFilter
from .components import StandardAtmosphere as StandardAtmosphere
from .components import SyntheticWind as SyntheticWind
from .components import TabulatedCommand as TabulatedCommand
from .loops import LandingLoop as LandingLoop
from .loops import PitchClosedLoop as PitchClosedLoop
from .sim import AbstractSystem as AbstractSystem
from .sim import AbstractWrappedSystem as AbstractWrappedSystem
from .sim import BatchedSystem as BatchedSystem
from .sim import Schedule as Schedule
from .sim import SimulationResult as SimulationResult
from .sim import Status as Status
from .sim import simulate as simulate
from .sim import solve_lyapunov as solve_lyapunov

__version__ = "0.1.0"
