"""Physical vehicle descriptions and the plant coefficients derived from them."""

from .launch_vehicle import (
    BENDING_COLUMNS as BENDING_COLUMNS,
    MACH_COLUMNS as MACH_COLUMNS,
    SLOSH_COLUMNS as SLOSH_COLUMNS,
    TIME_COLUMNS as TIME_COLUMNS,
    BendingMode as BendingMode,
    FlexibleCoefficients as FlexibleCoefficients,
    LaunchVehicle as LaunchVehicle,
    PitchCoefficients as PitchCoefficients,
    SloshModel as SloshModel,
    load_launch_vehicle as load_launch_vehicle,
    perturb as perturb,
)
