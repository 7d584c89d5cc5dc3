"""Flight-control metrics accumulated as states of the closed loop.

Integral metrics are extra ODE states, so a batch run needs no time histories and the
gradient of a metric is the gradient of a final state. Running maxima are taken over
every integration step (not only over saved samples).

============================  =================================  ===========
name                          definition                         unit (SI)
============================  =================================  ===========
``iae``                       integral of ``|u_c - theta|``      rad s
``control_effort``            integral of ``|delta|``            rad s
``time_on_position_limit``    time with ``|delta| >= L``         s
``time_on_rate_limit``        time with ``|delta_dot| >= R``     s
``peak_deflection``           max ``|delta|``                    rad
``peak_alpha``                max ``|alpha|``                    rad
``peak_deflection_rate``      max ``|delta_dot|``                rad/s
``peak_attitude_error``       max ``|u_c - theta|``              rad
============================  =================================  ===========

Reports and configs use degrees; :func:`to_report_units` converts once, at the edge.
"""

from __future__ import annotations

import numpy as np

from .system import LIMIT_TOLERANCE as LIMIT_TOLERANCE
from .system import Status as Status

INTEGRAL_METRICS = ("iae", "control_effort", "time_on_position_limit", "time_on_rate_limit")
PEAK_METRICS = ("peak_deflection", "peak_alpha", "peak_deflection_rate", "peak_attitude_error")

ANGLE_METRICS = {
    "iae",
    "control_effort",
    "peak_deflection",
    "peak_alpha",
    "peak_deflection_rate",
    "peak_attitude_error",
}

UNITS = {
    "iae": "deg s",
    "control_effort": "deg s",
    "time_on_position_limit": "s",
    "time_on_rate_limit": "s",
    "peak_deflection": "deg",
    "peak_alpha": "deg",
    "peak_deflection_rate": "deg/s",
    "peak_attitude_error": "deg",
}


def to_report_units(metrics: dict) -> dict:
    """Convert SI metric values (rad-based) to report units (degree-based)."""
    out = {}
    for name, value in metrics.items():
        value = np.asarray(value)
        out[name] = np.degrees(value) if name in ANGLE_METRICS else value
    return out
