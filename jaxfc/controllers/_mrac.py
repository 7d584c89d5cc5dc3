"""Model-reference adaptive control: a generic state-feedback MRAC and the pitch autopilots.

**Generic MRAC** (thesis 3.18-3.26), :class:`StateFeedbackMRAC`. For any plant

    ``x' = A x + B Lambda (u + theta^T Phi(x)) + B_m u_c + xi(t)``,   ``||xi|| <= xi_max``

with ``n`` states, ``m`` inputs, unknown ``A``, ``theta`` and diagonal ``Lambda > 0``
(control effectiveness, absorbed into the adapted gains and the rates), known input
direction ``B`` ``(n, m)`` and a user regressor ``Phi(x, u_c)`` ``(p,)`` that spans the
matching terms (``K_x^T x``, the command feed-forward, the matched uncertainty), the
control ``u = Theta^T Phi`` with ``e = x - x_m`` obeys

    ``e' = A_m e + B Lambda (Theta - Theta*)^T Phi + xi``                    (3.23)

and the update law (:mod:`jaxfc.adaptation`) sets ``Theta'``; the quadratic law
``Theta' = -Gamma Phi e^T P B`` (3.26 in jaxfc's sign) gives ``V' = -e^T Q e + 2 e^T P xi``.
The reference model ``x_m' = A_m x_m + B_m u_c`` (3.19) must have ``n`` states.

Example (a double integrator with an unknown gain, tracking a second-order model)::

    ref = SecondOrderReference(jnp.array(2.0), jnp.array(0.8))
    mrac = StateFeedbackMRAC(
        reference=ref,
        law=ProjectionLaw(QuadraticLaw(jnp.full(3, 5.0)), jnp.array([10.0]), jnp.array(0.1)),
        regressor=StateCommandRegressor(negate_state=True, include_command=True),
        input_matrix=jnp.array([[0.0], [1.0]]),
        q_weight=jnp.eye(2),
        initial_gains=jnp.zeros((3, 1)),
    )
    state = mrac.init()
    u = mrac.command(t, state, x, u_c)            # (m,) = Theta^T Phi(x, u_c)
    state_dot = mrac.derivative(t, state, x, u_c)  # {"reference": x_m', "gains": Theta'}

**Pitch autopilots** (sections 2.3.2.1, 2.3.2.2), :class:`MRAC`, built on the generic one:

Adaptive PD (eq. 2.14-2.30): ``u = -K^T x + L u_c`` with ``x = [theta, theta_dot]``,
written as ``u = Theta^T Phi`` with ``Theta = [K; L]`` and ``Phi = [-x, u_c]``; the
reference model is second order.

Adaptive PID (eq. 2.32-2.37, A.5): the integrator ``x_I' = theta - u_c`` augments the
state, ``u = K_1^T x + K_I x_I = Theta^T Phi`` with ``Phi = [x, x_I]``, and the
reference model is the third-order :class:`~jaxfc.components.IntegralReference`.
When that reference model has the zero-lag command path, the regressor gains the
command, ``Phi = [x, x_I, u_c]``, and ``Theta`` a feed-forward gain to match it.

In both, ``e = x_aug - x_m`` and the update law receives ``P B`` with ``P`` solving
``A_m^T P + P A_m = -Q`` and ``B`` the known input direction ``[0, 1(, 0)]``: the
unknown control effectiveness ``mu_c > 0`` is absorbed into ``Gamma`` (the usual MRAC
assumption that only its sign is known).

With a time-varying reference model (``omega_m(t)``, ``zeta_m(t)`` at knots, section 3.5;
:mod:`jaxfc.components`) ``A_m``, ``B_m`` and ``P`` are evaluated at each ``t``, and the
initial gains match the model at the design time (:func:`matching_gains`); the ideal
gains then move with the model as well as with the vehicle, which the update law tracks.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PyTree

from ..adaptation._base import AbstractUpdateLaw, AdaptationContext, law_chain
from ..adaptation._mu_modification import PositiveMuModification
from ..adaptation._projection import ProjectionLaw
from ..components._reference import AbstractReferenceModel, IntegralReference, SecondOrderReference
from ..sim._linalg import solve_lyapunov, vecmat
from ..vehicles._launch_vehicle import LaunchVehicle
from ._base import AbstractController, Scalar

Regressor = Callable[[Float[Array, " n"], Float[Array, "*c"]], Float[Array, " p"]]


class StateCommandRegressor(eqx.Module):
    """``Phi(x, u_c) = [+-x, u_c]``: state feedback with optional command feed-forward.

    Attributes:
        negate_state: static; ``True`` for ``-x`` (the ``u = -K^T x + L u_c`` form).
        include_command: static; append the command (flattened) after the state.
    """

    negate_state: bool = eqx.field(static=True)
    include_command: bool = eqx.field(static=True)

    def __call__(self, x: Float[Array, " n"], u_c: Float[Array, "*c"]) -> Float[Array, " p"]:
        parts = [-x if self.negate_state else x]
        if self.include_command:
            parts.append(jnp.reshape(u_c, (-1,)))
        return jnp.concatenate(parts) if len(parts) > 1 else parts[0]


class StateFeedbackMRAC(eqx.Module):
    """Generic state-feedback MRAC, ``u = Theta^T Phi(x, u_c)`` (3.18-3.26).

    State ``{"reference": x_m (n,), "gains": Theta (p, m)}``. Inputs: the state (or its
    estimate) ``x`` and the command ``u_c`` (whatever the reference model takes).

    The tracked state is ``x`` itself, or ``x[tracked]`` when the plant has more states
    than the reference model: a flexible vehicle's estimate ``[theta, theta_dot, tau,
    tau_dot, q, q_dot]`` tracked on ``tracked=(0, 1)``, with the slosh and bending
    coupling acting on the rigid error as the bounded ``xi`` of (3.18) and the regressor
    free to read every state.

    Attributes:
        reference: the reference model, ``n`` states, ``A_m`` Hurwitz.
        law: the parameter update law.
        regressor: ``Phi(x, u_c) -> (p,)`` of the *full* ``x``, a function or an Equinox
            module (whose array leaves may be tuned).
        input_matrix: the known input direction ``B`` in the tracked states, ``(n, m)``.
        q_weight: ``Q`` of ``A_m^T P + P A_m = -Q``, ``(n, n)`` symmetric positive definite.
        initial_gains: ``Theta(t0)``, ``(p, m)``; also the design point ``Theta_0`` the
            barrier law measures deviations from.
        tracked: static; indices of ``x`` the reference model describes (``None``: all).
        lyapunov: ``None``, or ``P`` already solved for a time-invariant reference model
            (what :meth:`MRAC.flight_constants` computes once per flight) or held over
            a frame; it must be the solution for ``reference`` and ``q_weight``.
    """

    reference: AbstractReferenceModel
    law: AbstractUpdateLaw
    regressor: Regressor
    input_matrix: Float[Array, "n m"]
    q_weight: Float[Array, "n n"]
    initial_gains: Float[Array, "p m"]
    tracked: tuple[int, ...] | None = eqx.field(static=True, default=None)
    lyapunov: Float[Array, "n n"] | None = None

    def __check_init__(self):
        n, (rows, m) = self.reference.size, self.input_matrix.shape
        if rows != n or self.q_weight.shape != (n, n) or self.initial_gains.shape[1] != m:
            raise ValueError(
                f"StateFeedbackMRAC: reference model has {n} states, input_matrix is "
                f"{self.input_matrix.shape}, q_weight {self.q_weight.shape}, initial_gains "
                f"{self.initial_gains.shape}; need B (n, m), Q (n, n), Theta (p, m)"
            )

    def init(self) -> PyTree[Array]:
        return {"reference": self.reference.init(), "gains": self.initial_gains}

    def lyapunov_matrix(self, t: Scalar) -> Float[Array, "n n"]:
        """``P`` with ``A_m(t)^T P + P A_m(t) = -Q`` (eq. 2.21)."""
        if self.lyapunov is not None:
            return self.lyapunov
        a_m, _ = self.reference.matrices(t)
        return solve_lyapunov(a_m, self.q_weight)

    def tracking_error(self, state: PyTree[Array], x: Float[Array, " N"]) -> Float[Array, " n"]:
        """``e = x - x_m`` (3.22), on the tracked states."""
        # Static indices as slices: an index array would be a gather per case.
        tracked = x if self.tracked is None else jnp.stack([x[i] for i in self.tracked])
        return tracked - state["reference"]

    def context(self, t: Scalar, state: PyTree[Array], x, u_c) -> AdaptationContext:
        """What the update law reads at ``t``."""
        return AdaptationContext(
            error=self.tracking_error(state, x),
            regressor=self.regressor(x, u_c),
            lyapunov_matrix=self.lyapunov_matrix(t),
            input_matrix=self.input_matrix,
            nominal_gains=self.initial_gains,
        )

    def derivative(self, t: Scalar, state: PyTree[Array], x, u_c) -> PyTree[Array]:
        return {
            "reference": self.reference.derivative(t, state["reference"], u_c),
            "gains": self.law.derivative(state["gains"], self.context(t, state, x, u_c)),
        }

    def command(self, t: Scalar, state: PyTree[Array], x, u_c) -> Float[Array, " m"]:
        """``u = Theta^T Phi(x, u_c)`` (3.20), ``(m,)``."""
        return vecmat(self.regressor(x, u_c), state["gains"])


class MRAC(AbstractController):
    """Model-reference adaptive pitch autopilot (PD or PID) on :class:`StateFeedbackMRAC`.

    State: ``{"reference": x_m, "gains": Theta (p, 1), "integral": x_I (1,)}``, and with
    saturation avoidance ``"saturation": {"actuator": x_act (1, 2), "deficiency_gain":
    K_u (1, 1)}``.

    **Saturation avoidance** (positive mu-modification, eq. 3.59-3.73,
    :mod:`jaxfc.adaptation`). The adaptive law's linear command
    ``u_lin = Theta^T Phi`` drives the controller's own projection-limited actuator model,
    whose output ``delta_lin`` never leaves the safe limits; the real actuator is sent
    ``delta_c = (u_lin + mu delta_lin) / (1 + mu)`` (3.67); the reference model is told
    what the actuator did not deliver, ``x_m' += B K_u Delta u`` with ``Delta u = delta -
    u_lin`` and ``delta`` the applied (measured) deflection (3.69); and ``K_u`` adapts by
    (3.73). ``K_u(0)`` is the nominal control effectiveness ``mu_c`` at the design time,
    since ``B = [0, 1(, 0)]`` carries none.

    Attributes:
        reference: the reference model (2 states for PD, 3 for PID).
        law: the parameter update law.
        q_weight: ``Q`` of the Lyapunov equation (n x n, symmetric positive definite).
        initial_gains: ``Theta(t0)``, shape ``(p, 1)``.
        integral_action: static; ``True`` for the adaptive PID.
        saturation_avoidance: ``None`` or the
            :class:`~jaxfc.adaptation.PositiveMuModification` (one channel).
        lyapunov: ``None`` (``P`` solved where it is used), or ``P`` as
            :meth:`flight_constants` (time-invariant model) or :meth:`frame_constants`
            (scheduled model) solve it, set by :func:`jaxfc.sim.simulate` for the
            flight or the frame (see :meth:`AbstractController.flight_constants`).
    """

    reference: AbstractReferenceModel
    law: AbstractUpdateLaw
    q_weight: Float[Array, "n n"]
    initial_gains: Float[Array, "p 1"]
    integral_action: bool = eqx.field(static=True)
    saturation_avoidance: PositiveMuModification | None = None
    lyapunov: Float[Array, "n n"] | None = None

    def flight_constants(self) -> Float[Array, "n n"] | None:
        """``P`` of a time-invariant reference model, solved once for the flight (the
        9x9 Kronecker solve of the PID's Lyapunov equation is otherwise repeated at
        every vector-field evaluation); ``None`` for a scheduled model."""
        if self.reference.time_varying:
            return None
        a_m, _ = self.reference.matrices(jnp.zeros(()))
        return solve_lyapunov(a_m, self.q_weight)

    def frame_constants(self, t: Scalar) -> Float[Array, "n n"] | None:
        """``P(t)`` of a scheduled reference model at the frame's start ``t``, held over
        the frame (the schedule's knots are seconds apart, a frame is milliseconds);
        ``None`` for a time-invariant model, whose ``P`` is a flight constant."""
        if not self.reference.time_varying:
            return None
        a_m, _ = self.reference.matrices(t)
        return solve_lyapunov(a_m, self.q_weight)

    def with_constants(self, constants) -> MRAC:
        if constants is None:
            return self
        return eqx.tree_at(lambda m: m.lyapunov, self, constants, is_leaf=lambda x: x is None)

    def core(self) -> StateFeedbackMRAC:
        """The generic MRAC on the (integral-augmented) measurement."""
        if self.integral_action:  # integral action implies an IntegralReference
            phi = StateCommandRegressor(False, self.reference.zero_lag)
        else:
            phi = StateCommandRegressor(True, True)
        return StateFeedbackMRAC(
            self.reference,
            self.law,
            phi,
            self.input_direction(),
            self.q_weight,
            self.initial_gains,
            lyapunov=self.lyapunov,
        )

    def init(self):
        state = {
            "reference": self.reference.init(),
            "gains": self.initial_gains,
            "integral": jnp.zeros(1),
        }
        if self.saturation_avoidance is not None:
            state["saturation"] = self.saturation_avoidance.init()
        return state

    def _augmented(self, state, meas):
        if self.integral_action:
            return jnp.concatenate([meas, state["integral"]])
        return meas

    def regressor(self, state, meas, u_c) -> Float[Array, " p"]:
        """``Phi``: ``[-theta, -rate, u_c]`` (PD), ``[theta, rate, x_I]`` (PID) or
        ``[theta, rate, x_I, u_c]`` (PID with a zero-lag reference model)."""
        return self.core().regressor(self._augmented(state, meas), u_c)

    def lyapunov_matrix(self, t: Scalar) -> Float[Array, "n n"]:
        return self.core().lyapunov_matrix(t)

    def input_direction(self) -> Float[Array, "n 1"]:
        return jnp.zeros((self.reference.size, 1)).at[1, 0].set(1.0)

    def tracking_error(self, state, meas) -> Float[Array, " n"]:
        return self.core().tracking_error(state, self._augmented(state, meas))

    def derivative(self, t, state, meas, u_c, delta=None):
        core, x = self.core(), self._augmented(state, meas)
        out = {**core.derivative(t, state, x, u_c), "integral": jnp.reshape(meas[0] - u_c, (1,))}
        mod = self.saturation_avoidance
        if mod is None:
            return out
        if delta is None:
            raise TypeError("MRAC with saturation avoidance: derivative needs the deflection")
        u_lin, applied = core.command(t, state, x, u_c), jnp.reshape(delta, (1,))
        sat = state["saturation"]
        correction = mod.reference_correction(sat, core.input_matrix, applied, u_lin)
        out["reference"] = out["reference"] + correction
        out["saturation"] = mod.derivative(sat, u_lin, applied, core.context(t, state, x, u_c))
        return out

    def linear_command(self, t, state, meas, u_c) -> Scalar:
        """``u_lin = Theta^T Phi`` (rad), the adaptive law's own command."""
        return self.core().command(t, state, self._augmented(state, meas), u_c)[0]

    def command(self, t, state, meas, u_c) -> Scalar:
        u_lin = self.linear_command(t, state, meas, u_c)
        if self.saturation_avoidance is None:
            return u_lin
        return self.saturation_avoidance.command(state["saturation"], u_lin[None])[0]

    def signals(self, t, state, meas, u_c):
        out = {"theta_ref": state["reference"][0]}
        for i in range(state["gains"].shape[0]):
            out[f"gain_{i}"] = state["gains"][i, 0]
        if self.saturation_avoidance is not None:
            x_act = state["saturation"]["actuator"]
            out["safe_deflection"] = x_act[0, 0]
            out["safe_deflection_rate"] = x_act[0, 1]
            out["linear_command"] = self.linear_command(t, state, meas, u_c)
            out["deficiency_gain"] = state["saturation"]["deficiency_gain"][0, 0]
        return out


def matching_gains(
    mu_alpha: Scalar, mu_c: Scalar, reference: AbstractReferenceModel, t: ArrayLike = 0.0
) -> Float[Array, "p 1"]:
    """The ideal gains ``Theta*`` that satisfy the matching condition (eq. 2.16, A.40)
    with the reference model at time ``t`` (s; it matters for a time-varying model).

    PD: ``K* = [(mu_alpha + omega^2) / mu_c, 2 zeta omega / mu_c]``, ``L* = omega^2/mu_c``.
    PID: ``K_1* = [(a1 - mu_alpha) / mu_c, a2 / mu_c]``, ``K_I* = a3 / mu_c`` (and, with
    the zero-lag reference model, the feed-forward ``L* = b / mu_c``).
    """
    if isinstance(reference, IntegralReference):
        a1, a2, a3 = reference.coefficients(t)
        gains = [(a1 - mu_alpha) / mu_c, a2 / mu_c, a3 / mu_c]
        if reference.zero_lag:
            gains.append(reference.command_gain(t) / mu_c)
        gains = jnp.stack(gains)
    elif isinstance(reference, SecondOrderReference):
        w, z = reference.parameters(t)
        gains = jnp.stack([(mu_alpha + w**2) / mu_c, 2 * z * w / mu_c, w**2 / mu_c])
    else:
        raise TypeError(f"matching_gains: no matching rule for {type(reference).__name__}")
    return gains[:, None]


def projection_law(controller: MRAC) -> ProjectionLaw | None:
    """The ellipsoidal projection (:class:`~jaxfc.adaptation.ProjectionLaw`) anywhere in
    the chain of ``controller``'s update-law wrappers, or ``None``."""
    return next((w for w in law_chain(controller.law) if isinstance(w, ProjectionLaw)), None)


def projection_loads(controller: MRAC):
    """``|Theta_0,j| sqrt(1 + eps) / theta_max_j`` per gain column ``j`` of an MRAC whose
    update law projects onto an ellipsoid (:class:`~jaxfc.adaptation.ProjectionLaw`,
    anywhere in its chain of wrappers): the matched gains' share of the projection's inner
    set, which Lemma 3.2 needs below 1 (traceable; ``None`` without such a projection)."""
    law = projection_law(controller)
    if law is None:
        return None
    columns = jnp.linalg.norm(controller.initial_gains, axis=0)
    return columns * jnp.sqrt(1.0 + law.epsilon) / law.theta_max


def projection_headroom(controller: MRAC) -> tuple[float, float] | None:
    """``(|Theta_0|, theta_max / sqrt(1 + eps))`` of the most loaded gain column
    (:func:`projection_loads`): the initial gains' norm and the projection's inner set;
    Lemma 3.2 needs the first below the second. ``None`` without such a projection, or
    while the numbers are being traced."""
    loads = projection_loads(controller)
    if loads is None or isinstance(loads, jax.core.Tracer):
        return None
    law, loads = projection_law(controller), np.asarray(loads)
    j = int(np.argmax(loads))
    norm = float(np.linalg.norm(np.asarray(controller.initial_gains)[:, j]))
    theta_max = np.broadcast_to(np.asarray(law.theta_max), loads.shape)[j]
    return norm, float(theta_max / np.sqrt(1.0 + float(law.epsilon)))


def check_projection(controller: MRAC) -> MRAC:
    """``controller``, if its initial gains lie inside its projection's inner set
    (:func:`projection_headroom`); a ``ValueError`` with the numbers otherwise."""
    headroom = projection_headroom(controller)
    if headroom is not None and headroom[0] > headroom[1]:
        norm, inner = headroom
        eps = float(projection_law(controller).epsilon)
        raise ValueError(
            f"the initial (matched) gains have norm {norm:.4g}, outside the projection's "
            f"inner set |Theta| <= theta_max / sqrt(1 + eps) = {inner:.4g}; raise theta_max "
            f"above {norm * np.sqrt(1.0 + eps):.4g}"
        )
    return controller


def _mrac(vehicle, reference, law, q_weight, design_time, integral, saturation_avoidance):
    c = vehicle.coefficients(design_time)
    q = jnp.eye(reference.size) if q_weight is None else jnp.asarray(q_weight, dtype=float)
    gains = matching_gains(c.mu_alpha, c.mu_c, reference, design_time)
    return check_projection(MRAC(reference, law, q, gains, integral, saturation_avoidance))


def adaptive_pd(
    vehicle: LaunchVehicle,
    reference: SecondOrderReference,
    law: AbstractUpdateLaw,
    q_weight=None,
    design_time: float = 0.0,
    saturation_avoidance: PositiveMuModification | None = None,
) -> MRAC:
    """Adaptive PD: initial gains match the nominal vehicle at ``design_time`` (s).

    A projection law is checked against the matched gains (:func:`check_projection`);
    ``saturation_avoidance`` is the optional positive mu-modification
    (:func:`~jaxfc.adaptation.PositiveMuModification`)."""
    return _mrac(vehicle, reference, law, q_weight, design_time, False, saturation_avoidance)


def adaptive_pid(
    vehicle: LaunchVehicle,
    reference: IntegralReference,
    law: AbstractUpdateLaw,
    q_weight=None,
    design_time: float = 0.0,
    saturation_avoidance: PositiveMuModification | None = None,
) -> MRAC:
    """Adaptive PID: initial gains match the nominal vehicle at ``design_time`` (s).

    A projection law is checked against the matched gains (:func:`check_projection`);
    ``saturation_avoidance`` is the optional positive mu-modification."""
    return _mrac(vehicle, reference, law, q_weight, design_time, True, saturation_avoidance)
