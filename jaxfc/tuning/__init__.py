"""Gradient-based tuning of autopilot hyperparameters through the closed loop.

* :mod:`~jaxfc.tuning` - what can be tuned (:data:`TUNABLES`) and the
  positivity/bounds reparameterisation (:class:`ParameterSpace`).
* :mod:`~jaxfc.tuning` - objective terms from the simulator's metrics, smooth
  surrogates of the saturation metrics, robust aggregation (mean, worst-k, CVaR) and
  frozen-time margin penalties, the stability guard (a barrier on the least-damped
  frozen-time closed-loop pole).
* :mod:`~jaxfc.tuning` - a closed loop, tunables, objective and dispersed case
  batches, with one compiled ``value_and_grad`` and one compiled forward evaluation
  (and, when asked for, the same for a population of candidates flown as one batch).
* :mod:`~jaxfc.tuning` - the optax loop with a NaN/inf guard, step acceptance
  (backtracking) and early stopping, L-BFGS with a zoom line search, multi-start, and
  the derivative-free baselines (CMA-ES, Nelder-Mead, random search).
* :mod:`~jaxfc.tuning` - what differs by loop kind (:class:`TuningKind`: the launch
  vehicle's pitch loop, the HL-20's landing loop): tunables, terms, base config, tuned config.
* :mod:`~jaxfc.tuning` - ``jaxfc tune``: a tuning config to a tuning folder (tuned
  run config, report, figures).
* :mod:`~jaxfc.tuning` - ``jaxfc mc worst``: worst cases of a Monte Carlo study by
  projected gradient ascent over its dispersion bounds (:func:`worst_case_search`), the
  found case written as a one-case study that flies it again.

The gradient goes through the whole nonlinear, time-varying, saturating loop, in forward
mode (one tangent per tunable) or reverse mode (frames or blocks of frames
rematerialised): :func:`~jaxfc.sim.simulate` says how each mode keeps the flight,
:func:`~jaxfc.tuning.gradient_mode` which one ``"auto"`` picks.
"""

from ._parameters import Bounds as Bounds
from ._parameters import FLOOR_WIDTH as FLOOR_WIDTH
from ._parameters import floor_projection_bound as floor_projection_bound
from ._parameters import get_parameters as get_parameters
from ._parameters import LANDING_TUNABLES as LANDING_TUNABLES
from ._parameters import ParameterSpace as ParameterSpace
from ._parameters import projection_load as projection_load
from ._parameters import rematch_initial_gains as rematch_initial_gains
from ._parameters import set_parameters as set_parameters
from ._parameters import Tunable as Tunable
from ._parameters import TUNABLE_TABLES as TUNABLE_TABLES
from ._parameters import TUNABLES as TUNABLES
from ._objective import aggregate as aggregate
from ._objective import CVAR_BISECTIONS as CVAR_BISECTIONS
from ._objective import smooth_cvar as smooth_cvar
from ._objective import case_terms as case_terms
from ._objective import crossing_fraction as crossing_fraction
from ._objective import crossings as crossings
from ._objective import LANDING_TERMS as LANDING_TERMS
from ._objective import MARGIN_KEYS as MARGIN_KEYS
from ._objective import margin_penalty as margin_penalty
from ._objective import margin_values as margin_values
from ._objective import MarginRequirement as MarginRequirement
from ._objective import Objective as Objective
from ._objective import PITCH_TERMS as PITCH_TERMS
from ._objective import stability_penalty as stability_penalty
from ._objective import StabilityGuard as StabilityGuard
from ._objective import SURROGATE_INTEGRALS as SURROGATE_INTEGRALS
from ._objective import SURROGATES as SURROGATES
from ._objective import SurrogateLoop as SurrogateLoop
from ._objective import TERM_SETS as TERM_SETS
from ._objective import TERMS as TERMS
from ._objective import TermSet as TermSet
from ._objective import worst_pole as worst_pole
from ._problem import CaseBatch as CaseBatch
from ._problem import dispersed_cases as dispersed_cases
from ._problem import FORWARD_MAX_TUNABLES as FORWARD_MAX_TUNABLES
from ._problem import gradient_mode as gradient_mode
from ._problem import PROJECTION_LOAD as PROJECTION_LOAD
from ._problem import PROJECTION_WEIGHT as PROJECTION_WEIGHT
from ._problem import TuningProblem as TuningProblem
from ._optimise import Acceptance as Acceptance
from ._optimise import cmaes as cmaes
from ._optimise import finite_difference as finite_difference
from ._optimise import gradient_check as gradient_check
from ._optimise import lbfgs as lbfgs
from ._optimise import make_optimizer as make_optimizer
from ._optimise import nelder_mead as nelder_mead
from ._optimise import optimise as optimise
from ._optimise import optimise_starts as optimise_starts
from ._optimise import random_search as random_search
from ._optimise import spread_starts as spread_starts
from ._selection import improvement_points as improvement_points
from ._selection import select_on_held_out as select_on_held_out
from ._selection import thin_points as thin_points
from ._config import AcceptSpec as AcceptSpec
from ._config import BaselineSection as BaselineSection
from ._config import BoundsSpec as BoundsSpec
from ._config import CasesSection as CasesSection
from ._config import load_tuning as load_tuning
from ._config import MarginSpec as MarginSpec
from ._config import ObjectiveSection as ObjectiveSection
from ._config import OptimizerSection as OptimizerSection
from ._config import parse_tuning as parse_tuning
from ._config import SelectionSection as SelectionSection
from ._config import StabilityGuardSpec as StabilityGuardSpec
from ._config import TuneConfig as TuneConfig
from ._config import TUNING_SECTIONS as TUNING_SECTIONS
from ._config import TuningSection as TuningSection
from ._run import GradientCheckWarning as GradientCheckWarning
from ._run import build_problem as build_problem
from ._run import run_tuning as run_tuning
from ._run import selection_cases as selection_cases
from ._run import tuned_config as tuned_config
from ._run import validation_study as validation_study
from ._report import baseline_figure as baseline_figure
from ._report import evaluations_to_reach as evaluations_to_reach
from ._report import KEY_TERMS as KEY_TERMS
from ._report import trajectories_figure as trajectories_figure
from ._report import write_tuning_report as write_tuning_report
from ._kinds import LANDING_TUNING as LANDING_TUNING
from ._kinds import LandingTuning as LandingTuning
from ._kinds import PITCH_TUNING as PITCH_TUNING
from ._kinds import PitchTuning as PitchTuning
from ._kinds import project_vehicle as project_vehicle
from ._kinds import tuning_kind_of as tuning_kind_of
from ._kinds import TUNING_KINDS as TUNING_KINDS
from ._kinds import TuningKind as TuningKind
from ._worst import AscentTrace as AscentTrace
from ._worst import metric_choices as metric_choices
from ._worst import NORMAL_SIGMAS as NORMAL_SIGMAS
from ._worst import one_case_study as one_case_study
from ._worst import projected_ascent as projected_ascent
from ._worst import run_worst_case as run_worst_case
from ._worst import search_box as search_box
from ._worst import SearchBox as SearchBox
from ._worst import uniforms_of as uniforms_of
from ._worst import worst_case_search as worst_case_search
from ._worst import WorstCaseResult as WorstCaseResult
from ._worst import write_worst_case as write_worst_case
