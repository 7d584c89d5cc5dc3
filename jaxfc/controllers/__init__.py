"""Autopilots: gain-scheduled PD/PID, model-reference adaptive PD/PID and the re-entry
vehicle's MIMO MRAC."""

from .base import AbstractController as AbstractController
from .gain_scheduled import (
    GainScheduledPID as GainScheduledPID,
    design_gain_schedule as design_gain_schedule,
)
from .mrac import (
    MRAC as MRAC,
    adaptive_pd as adaptive_pd,
    adaptive_pid as adaptive_pid,
    matching_gains as matching_gains,
)
from .rlv_mrac import (
    RLVAdaptiveAutopilot as RLVAdaptiveAutopilot,
    channel_design as channel_design,
    channel_poles as channel_poles,
)
