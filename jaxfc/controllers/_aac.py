"""Adaptive augmenting control (AAC): a multiplicative forward-loop gain on the baseline.

The adaptive augmenting control of NASA's Space Launch System (Orr and VanZwieten,
"Robust, Practical Adaptive Control for Launch Vehicles", AIAA GNC 2012; Wall, Orr and
VanZwieten, "Space Launch System Implementation of Adaptive Augmenting Control", AAS
2014) leaves the classical gain-scheduled autopilot as it is and multiplies its command
by one adapted gain ``k_T``. The gain grows when the vehicle does not follow a reference
model of the nominal loop, falls when parasitic dynamics (slosh, bending) appear in the
control signal, and leaks back to the baseline (``k_T = 1``) when neither happens. Its
limits map onto classical gain margins.

**The law implemented here** (SI units; the configs state the gains per deg^2):

* Command: ``delta_c = k_T u_B``, with ``u_B`` (rad) the baseline autopilot's command
  (:class:`~jaxfc.controllers.GainScheduledPID`, its gains untouched).
* Performance error: ``y_pe' = omega_pe ((theta_m - theta) - y_pe)`` (rad), the
  low-passed difference between the attitude of a reference model driven by the same
  command ``u_c`` and the attitude the autopilot sees (the low-pass keeps the sensed
  slosh and bending out of the growth term); the reference model is
  :class:`BaselineLoopReference` (the baseline autopilot flying the nominal rigid
  simplified plant, ``theta'' = mu_alpha(t) theta + mu_c(t) delta``) or any
  :class:`~jaxfc.components.AbstractReferenceModel` whose first state is the attitude.
  Since ``e = u_c - theta``, ``theta_m - theta`` is also ``e - e_m``, the attitude
  error against the model's.
* Spectral damper: the command is high-pass filtered, squared and low-pass filtered,

  ``x_h' = omega_h (delta_c - x_h)``, ``h = delta_c - x_h`` (rad; ``h = s / (s + omega_h)``
  of ``delta_c``),

  ``y_sd' = omega_l (h^2 - y_sd)`` (rad^2), acting above a threshold ``y_0`` (rad^2):
  ``d = max(y_sd - y_0, 0)``, so that the noise floor of the sensors alone does not lower
  the gain (``y_0 = 0``: the plain damper).
* Gain: ``k_T' = a y_pe^2 (k_max - k_T) - beta d (k_T - k_min) - K_L (k_T - k_0)``,
  ``a`` and ``beta`` in 1/(rad^2 s), ``K_L`` in 1/s, ``k_0`` the leakage target (1, the
  baseline). ``k_T(0) = k_0``; every filter starts at 0.

**The gain is updated once per autopilot frame**, as the flight computer does, and held
over the frame. The law is linear in ``k_T``,
``k_T' = -lambda (k_T - k*)`` with ``lambda = a y_pe^2 + beta d + K_L >= 0`` and
``k* = (a y_pe^2 k_max + beta d k_min + K_L k_0) / lambda``, so with ``y_pe`` and
``d`` held at their values at the sample it is integrated exactly over the frame
``T``:

``k_T(t + T) = k_T(t) + (1 - exp(-lambda T)) (k* - k_T(t))``.

The new gain is a convex combination of the old one and ``k*``, itself a convex
combination of ``k_max``, ``k_min`` and ``k_0``: with ``k_min <= k_0 <= k_max`` and
``a, beta, K_L >= 0``, ``k_T`` never leaves ``[k_min, k_max]``, however large the errors
(``lambda T`` reaches the hundreds when a bending mode diverges, where an explicit step
of the continuous law would overshoot the limits by orders of magnitude), and no clip is
needed. The filters are continuous states integrated with the loop.

The three terms are the parts of the SLS law as the references describe it: growth with
the squared performance error, weighted by the distance to the upper limit; reduction
with the spectral damper's output, weighted by the distance to the lower limit; leakage
to the baseline gain. Flight details (a scheduled adaptation gain, filters of higher
order tuned to the vehicle's modes, the flight software's own thresholds) are not
modelled: every filter here is first order, and the damper's threshold ``y_0`` and the
low-pass of the performance error are this implementation's choices.

Example::

    baseline = design_gain_schedule(vehicle, times, 3.5, 0.7, 3.5)
    aac = adaptive_augmenting_control(
        vehicle, baseline, adaptation_gain=1.6e6, damper_gain=1.6e5,
        highpass=10.0, lowpass=2.0, performance_lowpass=1.0, leakage=0.5,
        gain_limits=(0.5, 2.0), damper_threshold=1.5e-5,
    )
    state = aac.init()  # {"baseline", "reference", "performance", "highpass", "damper", "gain"}
"""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree

