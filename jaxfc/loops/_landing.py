# ruff: noqa: F722  (jaxtyping shape strings such as " 12" are not forward annotations)
"""Approach and landing of the re-entry vehicle under MIMO MRAC, thesis section 4.4.

The vehicle (HL-20, :mod:`jaxfc.vehicles`) is dropped from a carrier at low dynamic
pressure, pushes over to gain speed, pulls up, glides and flares, following open-loop
guidance programs of angle of attack ``alpha_c(t)`` and bank angle ``phi_c(t)``
(section 4.4.1); wind gusts may act in the alpha and beta channels (section 4.4.3). The
autopilot (:class:`~jaxfc.controllers.RLVAdaptiveAutopilot`) is designed on the
short-period and lateral-directional models of a trim (4.11, 4.23; ``jax.jacfwd``) and
flies the nonlinear 6-DoF model (4.1-4.7, :class:`~jaxfc.plants.RLVPlant`).

Signal flow::

    alpha_c, phi_c --> autopilot --(d_ail, d_e, d_rud)--> mixer --> 3 actuators
        ^                                                 (left/right elevon, rudder)
        |                                                       |
        +-- held full state + air data (alpha, beta) <-- 6-DoF plant <-- gusts

State ``y = {"plant" (12,), "actuator" (3, 2), "controller", "metrics" (4,)}``. Every
surface the autopilot moves has a nonlinear second-order actuator with position, rate
and acceleration limits (:class:`~jaxfc.components.SecondOrderActuator`, one per
surface); the body flaps are held at the mixer's offset. :class:`LandingLoop` is an
:class:`~jaxfc.sim.AbstractSystem`, so a case runs with the same frame scan as every
other study, and a batch with :class:`~jaxfc.sim.BatchedSystem`.

**Metrics** (:data:`LANDING_METRICS`, the loop's own declaration), each over every
integration step: ``tracking_iae`` = integral of
``|alpha_c - alpha| + |phi_c - phi| + |beta|`` (rad s), ``control_effort`` = integral of
the sum of the three actuated surfaces' magnitudes (rad s), ``time_on_position_limit`` /
``time_on_rate_limit`` = time with any of them on its limit (s),
``peak_surface_deflection`` = max over the three of ``|delta_i|`` (rad),
``peak_alpha`` = max ``|alpha|`` (rad), ``peak_surface_rate`` = max over the three of
``|delta_dot_i|`` (rad/s), ``peak_alpha_error`` = max ``|alpha_c - alpha|`` (rad).
:func:`table_metrics` adds the Table 4.2 quantities read off the per-frame history
(steady-state bank error, max sideslip, signed max elevon and rudder deflections) and
the pass/fail verdict.

**Divergence is a result** (:data:`LANDING_STATUS_CHECKS`). A case whose state stops
being finite, or whose alpha leaves the aerodynamic model's envelope, or whose alpha
error, bank error or sideslip exceeds its limit, is flagged (``Status``, in that order
of priority) and frozen; the rest of the batch flies on.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ..components._actuators import SecondOrderActuator
from ..components._commands import TabulatedCommand
from ..controllers._rlv_mrac import RLVAdaptiveAutopilot
from ..plants._rlv import RLVPlant, Wind
from ..sim._system import (
    NON_FINITE,
    AbstractSystem,
    Metric,
    Status,
    StatusCheck,
    first_failure,
    integral_metrics,
)
from ..vehicles._hl20 import (
    ControlMixer,
    surfaces_to_effectors,
)

Scalar = Float[Array, ""]
DEG = np.pi / 180.0

ACTUATED_SURFACES = ("left_wing_flap", "right_wing_flap", "rudder")
"""The surfaces the autopilot moves (``jaxfc.vehicles.SURFACES`` indices 0, 1, 2)."""
ACTUATED = slice(0, 3)
"""The actuated surfaces' places among the vehicle's seven (``jaxfc.vehicles.SURFACES``).
A slice, not an index array: an integer array held by the module was converted under the
precision of the first trace, so a float32 flight after a float64 one failed to trace."""


# --------------------------------------------------------------------------------------
# Gusts
# --------------------------------------------------------------------------------------


class GustTrain(eqx.Module):
    """Discrete ``(1 - cos)`` gusts in the alpha and beta channels (section 4.4.3).

    Gust ``k`` adds ``A_k (1 - cos(2 pi (t - t_k) / T)) / 2`` on ``t_k <= t <= t_k + T``
    to the air-data alpha (and ``B_k ...`` to beta).

    Attributes:
        onset: ``(k,)`` start times, s. duration: ``T``, s.
        alpha: ``(k,)`` peak alpha gusts ``A_k``, rad. beta: ``(k,)`` peak beta gusts, rad.
    """

    onset: Float[Array, " k"]
    duration: Scalar
    alpha: Float[Array, " k"]
    beta: Float[Array, " k"]

    def shape(self, t: Scalar) -> Float[Array, " k"]:
        s = (t - self.onset) / self.duration
        inside = (s >= 0.0) & (s <= 1.0)
        return jnp.where(inside, 0.5 * (1.0 - jnp.cos(2.0 * jnp.pi * s)), 0.0)

    def __call__(self, t: Scalar) -> Wind:
        w = self.shape(t)
        return Wind(jnp.zeros(3), w @ self.alpha, w @ self.beta)


# --------------------------------------------------------------------------------------
# Closed loop
# --------------------------------------------------------------------------------------

# ``alpha_c, phi_c`` the guidance commands, ``alpha, beta`` the air-data angles, ``phi``
# the bank angle; ``delta_i`` the three actuated surfaces (ACTUATED_SURFACES), ``L_i``
# and ``R_i`` their position and rate limits (less LIMIT_TOLERANCE of them).
LANDING_METRICS = (
    Metric(
        "tracking_iae",
        "integral",
        "rad s",
        "deg s",
        True,
        "integral of |alpha_c - alpha| + |phi_c - phi| + |beta|",
    ),
    Metric("control_effort", "integral", "rad s", "deg s", True, "integral of sum_i |delta_i|"),
    Metric("time_on_position_limit", "integral", "s", "s", False, "time with any |delta_i| >= L_i"),
    Metric("time_on_rate_limit", "integral", "s", "s", False, "time with any |delta_dot_i| >= R_i"),
    Metric("peak_surface_deflection", "peak", "rad", "deg", True, "max of max_i |delta_i|"),
    Metric("peak_alpha", "peak", "rad", "deg", True, "max |alpha|"),
    Metric("peak_surface_rate", "peak", "rad/s", "deg/s", True, "max of max_i |delta_dot_i|"),
    Metric("peak_alpha_error", "peak", "rad", "deg", True, "max |alpha_c - alpha|"),
)
"""The landing loop's metrics: the integrands of its ``"metrics"`` state and its peak
signals, in this order."""

LANDING_STATUS_CHECKS = (
    NON_FINITE,
    StatusCheck(
        Status.ANGLE_OF_ATTACK_EXCEEDED, "alpha left the aerodynamic envelope alpha_limits"
    ),
    StatusCheck(
        Status.ATTITUDE_ERROR_EXCEEDED,
        "|alpha_c - alpha| > max_alpha_error, |phi_c - phi| > max_bank_error or |beta| > max_beta",
    ),
)
"""The landing loop's frame-end checks, in priority order."""


