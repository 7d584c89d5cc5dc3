"""Loop components: actuators, sensors, commands, winds, sensor filters, state estimators,
reference models and the standard atmosphere."""

from ._actuators import SecondOrderActuator as SecondOrderActuator
from ._atmosphere import StandardAtmosphere as StandardAtmosphere
from ._commands import AbstractCommand as AbstractCommand
from ._commands import RampCommand as RampCommand
from ._commands import TabulatedCommand as TabulatedCommand
from ._disturbances import AbstractWind as AbstractWind
from ._disturbances import NoWind as NoWind
from ._disturbances import SyntheticWind as SyntheticWind
from ._estimators import AbstractEstimator as AbstractEstimator
from ._estimators import Dynamics as Dynamics
from ._estimators import EstimatorState as EstimatorState
from ._estimators import ExtendedKalmanFilter as ExtendedKalmanFilter
from ._estimators import Measurement as Measurement
from ._estimators import PassThrough as PassThrough
from ._filters import AbstractSensorFilter as AbstractSensorFilter
from ._filters import slope_blending_filter as slope_blending_filter
from ._filters import SlopeBlendingFilter as SlopeBlendingFilter
from ._reference import AbstractReferenceModel as AbstractReferenceModel
from ._reference import at_time as at_time
from ._reference import IntegralReference as IntegralReference
from ._reference import Scheduled as Scheduled
from ._reference import SecondOrderReference as SecondOrderReference
from ._sensors import PitchSensors as PitchSensors