from ..components._reference import AbstractReferenceModel
from ..sim._schedule import Schedule
from ..vehicles._launch_vehicle import LaunchVehicle
from ._base import AbstractController, Scalar
from ._gain_scheduled import GainScheduledPID
from ._tabulated import TabulatedAutopilot


class BaselineLoopReference(AbstractReferenceModel):
    """The nominal baseline loop as a reference model: the baseline autopilot flying the
    nominal rigid simplified plant ``theta'' = mu_alpha(t) theta + mu_c(t) delta``
    (eq. 2.5) with a perfect actuator and perfect sensors.

    States ``[theta_m (rad), theta_m_dot (rad/s), x_Im (rad s)]``, ``x_Im' = u_c -
    theta_m`` (the baseline's own integrator). With ``g = mu_c K_A``:

    ``A_m = [[0, 1, 0], [mu_alpha - g, -g K_R, g K_I], [-1, 0, 0]]``, ``B_m = [0, g, 1]``.

    At each frozen time its poles are the baseline design's (the pole-placement rule of
    :func:`~jaxfc.controllers.design_gain_schedule`); its zero is the baseline's.

    Attributes:
        baseline: the baseline autopilot (the same gains as the one it models).
        mu_alpha: ``mu_alpha(t)`` of the nominal vehicle (1/s^2).
        mu_c: ``mu_c(t)`` of the nominal vehicle (1/s^2).
    """

    baseline: GainScheduledPID
    mu_alpha: Schedule
    mu_c: Schedule

    @property
    def size(self) -> int:
        return 3

    def matrices(self, t: Scalar) -> tuple[Float[Array, "3 3"], Float[Array, " 3"]]:
        b = self.baseline
        k_a, k_r, k_i = b.forward_gain(t), b.rate_gain(t), b.integral_gain(t)
        g = self.mu_c(t) * k_a
        zero, one = jnp.zeros_like(g), jnp.ones_like(g)
        a = jnp.stack(
            [
                jnp.stack([zero, one, zero]),
                jnp.stack([self.mu_alpha(t) - g, -g * k_r, g * k_i]),
                jnp.stack([-one, zero, zero]),
            ]
        )
        return a, jnp.stack([zero, g, one])

    def derivative(self, t: Scalar, x_m: Float[Array, " 3"], u_c: Scalar) -> Float[Array, " 3"]:
        # The baseline's own law on the model's state: the same numbers as A_m x + B_m u_c.
        delta = self.baseline.command(t, x_m[2:], x_m[:2], u_c)
        accel = self.mu_alpha(t) * x_m[0] + self.mu_c(t) * delta
        return jnp.stack([x_m[1], accel, u_c - x_m[0]])


def baseline_loop_reference(
    vehicle: LaunchVehicle, baseline: GainScheduledPID
) -> BaselineLoopReference:
    """The :class:`BaselineLoopReference` of ``baseline`` on the nominal ``vehicle``, its
    coefficients tabulated at the baseline's design times."""
    times = baseline.forward_gain.knots
    coeffs = jax.vmap(vehicle.coefficients)(times)
    return BaselineLoopReference(
        baseline, Schedule(times, coeffs.mu_alpha), Schedule(times, coeffs.mu_c)
    )


class TabulatedLoopReference(AbstractReferenceModel):
    """The nominal loop of a tabulated baseline (:class:`~jaxfc.controllers.TabulatedAutopilot`)
    as a reference model: its attitude and rate gains flying the nominal rigid simplified
    plant ``theta'' = mu_alpha(t) theta + mu_c(t) delta`` with a perfect actuator and
    perfect sensors; the table's filter chain, delay and drift terms are not in it (the
    ideal loop the baseline's gains are meant to give).

    States ``[theta_m (rad), theta_m_dot (rad/s)]``; with ``g = mu_c K_theta``:
    ``A_m = [[0, 1], [mu_alpha - g, -mu_c K_theta_dot]]``, ``B_m = [0, g]``.

    Attributes:
        gains: the baseline's gain table (:attr:`TabulatedAutopilot.gains`).
        mu_alpha: ``mu_alpha(t)`` of the nominal vehicle (1/s^2).
        mu_c: ``mu_c(t)`` of the nominal vehicle (1/s^2).
    """

    gains: Schedule
    mu_alpha: Schedule
    mu_c: Schedule

    @property
    def size(self) -> int:
        return 2

    def matrices(self, t: Scalar) -> tuple[Float[Array, "2 2"], Float[Array, " 2"]]:
        k = self.gains(t)
        mu_c = self.mu_c(t)
        g = mu_c * k[0]
        zero, one = jnp.zeros_like(g), jnp.ones_like(g)
        a = jnp.stack([jnp.stack([zero, one]), jnp.stack([self.mu_alpha(t) - g, -mu_c * k[1]])])
        return a, jnp.stack([zero, g])


