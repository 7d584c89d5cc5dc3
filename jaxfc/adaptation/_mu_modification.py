"""Positive mu-modification for adaptation under actuator limits (eq. 3.59-3.73).

Pieces, each usable on its own; :class:`jaxfc.controllers.MRAC` wires them around the
pitch autopilot when it has a ``saturation_avoidance`` (config
``[controller.saturation_avoidance]``), the applied deflection coming from the closed loop:

1. :class:`ProjectedActuatorModel` (3.60)-(3.64): the controller's own model of the
   second-order actuator, ``x_act' = Proj(x_act, A_act x_act + B_act delta_c)`` on the
   ellipse ``f_act = ((1 + eps)(delta^2/delta_max^2 + delta_dot^2/delta_dot_max^2) - 1)/eps``,
   so its output ``delta_lin`` obeys the *safe* limits ``|delta| <= delta_max``,
   ``|delta_dot| <= delta_dot_max`` for all t (Lemma 3.2). Choose them inside the
   physical limits.
2. :func:`mu_modified_command` (3.66)-(3.67): the command sent to the real actuator,
   ``delta_c = (u_lin + mu delta_lin) / (1 + mu)`` (the thesis's ``u_c`` of section 3.3.3;
   in jaxfc ``u_c`` is the guidance command, the thesis's ``r``), a convex combination of
   the linear adaptive command ``u_lin = Theta^T Phi`` and the safe ``delta_lin`` (the model
   driven by ``u_lin``). ``mu >= 0``; ``mu -> infinity`` sends only safe commands.
3. The reference-model adjustment (3.69): with the deficiency of the applied deflection
   ``Delta u = delta - u_lin`` (3.68, which is ``mu Delta u_c + Delta u`` there), the
   reference model becomes ``x_m' = A_m x_m + B_m u_c + B K_u^T Delta u`` (``u_c`` the
   guidance command; :meth:`PositiveMuModification.reference_correction`), so the model
   only asks for what the limited actuator delivered.
4. The deficiency-gain law (3.73): the plant ``x' = A x + B Lambda delta + xi`` gives
   ``x' = A x + B Lambda u_lin + B Lambda Delta u`` exactly, whatever the actuator did, and
   with ``K_u* = Lambda``

       ``e' = A_m e + B Lambda (Theta - Theta*)^T Phi + B (K_u - K_u*)^T (-Delta u) + xi``.

   The deficiency channel is therefore one more linear-in-parameters term, with regressor
   ``-Delta u``: any :class:`~jaxfc.adaptation.AbstractUpdateLaw` adapts ``K_u``.
   ``QuadraticLaw(gamma_u)`` gives ``K_u' = Gamma_u Delta u e^T P B`` and, with
   ``V = e^T P e + tr(Theta~^T Gamma^-1 Theta~ Lambda) + tr(K_u~^T Gamma_u^-1 K_u~)``,
   ``V' = -e^T Q e + 2 e^T P xi`` *through saturation* (3.72).

**Sign map.** The thesis injects the deficiency as ``b_m k_u Delta u_lin`` and adapts
``k_u' = -gamma_u Delta u_lin e^T P b_m``; for the PD reference model ``b_m`` is parallel to
``b`` (``b_m = omega^2 b``), so its ``k_u`` is ours divided by ``omega^2``. Injecting along
``B`` instead of ``b_m`` makes the matching ``K_u* = Lambda`` hold for any reference model
(``B_m`` of the integral model is not parallel to ``B``); the sign of our law follows from
the error dynamics above and is checked by ``V' <= 0`` in the tests.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree

from ..sim._linalg import matvec, vecmat
from ._base import AbstractUpdateLaw, AdaptationContext
from ._projection import EllipsoidBound, project

Scalar = Float[Array, ""]


class ProjectedActuatorModel(eqx.Module):
    """Second-order actuator model kept in its safe ellipse by projection (3.62)-(3.64).

    States ``(m, 2)``: per channel ``[delta, delta_dot]`` (rad, rad/s); input the command
    ``delta_c`` ``(m,)`` (rad). With ``y = [delta_dot, sat_A(omega^2 (delta_c - delta) -
    2 zeta omega delta_dot)]`` (3.61),

        ``x_act' = Proj(x_act, y)``  on  ``f_act`` of (3.63).

    Started in ``Omega_1``, the state never leaves the ellipse
    ``delta^2/delta_max^2 + delta_dot^2/delta_dot_max^2 <= 1``, so ``|delta| <= delta_max``
    and ``|delta_dot| <= delta_dot_max`` (3.64), for any ``Gamma`` (Lemma 3.2).

    *The projection weight.* (3.62) leaves ``Gamma`` free. Jaxfc takes it diagonal in the
    normalised coordinates ``(delta/delta_max, delta_dot/delta_dot_max)``,
    ``Gamma = diag(projection_weight) diag(delta_max^2, delta_dot_max^2)``. With ``Gamma = I``
    a large outward acceleration is turned into a *negative* ``delta'`` along the boundary
    (the model runs backwards while its rate state is positive); a small position weight,
    e.g. ``(0.01, 1)``, makes the limit act through the acceleration, keeping
    ``delta' ~ delta_dot`` except next to the position stop.

    *The acceleration limit.* The raw acceleration is limited to ``A`` (as the physical
    actuator's is, chapter 2). Besides realism this bounds the stiffness of the projected
    field, ``f' = grad f^T y (1 - f)`` across the annulus, to about
    ``2 (1 + eps) A / (eps delta_dot_max)`` per second, so that an explicit fixed step
    ``h`` of that order's inverse (a few ms for 1000 deg/s^2, 24 deg/s, ``eps = 0.1``) is
    stable. Without it a command step makes ``y ~ omega^2 Delta`` and forces microsecond
    steps.

    Attributes:
        natural_frequency: ``omega``, ``(m,)`` rad/s.
        damping: ``zeta``, ``(m,)``.
        position_limit: safe ``delta_max``, ``(m,)`` rad.
        rate_limit: safe ``delta_dot_max``, ``(m,)`` rad/s.
        acceleration_limit: ``A``, ``(m,)`` rad/s^2, on the raw model acceleration.
        epsilon: annulus width ``eps > 0`` of (3.63).
        projection_weight: ``(2,)`` > 0, the normalised ``Gamma`` of the projection
            (position, rate), e.g. ``(0.01, 1)``.
    """

    natural_frequency: Float[Array, " m"] = eqx.field(converter=jnp.asarray)
    damping: Float[Array, " m"] = eqx.field(converter=jnp.asarray)
    position_limit: Float[Array, " m"] = eqx.field(converter=jnp.asarray)
    rate_limit: Float[Array, " m"] = eqx.field(converter=jnp.asarray)
    acceleration_limit: Float[Array, " m"] = eqx.field(converter=jnp.asarray)
    epsilon: Scalar = eqx.field(converter=jnp.asarray)
    projection_weight: Float[Array, " 2"] = eqx.field(converter=jnp.asarray)

    def init(self) -> Float[Array, "m 2"]:
        return jnp.zeros(self.position_limit.shape + (2,))

    def deflection(self, x_act: Float[Array, "m 2"]) -> Float[Array, " m"]:
        """``delta`` (rad)."""
        return x_act[:, 0]

    def bound(self, channel: int) -> EllipsoidBound:
        """``f_act`` (3.63) of one channel."""
        axes = jnp.stack([self.position_limit[channel], self.rate_limit[channel]])
        return EllipsoidBound(axes, self.epsilon)

    def derivative(
        self, x_act: Float[Array, "m 2"], command: Float[Array, " m"]
    ) -> Float[Array, "m 2"]:
        unit_circle = EllipsoidBound(jnp.ones(2), self.epsilon)

        def one_channel(x, u, w, z, pos, rate, acc):
            accel = jnp.clip(w**2 * (u - x[0]) - 2.0 * z * w * x[1], -acc, acc)
            scale = jnp.stack([pos, rate])
            y = jnp.stack([x[1], accel])
            return scale * project(x / scale, y / scale, self.projection_weight, unit_circle)

        return jax.vmap(one_channel)(
            x_act,
            command,
            self.natural_frequency,
            self.damping,
            self.position_limit,
            self.rate_limit,
            self.acceleration_limit,
        )


def mu_modified_command(
    u_lin: Float[Array, " m"], delta_lin: Float[Array, " m"], mu: Float[Array, "*c"]
) -> Float[Array, " m"]:
    """``delta_c = (u_lin + mu delta_lin) / (1 + mu)`` (3.67), ``mu >= 0`` (scalar or ``(m,)``).

    Equivalently ``delta_c = u_lin + mu (delta_lin - delta_c)``, the control-deficiency
    feedback of (3.66).
    """
    return (u_lin + mu * delta_lin) / (1.0 + mu)


class PositiveMuModification(eqx.Module):
    """The mu-modification of an MRAC: command blending, reference adjustment, ``K_u`` law.

    State ``{"actuator": (m, 2) x_act, "deficiency_gain": (m, m) K_u}``. Per instant, with
    the linear adaptive command ``u_lin`` (m,), the applied deflection ``delta`` (m,)
    (measured, or the physical actuator model's output) and the MRAC's
    :class:`~jaxfc.adaptation.AdaptationContext`:

    * :meth:`command` -> ``delta_c`` to the real actuator (3.67);
    * :meth:`reference_correction` -> ``B K_u^T Delta u``, added to ``x_m'`` (3.69);
    * :meth:`derivative` -> ``x_act'`` (model driven by ``u_lin``) and ``K_u'`` (3.73).

    Attributes:
        actuator: the safe-limited actuator model producing ``delta_lin``.
        mu: ``mu >= 0``, scalar or ``(m,)``.
        deficiency_law: update law of ``K_u`` (``QuadraticLaw(gamma_u)`` gives (3.73)).
        initial_deficiency_gain: ``K_u(0)``, ``(m, m)``: the nominal ``Lambda`` (the
            identity when ``B`` carries the nominal control effectiveness).

    Example:
        >>> mod = PositiveMuModification(
        ...     ProjectedActuatorModel(jnp.array([50.0]), jnp.array([0.7]),
        ...                            jnp.radians(jnp.array([6.0])),
        ...                            jnp.radians(jnp.array([8.0])),
        ...                            jnp.radians(jnp.array([1000.0])), jnp.array(0.1),
        ...                            jnp.array([0.01, 1.0])),
        ...     mu=jnp.array(10.0), deficiency_law=QuadraticLaw(jnp.array([5.0])),
        ...     initial_deficiency_gain=jnp.eye(1))  # doctest: +SKIP
    """

    actuator: ProjectedActuatorModel
    mu: Float[Array, "*c"] = eqx.field(converter=jnp.asarray)
    deficiency_law: AbstractUpdateLaw
    initial_deficiency_gain: Float[Array, "m m"] = eqx.field(converter=jnp.asarray)

    def init(self) -> PyTree[Array]:
        return {
            "actuator": self.actuator.init(),
            "deficiency_gain": self.initial_deficiency_gain,
        }

    def safe_command(self, state: PyTree[Array]) -> Float[Array, " m"]:
        """``delta_lin``, the model's output, within the safe limits."""
        return self.actuator.deflection(state["actuator"])

    def command(self, state: PyTree[Array], u_lin: Float[Array, " m"]) -> Float[Array, " m"]:
        """``delta_c = (u_lin + mu delta_lin) / (1 + mu)`` (3.67), to the real actuator."""
        return mu_modified_command(u_lin, self.safe_command(state), self.mu)

    @staticmethod
    def deficiency(delta: Float[Array, " m"], u_lin: Float[Array, " m"]) -> Float[Array, " m"]:
        """``Delta u = delta - u_lin`` (3.68): what the linear command did not get."""
        return delta - u_lin

    def reference_correction(
        self,
        state: PyTree[Array],
        input_matrix: Float[Array, "n m"],
        delta: Float[Array, " m"],
        u_lin: Float[Array, " m"],
    ) -> Float[Array, " n"]:
        """``B K_u^T Delta u``, to add to the reference model's ``x_m'`` (3.69)."""
        return matvec(input_matrix, vecmat(self.deficiency(delta, u_lin), state["deficiency_gain"]))

    def deficiency_context(
        self, context: AdaptationContext, delta: Float[Array, " m"], u_lin: Float[Array, " m"]
    ) -> AdaptationContext:
        """The MRAC's context with the deficiency channel's regressor ``-Delta u``."""
        return AdaptationContext(
            error=context.error,
            regressor=-self.deficiency(delta, u_lin),
            lyapunov_matrix=context.lyapunov_matrix,
            input_matrix=context.input_matrix,
            nominal_gains=self.initial_deficiency_gain,
        )

    def derivative(
        self,
        state: PyTree[Array],
        u_lin: Float[Array, " m"],
        delta: Float[Array, " m"],
        context: AdaptationContext,
    ) -> PyTree[Array]:
        ctx = self.deficiency_context(context, delta, u_lin)
        return {
            "actuator": self.actuator.derivative(state["actuator"], u_lin),
            "deficiency_gain": self.deficiency_law.derivative(state["deficiency_gain"], ctx),
        }
