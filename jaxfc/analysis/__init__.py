"""Analyses of a loop or a vehicle: frozen-time stability margins of the pitch loop, and the
re-entry vehicle's trim and linearised models."""

from ._margins import actuator_loop as actuator_loop
from ._margins import batched_loop_matrices as batched_loop_matrices
from ._margins import classical_margins as classical_margins
from ._margins import closed_loop_poles as closed_loop_poles
from ._margins import gain_scheduled_margins as gain_scheduled_margins
from ._margins import loop_margins as loop_margins
from ._margins import loop_matrices as loop_matrices
from ._margins import loop_response as loop_response
from ._margins import Margins as Margins
from ._margins import perturbed_loop_matrices as perturbed_loop_matrices
from ._trim import DEFAULT_AIRSPEED_M_S as DEFAULT_AIRSPEED_M_S
from ._trim import DEFAULT_ALTITUDE_M as DEFAULT_ALTITUDE_M
from ._trim import DEMAND_NAMES as DEMAND_NAMES
from ._trim import flight_model as flight_model
from ._trim import FLIGHT_STATE_NAMES as FLIGHT_STATE_NAMES
from ._trim import lateral_directional_model as lateral_directional_model
from ._trim import linearise as linearise
from ._trim import LinearModel as LinearModel
from ._trim import longitudinal_model as longitudinal_model
from ._trim import short_period_model as short_period_model
from ._trim import trim as trim
from ._trim import TrimPoint as TrimPoint