def tabulated_loop_reference(
    vehicle: LaunchVehicle, baseline: TabulatedAutopilot
) -> TabulatedLoopReference:
    """The :class:`TabulatedLoopReference` of ``baseline`` on the nominal ``vehicle``, its
    coefficients tabulated at the gain table's times."""
    times = baseline.gains.knots
    coeffs = jax.vmap(vehicle.coefficients)(times)
    return TabulatedLoopReference(
        baseline.gains, Schedule(times, coeffs.mu_alpha), Schedule(times, coeffs.mu_c)
    )


class AdaptiveAugmentingControl(AbstractController):
    """Adaptive augmenting control (module docstring): the baseline's command times an
    adapted forward-loop gain ``k_T``.

    State ``{"baseline": (1,), "reference": x_m, "performance": y_pe (1,), "highpass":
    x_h (1,), "damper": y_sd (1,), "gain": k_T (1,)}`` (rad s, reference-model units,
    rad, rad, rad^2, -); ``k_T`` changes only at the samples (:meth:`at_sample`).

    Attributes:
        baseline: the autopilot whose command is multiplied: a gain-scheduled PD/PID, or
            the tabulated baseline (:class:`~jaxfc.controllers.TabulatedAutopilot`).
        reference: the reference model of the nominal loop, driven by ``u_c``, its first
            state the attitude (rad).
        adaptation_gain: ``a`` (1/(rad^2 s)), >= 0.
        damper_gain: ``beta`` (1/(rad^2 s)), >= 0.
        highpass: the spectral damper's high-pass corner ``omega_h`` (rad/s), > 0.
        lowpass: its low-pass corner ``omega_l`` (rad/s), > 0.
        damper_threshold: ``y_0`` (rad^2), >= 0.
        performance_lowpass: the performance error's low-pass corner ``omega_pe``
            (rad/s), > 0.
        leakage: ``K_L`` (1/s), >= 0.
        leakage_target: ``k_0`` (-), in ``[k_min, k_max]``; also ``k_T(0)``.
        gain_min: ``k_min`` (-), > 0. gain_max: ``k_max`` (-), > ``k_min``.
    """

    baseline: GainScheduledPID | TabulatedAutopilot
    reference: AbstractReferenceModel
    adaptation_gain: Scalar
    damper_gain: Scalar
    highpass: Scalar
    lowpass: Scalar
    damper_threshold: Scalar
    performance_lowpass: Scalar
    leakage: Scalar
    leakage_target: Scalar
    gain_min: Scalar
    gain_max: Scalar

    sampled: ClassVar[bool] = True

    @property
    def navigated(self) -> bool:
        """Whether the baseline has drift terms (the loop then hands the autopilot the
        lateral drift velocity too)."""
        return bool(getattr(self.baseline, "navigated", False))

    def init(self) -> PyTree[Array]:
        zero = jnp.zeros(1)
        return {
            "baseline": self.baseline.init(),
            "reference": self.reference.init(),
            "performance": zero,
            "highpass": zero,
            "damper": zero,
            "gain": jnp.reshape(self.leakage_target, (1,)) + zero,
        }

    def baseline_command(self, t, state, meas, u_c) -> Scalar:
        """``u_B`` (rad), the baseline autopilot's command."""
        return self.baseline.command(t, state["baseline"], meas, u_c)

    def command(self, t, state, meas, u_c) -> Scalar:
        return state["gain"][0] * self.baseline_command(t, state, meas, u_c)

    def attitude_difference(self, state, meas) -> Scalar:
        """``theta_m - theta`` (rad), the performance error before its low-pass."""
        return state["reference"][0] - meas[0]

    def gain_law(self, state) -> tuple[Scalar, Scalar]:
        """``(lambda, lambda k*)`` of ``k_T' = -lambda k_T + lambda k*`` (1/s)."""
        growth = self.adaptation_gain * state["performance"][0] ** 2
        excess = jnp.maximum(state["damper"][0] - self.damper_threshold, 0.0)
        damping = self.damper_gain * excess
        rate = growth + damping + self.leakage
        drive = growth * self.gain_max + damping * self.gain_min
        return rate, drive + self.leakage * self.leakage_target

    def gain_rate(self, state) -> Scalar:
        """``k_T'`` (1/s) of the continuous law at ``state``."""
        rate, drive = self.gain_law(state)
        return drive - rate * state["gain"][0]

    def at_sample(self, t, state, meas, u_c, period):
        """``k_T`` after one frame of ``period`` s of the law, integrated exactly with
        ``y_pe`` and ``y_sd`` held (module docstring)."""
        rate, drive = self.gain_law(state)
        x = rate * period
        # (1 - exp(-x)) / x, its limit 1 at x -> 0 taken without a 0/0 in either branch.
        safe = jnp.where(x > 1e-6, x, 1.0)
        weight = jnp.where(x > 1e-6, -jnp.expm1(-safe) / safe, 1.0 - 0.5 * x)
        gain = state["gain"] + weight * period * (drive - rate * state["gain"])
        return {**state, "gain": gain}

    def derivative(self, t, state, meas, u_c, delta=None):
        high = self.command(t, state, meas, u_c) - state["highpass"][0]
        return {
            "baseline": self.baseline.derivative(t, state["baseline"], meas, u_c),
            "reference": self.reference.derivative(t, state["reference"], u_c),
            "performance": jnp.reshape(
                self.performance_lowpass
                * (self.attitude_difference(state, meas) - state["performance"][0]),
                (1,),
            ),
            "highpass": jnp.reshape(self.highpass * high, (1,)),
            "damper": jnp.reshape(self.lowpass * (high**2 - state["damper"][0]), (1,)),
            "gain": jnp.zeros_like(state["gain"]),  # held over the frame
        }

    def signals(self, t, state, meas, u_c):
        return {
            **self.baseline.signals(t, state["baseline"], meas, u_c),
            "theta_ref": state["reference"][0],
            "k_T": state["gain"][0],
            "performance_error": state["performance"][0],
            "spectral_damper": state["damper"][0],
            "baseline_command": self.baseline_command(t, state, meas, u_c),
        }


