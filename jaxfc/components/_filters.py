"""Sensor filters between the sampled sensors and the autopilot (bending stabilisation).

The attitude and rate sensors of a flexible launch vehicle see the local rotation of the
structure, eq. (3.17): ``theta_m = theta + sigma_pos q`` and ``rate_m = theta_dot +
sigma_r q_dot``. With the first bending mode's light damping the sensed bending makes the
loop gain at the bending frequency tens of dB above one, so that a rigid-body design
either pumps energy into the mode or, for the other sign of the slopes, is pumped by it
(section 3.1: control-structure interaction). A filter in the sensing path is part of the
autopilot: its states are integrated with the loop and linearised with it by
:func:`jaxfc.analysis.loop_matrices`.

:class:`SlopeBlendingFilter` blends the two sensors so that the bending cancels whatever
the mode's amplitude and sign (section 3.1, "the outputs from these rate sensors are
blended ... so that the bending mode signal is reduced"): the sensors see one mode with
slopes ``sigma_pos`` and ``sigma_r`` at their stations, and the weight
``a = sigma_r / (sigma_r - sigma_pos)`` gives ``a sigma_pos + (1 - a) sigma_r = 0``.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..sim._schedule import Schedule

Scalar = Float[Array, ""]


class AbstractSensorFilter(eqx.Module):
    """A linear dynamic filter from the held measurement ``[theta_m, rate_m]`` (rad, rad/s)
    to what the autopilot sees, ``[theta_f, rate_f]``."""

    @abc.abstractmethod
    def init(self) -> Float[Array, " k"]:
        """The filter state at lift-off (the sensors read zero)."""

    @abc.abstractmethod
    def derivative(self, t: Scalar, x_f: Float[Array, " k"], meas: Float[Array, " 2"]):
        """``x_f'`` for the held measurement ``meas``."""

    @abc.abstractmethod
    def output(self, t: Scalar, x_f: Float[Array, " k"], meas: Float[Array, " 2"]):
        """``[theta_f, rate_f]``, what the autopilot sees (rad, rad/s)."""


class SlopeBlendingFilter(AbstractSensorFilter):
    """Attitude and rate blended so that the sensed bending mode cancels.

    With ``y_1 = theta + sigma_pos q``, ``y_2 = theta_dot + sigma_r q_dot`` and the blend
    weight ``a(t) = sigma_r / (sigma_r - sigma_pos)`` of the nominal vehicle (scheduled over
    flight time; ``a sigma_pos + (1 - a) sigma_r = 0``):

    .. math::

        \\dot\\theta_f &= \\frac{a\\, s\\, y_1 + (1 - a)\\, y_2}{\\tau s + 1}, \\\\
        \\theta_f &= a\\, y_1 + (1 - a) \\frac{y_2 + \\varepsilon y_1}{s + \\varepsilon}.

    The rate is the attitude's derivative and the gyro blended, both through the same lag
    ``tau``; the attitude is the attitude sensor blended with the gyro integrated, the
    integral complemented by the attitude sensor below ``epsilon`` (so gyro noise does not
    random-walk). For the rigid body (``q = 0``) ``theta_f = theta`` exactly and
    ``rate_f = theta_dot / (tau s + 1)``. The bending part of ``rate_f`` is zero, and that
    of ``theta_f`` is ``(1 - a)(sigma_pos - sigma_r) epsilon / (s + epsilon) q``, i.e.
    attenuated by ``epsilon / omega_q`` at the bending frequency. Both hold for any common
    factor on the slopes, which is how a mode-shape error or a sign reversal acts
    (``perturbation.mode_shape``, ``perturbation.sensor_slope``); what the blend does not
    survive is an error in the *ratio* ``sigma_r / sigma_pos``
    (``experiments/ch3_margins.py`` measures how much it tolerates).

    States ``x_f = [x_1, x_2, x_3]``: ``y_1 / (tau s + 1)`` (rad), ``y_2 / (tau s + 1)``
    (rad/s) and ``(y_2 + epsilon y_1) / (s + epsilon)`` (rad).

    Attributes:
        blend: ``a(t)`` (-), a schedule over flight time.
        rate_lag: ``tau`` (s), > 0.
        crossover: ``epsilon`` (rad/s), > 0.
    """

    blend: Schedule
    rate_lag: Scalar
    crossover: Scalar

    def init(self) -> Float[Array, " 3"]:
        return jnp.zeros(3)

    def derivative(self, t, x_f, meas):
        y1, y2 = meas[0], meas[1]
        lag = jnp.stack([y1 - x_f[0], y2 - x_f[1]]) / self.rate_lag
        complement = y2 + self.crossover * (y1 - x_f[2])
        return jnp.concatenate([lag, complement[None]])

    def output(self, t, x_f, meas):
        a = self.blend(t)
        y1 = meas[0]
        rate = a * (y1 - x_f[0]) / self.rate_lag + (1.0 - a) * x_f[1]
        attitude = a * y1 + (1.0 - a) * x_f[2]
        return jnp.stack([attitude, rate])


def slope_blending_filter(
    vehicle, times, rate_lag: float, crossover: float, ratio_error: float = 0.0
) -> SlopeBlendingFilter:
    """The blend of :class:`SlopeBlendingFilter` designed on ``vehicle`` (nominal) at
    ``times`` (s).

    Args:
        vehicle: a :class:`~jaxfc.vehicles.LaunchVehicle` with a bending mode.
        times: design times (s), strictly increasing.
        rate_lag: ``tau`` (s). crossover: ``epsilon`` (rad/s).
        ratio_error: design the blend for ``sigma_r (1 + ratio_error)`` instead of
            ``sigma_r`` (to measure how much a wrong slope ratio the blend tolerates).

    Raises:
        ValueError: if the two sensors see (nearly) the same slope somewhere, so the
            mode cannot be separated from the rigid body.
    """
    times = jnp.asarray(times, dtype=float)
    c = jax.vmap(vehicle.flexible_coefficients)(times)
    s_pos = np.asarray(c.slope_at_attitude_sensor)
    s_r = np.asarray(c.slope_at_rate_sensor) * (1.0 + ratio_error)
    gap = np.abs(s_r - s_pos)
    if np.any(gap < 1e-3 * np.maximum(np.abs(s_r), np.abs(s_pos))):
        i = int(np.argmin(gap))
        raise ValueError(
            f"slope blending: at t = {float(times[i])} s the attitude and rate sensors see "
            f"the same mode slope ({s_pos[i]:.4g} and {s_r[i]:.4g} 1/m); blending cannot "
            "separate the bending mode from the rigid body there"
        )
    blend = Schedule(times, jnp.asarray(s_r / (s_r - s_pos)))
    return SlopeBlendingFilter(blend, jnp.asarray(rate_lag, float), jnp.asarray(crossover, float))