class LandingLoop(AbstractSystem):
    """6-DoF plant + mixer + surface actuators + MIMO MRAC + guidance + gusts.

    Attributes:
        plant: the nonlinear 6-DoF model (4.1-4.7).
        mixer: demands ``(d_ail, d_e, d_rud)`` -> surfaces (elevons, rudder).
        actuators: one :class:`SecondOrderActuator` whose leaves have shape ``(3,)``, the
            three actuated surfaces (``ACTUATED_SURFACES``).
        autopilot: the MIMO MRAC.
        alpha_command, bank_command: guidance programs (rad).
        gusts: alpha/beta gusts.
        initial_state: ``(12,)`` plant state at the drop.
        alpha_limits: ``(2,)`` rad; leaving this envelope is a divergence.
        max_alpha_error, max_bank_error, max_beta: rad; exceeding one is a divergence.
        sample_period: static, s: the autopilot's frame.

    It is an :class:`~jaxfc.sim.AbstractSystem` with the metrics
    :data:`LANDING_METRICS` and the status checks :data:`LANDING_STATUS_CHECKS`.
    """

    metrics: ClassVar[tuple[Metric, ...]] = LANDING_METRICS
    status_checks: ClassVar[tuple[StatusCheck, ...]] = LANDING_STATUS_CHECKS

    plant: RLVPlant
    mixer: ControlMixer
    actuators: SecondOrderActuator
    autopilot: RLVAdaptiveAutopilot
    alpha_command: TabulatedCommand
    bank_command: TabulatedCommand
    gusts: GustTrain
    initial_state: Float[Array, " 12"]
    alpha_limits: Float[Array, " 2"]
    max_alpha_error: Scalar
    max_bank_error: Scalar
    max_beta: Scalar
    sample_period: float = eqx.field(static=True)

    # -- jaxfc.sim.AbstractSystem ---------------------------------------------------

    def init(self) -> PyTree[Array]:
        x0 = self.initial_state
        _, alpha, beta = self.plant.air_data(x0, self.gusts(jnp.zeros(())))
        x_lon, x_lat = self.autopilot.channel_states(x0, alpha, beta, jnp.zeros(3))
        return {
            "plant": x0,
            "actuator": jnp.zeros((3, 2)),
            "controller": self.autopilot.init(x_lon, x_lat),
            "metrics": jnp.zeros(len(integral_metrics(self.metrics))),
        }

    def flight_constants(self):
        """The autopilot's Lyapunov matrices (:meth:`RLVAdaptiveAutopilot.flight_constants`)."""
        return self.autopilot.flight_constants()

    def with_constants(self, constants) -> LandingLoop:
        if constants is None:
            return self
        return dataclasses.replace(self, autopilot=self.autopilot.with_constants(constants))

    def sample_noise(self, key, num_frames: int):
        del key  # full-state feedback without sensor noise (section 4.4)
        return jnp.zeros((num_frames, 0))

    def measure(self, t: Scalar, y, noise) -> Float[Array, " 15"]:
        """The held measurement: the plant state, its air-data alpha and beta (4.9) and
        the dynamic pressure (Pa)."""
        x = y["plant"]
        airspeed, alpha, beta = self.plant.air_data(x, self.gusts(t))
        qbar = 0.5 * self.plant.atmosphere.density(x[11]) * airspeed**2
        return jnp.concatenate([x, jnp.stack([alpha, beta, qbar])])

    def commands(self, t: Scalar) -> Float[Array, " 2"]:
        """``(alpha_c, phi_c)``, rad."""
        return jnp.stack([self.alpha_command(t), self.bank_command(t)])

    def _channels(self, y, meas):
        return self.autopilot.channel_states(
            meas[:12], meas[12], meas[13], y["controller"]["integral"]
        )

    def surfaces(self, y) -> Float[Array, " 7"]:
        """All seven surface deflections: actuated ones from the actuators, rad."""
        act = jax.vmap(SecondOrderActuator.deflection)(self.actuators, y["actuator"])
        return self.mixer.surface_offset.at[ACTUATED].set(act)

    def surface_rates(self, y) -> Float[Array, " 3"]:
        return jax.vmap(SecondOrderActuator.rate)(self.actuators, y["actuator"])

    def demand(self, t: Scalar, y, meas) -> Float[Array, " 3"]:
        x_lon, x_lat = self._channels(y, meas)
        return self.autopilot.demand(t, y["controller"], x_lon, x_lat, self.commands(t), meas[14])

    def vector_field(self, t: Scalar, y, meas):
        x = y["plant"]
        cmd = self.commands(t)
        x_lon, x_lat = self._channels(y, meas)
        demand = self.autopilot.demand(t, y["controller"], x_lon, x_lat, cmd, meas[14])
        surface_cmd = self.mixer.surfaces(demand)[ACTUATED]
        act_dot = jax.vmap(SecondOrderActuator.derivative)(
            self.actuators, y["actuator"], surface_cmd
        )
        surfaces = self.surfaces(y)
        x_dot = self.plant.derivative(t, x, surfaces_to_effectors(surfaces), self.gusts(t))
        _, alpha, beta = self.plant.air_data(x, self.gusts(t))
        act = surfaces[ACTUATED]
        on_position, on_rate = jax.tree.map(
            jnp.any, jax.vmap(SecondOrderActuator.on_limits)(self.actuators, y["actuator"])
        )
        metrics_dot = jnp.stack(  # the integrands of LANDING_METRICS, in order
            [
                jnp.abs(cmd[0] - alpha) + jnp.abs(cmd[1] - x[6]) + jnp.abs(beta),
                jnp.sum(jnp.abs(act)),
                on_position.astype(x.dtype),
                on_rate.astype(x.dtype),
            ]
        )
        return {
            "plant": x_dot,
            "actuator": act_dot,
            "controller": self.autopilot.derivative(t, y["controller"], x_lon, x_lat, cmd),
            "metrics": metrics_dot,
        }

    def errors(self, t: Scalar, y) -> Float[Array, " 4"]:
        """``(alpha, alpha_c - alpha, phi_c - phi, beta)``, rad (air-data angles)."""
        x = y["plant"]
        _, alpha, beta = self.plant.air_data(x, self.gusts(t))
        cmd = self.commands(t)
        return jnp.stack([alpha, cmd[0] - alpha, cmd[1] - x[6], beta])

    def peak_signals(self, t: Scalar, y) -> Float[Array, " 4"]:
        """``[max_i |delta_i|, |alpha|, max_i |delta_dot_i|, |alpha_c - alpha|]`` (rad,
        rad/s), the peak metrics of :data:`LANDING_METRICS` in order."""
        err = self.errors(t, y)
        return jnp.stack(
            [
                jnp.max(jnp.abs(self.surfaces(y)[ACTUATED])),
                jnp.abs(err[0]),
                jnp.max(jnp.abs(self.surface_rates(y))),
                jnp.abs(err[1]),
            ]
        )

    def status(self, t: Scalar, y) -> Array:
        """The :class:`~jaxfc.sim.Status` code of ``y`` (int32), by
        :data:`LANDING_STATUS_CHECKS`: non-finite, then the alpha envelope, then the error
        limits."""
        alpha, e_alpha, e_phi, beta = self.errors(t, y)
        exceeded = {
            Status.ANGLE_OF_ATTACK_EXCEEDED: (alpha < self.alpha_limits[0])
            | (alpha > self.alpha_limits[1]),
            Status.ATTITUDE_ERROR_EXCEEDED: (jnp.abs(e_alpha) > self.max_alpha_error)
            | (jnp.abs(e_phi) > self.max_bank_error)
            | (jnp.abs(beta) > self.max_beta),
        }
        return first_failure(y, self.status_checks, exceeded)

    def record(self, t: Scalar, y, meas) -> dict[str, Array]:
        """Signals for time histories (SI)."""
        x = y["plant"]
        airspeed, alpha, beta = self.plant.air_data(x, self.gusts(t))
        cmd = self.commands(t)
        wind = self.gusts(t)
        out = {
            "alpha": alpha,
            "alpha_command": cmd[0],
            "beta": beta,
            "phi": x[6],
            "phi_command": cmd[1],
            "theta": x[7],
            "p": x[3],
            "q": x[4],
            "r": x[5],
            "airspeed": airspeed,
            "altitude": x[11],
            "dynamic_pressure": 0.5 * self.plant.atmosphere.density(x[11]) * airspeed**2,
            "surfaces": self.surfaces(y)[ACTUATED],
            "demand": self.demand(t, y, meas),
            "gust_alpha": wind.gust_alpha,
            "gust_beta": wind.gust_beta,
        }
        out.update(self.autopilot.signals(y["controller"]))
        return out
