"""Gain-scheduled PD / PID autopilots (eq. 2.9, 2.10) and the frozen-time design rule.

Control law (``K_theta = 1``):

.. math::

    \\delta_c = K_A\\big((u_c - \\theta) - K_R \\dot\\theta + K_I \\int (u_c - \\theta)\\,dt\\big)

**Design rule.** At each frozen time the gains place the poles of the rigid simplified
loop ``theta'' = mu_alpha theta + mu_c delta`` (eq. 2.5) at a second-order pair
``(omega, zeta)`` and, for PID, an extra real pole at ``-p``:

* PD: ``s^2 + mu_c K_A K_R s + (mu_c K_A - mu_alpha) = s^2 + 2 zeta omega s + omega^2``,
  so ``K_A = (omega^2 + mu_alpha) / mu_c`` and ``K_R = 2 zeta omega / (mu_c K_A)``.
* PID: ``s^3 + mu_c K_A K_R s^2 + (mu_c K_A - mu_alpha) s + mu_c K_A K_I =
  (s^2 + 2 zeta omega s + omega^2)(s + p)``, so
  ``K_A = (omega^2 + 2 zeta omega p + mu_alpha) / mu_c``,
  ``K_R = (2 zeta omega + p) / (mu_c K_A)`` and ``K_I = omega^2 p / (mu_c K_A)``.

The schedules are computed from the *nominal* vehicle at the design times and
interpolated linearly in between; a perturbed vehicle flies with the nominal schedule.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..sim._schedule import Schedule
from ..vehicles._launch_vehicle import LaunchVehicle
from ._base import AbstractController, Scalar


class GainScheduledPID(AbstractController):
    """Gain-scheduled PID autopilot of eq. (2.10); with ``K_I = 0`` it is the PD of (2.9).

    State: ``[integral of (u_c - theta_m)]`` in rad s.

    Attributes:
        forward_gain: ``K_A(t)`` (rad/rad). rate_gain: ``K_R(t)`` (s).
        integral_gain: ``K_I(t)`` (1/s).
    """

    forward_gain: Schedule
    rate_gain: Schedule
    integral_gain: Schedule

    def init(self) -> Float[Array, " 1"]:
        return jnp.zeros(1)

    def derivative(self, t, state, meas, u_c, delta=None):
        return jnp.reshape(u_c - meas[0], (1,))

    def command(self, t, state, meas, u_c) -> Scalar:
        error = u_c - meas[0]
        inner = error - self.rate_gain(t) * meas[1] + self.integral_gain(t) * state[0]
        return self.forward_gain(t) * inner

    def signals(self, t, state, meas, u_c):
        return {"K_A": self.forward_gain(t), "K_R": self.rate_gain(t), "K_I": self.integral_gain(t)}


def _gains(mu_alpha, mu_c, omega, zeta, pole):
    k_a = (omega**2 + 2 * zeta * omega * pole + mu_alpha) / mu_c
    k_r = (2 * zeta * omega + pole) / (mu_c * k_a)
    k_i = omega**2 * pole / (mu_c * k_a)
    return k_a, k_r, k_i


def design_gain_schedule(
    vehicle: LaunchVehicle,
    times: Float[Array, " k"],
    omega,
    zeta,
    integral_pole=None,
) -> GainScheduledPID:
    """Gain schedules from the frozen-time pole-placement rule (module docstring).

    Args:
        vehicle: the nominal vehicle the gains are designed on.
        times: design times (s), strictly increasing, shape ``(k,)``.
        omega: closed-loop rigid-body natural frequency (rad/s): a number, or one value
            per design time (a time-varying design, section 3.5).
        zeta: its damping ratio, likewise.
        integral_pole: ``p`` (rad/s) of the PID's extra real pole (a number or one per
            design time); ``None`` designs a PD.
    """
    times = jnp.asarray(times, dtype=float)
    coeffs = jax.vmap(vehicle.coefficients)(times)
    pole = 0.0 if integral_pole is None else integral_pole
    k_a, k_r, k_i = _gains(coeffs.mu_alpha, coeffs.mu_c, omega, zeta, pole)
    if not np.all(np.isfinite(np.asarray(k_a))):
        raise ValueError("design_gain_schedule: mu_c vanishes at a design time; gains undefined")
    return GainScheduledPID(Schedule(times, k_a), Schedule(times, k_r), Schedule(times, k_i))
