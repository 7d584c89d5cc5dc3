"""Autopilots: gain-scheduled PD/PID, model-reference adaptive PD/PID and the re-entry
vehicle's MIMO MRAC."""

from .base import AbstractController as AbstractController
from .gain_scheduled import GainScheduledPID as GainScheduledPID
from .gain_scheduled import design_gain_schedule as design_gain_schedule
from .mrac import MRAC as MRAC
from .mrac import adaptive_pd as adaptive_pd
from .mrac import adaptive_pid as adaptive_pid
from .mrac import matching_gains as matching_gains
from .rlv_mrac import RLVAdaptiveAutopilot as RLVAdaptiveAutopilot
from .rlv_mrac import channel_design as channel_design
from .rlv_mrac import channel_poles as channel_poles