def adaptive_augmenting_control(
    vehicle: LaunchVehicle,
    baseline: GainScheduledPID | TabulatedAutopilot,
    adaptation_gain,
    damper_gain,
    highpass,
    lowpass,
    performance_lowpass,
    leakage,
    gain_limits,
    damper_threshold=0.0,
    leakage_target=1.0,
    reference: AbstractReferenceModel | None = None,
) -> AdaptiveAugmentingControl:
    """AAC on ``baseline``, by default with the :class:`BaselineLoopReference` (a
    gain-scheduled baseline) or the :class:`TabulatedLoopReference` (a tabulated one) of
    the nominal ``vehicle``.

    Args:
        vehicle: the nominal vehicle (for the default reference model).
        baseline: the gain-scheduled or the tabulated autopilot.
        adaptation_gain: ``a`` (1/(rad^2 s)). damper_gain: ``beta`` (1/(rad^2 s)).
        highpass, lowpass: the spectral damper's corners (rad/s).
        performance_lowpass: the performance error's low-pass corner (rad/s).
        leakage: ``K_L`` (1/s).
        gain_limits: ``(k_min, k_max)``.
        damper_threshold: ``y_0`` (rad^2).
        leakage_target: ``k_0`` (default 1, the baseline).
        reference: another reference model (first state the attitude), or ``None``.
    """
    f = lambda x: jnp.asarray(x, dtype=float)  # noqa: E731
    if reference is None and isinstance(baseline, TabulatedAutopilot):
        reference = tabulated_loop_reference(vehicle, baseline)
    elif reference is None:
        reference = baseline_loop_reference(vehicle, baseline)
    k_min, k_max = gain_limits
    return AdaptiveAugmentingControl(
        baseline,
        reference,
        f(adaptation_gain),
        f(damper_gain),
        f(highpass),
        f(lowpass),
        f(damper_threshold),
        f(performance_lowpass),
        f(leakage),
        f(leakage_target),
        f(k_min),
        f(k_max),
    )
