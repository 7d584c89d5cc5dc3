"""Equations of motion as Equinox modules."""

from ._base import AbstractPitchPlant as AbstractPitchPlant
from ._rigid_slv import RigidPitchPlant as RigidPitchPlant
from ._rigid_slv import SimplifiedPitchPlant as SimplifiedPitchPlant
from ._flexible_slv import FlexiblePitchPlant as FlexiblePitchPlant
from ._rlv import body_from_ned as body_from_ned
from ._rlv import RLVPlant as RLVPlant
from ._rlv import STANDARD_GRAVITY as STANDARD_GRAVITY
from ._rlv import STATE_NAMES as STATE_NAMES
from ._rlv import Wind as Wind
