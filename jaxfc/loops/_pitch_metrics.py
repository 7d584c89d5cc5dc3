"""Flight-control metrics accumulated as states of the closed loop.

Integral metrics are extra ODE states, so a batch run needs no time histories and the
gradient of a metric is the gradient of a final state. Running maxima are taken over
every integration step (not only over saved samples).

Each system declares its own metrics (:class:`~jaxfc.sim.Metric`, see
:mod:`jaxfc.sim`). The tables here are those of the pitch loop,
:data:`~jaxfc.loops.PITCH_METRICS`, the metrics of every Monte Carlo study, run,
report and tuning objective, derived from that declaration (it is their one source):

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

from collections.abc import Sequence

import numpy as np

from ..sim._system import Metric, integral_metrics, peak_metrics
from ._pitch import PITCH_METRICS

INTEGRAL_METRICS = tuple(m.name for m in integral_metrics(PITCH_METRICS))
"""The pitch loop's integral metrics, in the order of its ``"metrics"`` state."""
PEAK_METRICS = tuple(m.name for m in peak_metrics(PITCH_METRICS))
"""The pitch loop's peak metrics, in the order of its peak signals."""

ANGLE_METRICS = {m.name for m in PITCH_METRICS if m.angle}
"""The pitch metrics that are angles (or their integrals or rates): rad -> deg in reports."""

UNITS = {m.name: m.report_unit for m in PITCH_METRICS}
"""Pitch metric name -> its unit in reports and configs (degree-based)."""


def to_report_units(metrics: dict, declared: Sequence[Metric] = PITCH_METRICS) -> dict:
    """Convert SI metric values (rad-based) to report units (degree-based): the angles
    of the declaration ``declared`` (default: the pitch loop's) from rad to deg, every
    other value as it is."""
    angles = {m.name for m in declared if m.angle}
    out = {}
    for name, value in metrics.items():
        value = np.asarray(value)
        out[name] = np.degrees(value) if name in angles else value
    return out
