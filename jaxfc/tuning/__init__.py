"""Gradient-based tuning of autopilot hyperparameters through the closed loop.

* :mod:`~jaxfc.tuning.parameters` - what can be tuned (:data:`TUNABLES`) and the
  positivity/bounds reparameterisation (:class:`ParameterSpace`).
* :mod:`~jaxfc.tuning.objective` - objective terms from the simulator's metrics, smooth
  surrogates of the saturation metrics, robust aggregation (mean, worst-k, CVaR) and
  frozen-time margin penalties, the stability guard (a barrier on the least-damped
  frozen-time closed-loop pole).
* :mod:`~jaxfc.tuning.problem` - a closed loop, tunables, objective and dispersed case
  batches, with one compiled ``value_and_grad`` and one compiled forward evaluation
  (and, when asked for, the same for a population of candidates flown as one batch).
* :mod:`~jaxfc.tuning.optimise` - the optax loop with a NaN/inf guard, step acceptance
  (backtracking) and early stopping, L-BFGS with a zoom line search, multi-start, and
  the derivative-free baselines (CMA-ES, Nelder-Mead, random search).
* :mod:`~jaxfc.tuning.run` - ``jaxfc tune``: a tuning config to a tuning folder (tuned
  run config, report, figures).

The gradient goes through the whole nonlinear, time-varying, saturating loop, in forward
mode (one tangent per tunable) or reverse mode (frames or blocks of frames
rematerialised): :func:`~jaxfc.simulate.simulate` says how each mode keeps the flight,
:func:`~jaxfc.tuning.problem.gradient_mode` which one ``"auto"`` picks.
"""

from .objective import TERMS as TERMS
from .objective import MarginRequirement as MarginRequirement
from .objective import Objective as Objective
from .objective import StabilityGuard as StabilityGuard
from .objective import SurrogateLoop as SurrogateLoop
from .objective import aggregate as aggregate
from .optimise import Acceptance as Acceptance
from .optimise import cmaes as cmaes
from .optimise import finite_difference as finite_difference
from .optimise import lbfgs as lbfgs
from .optimise import nelder_mead as nelder_mead
from .optimise import optimise as optimise
from .optimise import optimise_starts as optimise_starts
from .optimise import random_search as random_search
from .parameters import TUNABLES as TUNABLES
from .parameters import Bounds as Bounds
from .parameters import ParameterSpace as ParameterSpace
from .parameters import Tunable as Tunable
from .parameters import get_parameters as get_parameters
from .parameters import set_parameters as set_parameters
from .problem import FORWARD_MAX_TUNABLES as FORWARD_MAX_TUNABLES
from .problem import CaseBatch as CaseBatch
from .problem import TuningProblem as TuningProblem
from .problem import dispersed_cases as dispersed_cases
from .problem import gradient_mode as gradient_mode
