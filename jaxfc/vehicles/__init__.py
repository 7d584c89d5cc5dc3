"""Physical vehicle descriptions and the plant coefficients derived from them."""

from .launch_vehicle import BENDING_COLUMNS as BENDING_COLUMNS
from .launch_vehicle import MACH_COLUMNS as MACH_COLUMNS
from .launch_vehicle import SLOSH_COLUMNS as SLOSH_COLUMNS
from .launch_vehicle import TIME_COLUMNS as TIME_COLUMNS
from .launch_vehicle import BendingMode as BendingMode
from .launch_vehicle import FlexibleCoefficients as FlexibleCoefficients
from .launch_vehicle import LaunchVehicle as LaunchVehicle
from .launch_vehicle import PitchCoefficients as PitchCoefficients
from .launch_vehicle import SloshModel as SloshModel
from .launch_vehicle import load_launch_vehicle as load_launch_vehicle
from .launch_vehicle import perturb as perturb
