"""The barrier-Lyapunov-function (BLF) update law (eq. 3.47-3.58, A.21-A.26).

The user states a compact constraint set on the tracking error and on the gains'
deviation ``Delta Theta = Theta - K_e`` from a reference gain ``K_e`` (3.49, 3.50, with
the trace as the scalar measure of the gain term):

    ``C = {(e, Delta Theta): f = f_max - e^T M e - tr(Delta Theta^T Gamma^-1 Delta Theta) > 0}``.

With ``N = e^T P e + tr(Delta Theta^T Gamma^-1 Delta Theta)`` the barrier Lyapunov
function ``V = N / f`` (3.52) is finite inside ``C`` and infinite on its boundary, and
along ``e' = A_m e + B (Theta - Theta*)^T Phi + xi`` (3.51)

    ``V' = f^-1 [2 e^T (P + V M) e' + 2 (1 + V) tr(Delta Theta^T Gamma^-1 Theta')]``

(``f_e = -1``, ``f_K = -1``: (3.53), (3.54)). The law (3.58), in jaxfc's sign (the
thesis writes this section as ``u = K pi``, ``K^T' = -Gamma pi e^T [...] B``, i.e. already
in jaxfc's convention with ``Theta = K^T``, ``Phi = pi``),

    ``Theta' = -Gamma Phi e^T (P + V M) B / (1 + V)``

cancels the gain term and leaves

    ``V' = f^-1 [-e^T Q(V) e + 2 tr((K_e - Theta*)^T Phi e^T (P + V M) B)
                 + 2 e^T (P + V M) xi]``

with ``Q(V) = Q - V (A_m^T M + M A_m)`` (3.57). With ``K_e = Theta*`` and ``xi = 0``,
``V' = -f^-1 e^T Q(V) e <= 0`` and ``(e, Delta Theta)`` never leaves ``C``. Otherwise ``V``
can grow in the set ``G`` (3.55) where the tracking error is small against the residual
of ``K_e != Theta*`` and ``xi``, and ``C`` is kept only if the user's set is large enough
that ``G`` lies inside it (A.26-A.31): the BLF is a *design* condition on ``(f_max, M,
Gamma)``, not an unconditional bound. Near ``{f = 0}`` the law adapts with ``M`` instead
of ``P``; with a large ``M`` and a persistent disturbance that is high-gain adaptation, and
the gains can drift out of ``C`` (bound them with
``ProjectionLaw(BarrierLaw(...), theta_max, eps)``).

**Design choices.**

* *Centre of the gain constraint.* The ideal gains ``K`` of (3.48) are unknown; the
  thesis constrains the distance to an estimate ``K_e`` with ``||K_e - K|| < eps``
  (``Delta K = K_hat - K_e``). By default ``K_e`` is the controller's design-point gain
  ``Theta_0`` (:attr:`AdaptationContext.nominal_gains`, the initial gains, matched on the
  nominal vehicle), which is what practical BLF-MRAC does: the set bounds how far
  adaptation may move the autopilot from its verified design (gain margins), and
  ``Theta_0 - Theta*`` is the thesis's ``K_e - K`` residual. :attr:`BarrierLaw.centre`
  overrides it (``Theta*`` in a test recovers the thesis's analysis exactly).
* *Regular form.* ``(P + V M) / (1 + V) = (f P + N M) / (f + N)`` inside ``C``. jaxfc
  evaluates the right-hand side with ``f`` clipped at 0: it is identical to (3.58) in
  ``C``, finite everywhere (``f + N > 0`` whenever ``f > 0`` or ``N > 0``), and tends to
  ``M`` at the boundary, so a fixed-step integrator that grazes ``{f = 0}`` sees no
  singularity.
* *Choosing M.* (3.57) needs ``A_m^T M + M A_m <= 0``: take ``M`` solving
  ``A_m^T M + M A_m = -Q_M`` with ``Q_M >= 0`` (e.g. weighting only the attitude error).
  ``M = P`` makes (3.58) *identical* to the quadratic law, ``(P + V P)/(1 + V) = P``, and
  ``M = c P`` only rescales its rate by ``(f + c N)/(f + N)``: the barrier acts through
  the part of ``M`` that weights the error differently from ``P``. ``f_max`` and ``M`` set
  the error bound (``e^T M e < f_max``), ``f_max`` and ``Gamma`` the gain bound
  (``sum_ij Delta Theta_ij^2 / gamma_i < f_max``).
* *Control effectiveness.* (3.51) has no ``Lambda``: the law assumes ``B`` carries the
  effectiveness. Give the controller ``B`` scaled by the nominal effectiveness; a
  residual ratio ``Lambda != I`` adds ``Theta (Lambda - I)`` to the residual above.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..sim._linalg import quadratic, vecmat
from ._base import AbstractGradientLaw, AdaptationContext

Scalar = Float[Array, ""]


class BarrierLaw(AbstractGradientLaw):
    """``Theta' = -Gamma Phi e^T (P + V M) B / (1 + V)``, ``V = N / f`` (3.52, 3.58).

    Attributes:
        gamma: ``(p,)`` adaptation rates (the diagonal of ``Gamma``), each > 0.
        error_weight: ``M``, ``(n, n)`` symmetric positive definite (e.g. ``c P``).
        f_max: ``f_max > 0``, the size of the constraint set (3.50), in the units of
            ``e^T M e``; the start must lie inside, ``f(e(0), Delta Theta(0)) > 0``.
        centre: ``K_e`` ``(p, m)``, the gains the deviation is measured from; ``None``
            (default) takes the controller's design point ``Theta_0``. Setting it to the
            ideal ``Theta*`` (known in a test) recovers the thesis's analysis exactly.

    Example:
        >>> law = BarrierLaw(jnp.full(3, 10.0), 4.0 * p_matrix, jnp.array(0.5))
        ... # doctest: +SKIP
    """

    gamma: Float[Array, " p"] = eqx.field(converter=jnp.asarray)
    error_weight: Float[Array, "n n"] = eqx.field(converter=jnp.asarray)
    f_max: Scalar = eqx.field(converter=jnp.asarray)
    centre: Float[Array, "p m"] | None = None

    def gain_centre(self, context: AdaptationContext) -> Float[Array, "p m"]:
        """``K_e``: :attr:`centre` if given, else the controller's design point ``Theta_0``."""
        return context.nominal_gains if self.centre is None else self.centre

    def gain_measure(self, gains: Float[Array, "p m"], context: AdaptationContext) -> Scalar:
        """``tr(Delta Theta^T Gamma^-1 Delta Theta)``, ``Delta Theta = Theta - K_e``."""
        deviation = gains - self.gain_centre(context)
        return jnp.sum(deviation**2 / self.gamma[:, None])

    def constraint(self, gains: Float[Array, "p m"], context: AdaptationContext) -> Scalar:
        """``f = f_max - e^T M e - tr(Delta Theta^T Gamma^-1 Delta Theta)`` (3.50); ``> 0`` in C."""
        e = context.error
        return self.f_max - quadratic(e, self.error_weight, e) - self.gain_measure(gains, context)

    def energy(self, gains: Float[Array, "p m"], context: AdaptationContext) -> Scalar:
        """``N = e^T P e + tr(Delta Theta^T Gamma^-1 Delta Theta)``, the numerator of (3.52)."""
        e = context.error
        return quadratic(e, context.lyapunov_matrix, e) + self.gain_measure(gains, context)

    def lyapunov(self, gains: Float[Array, "p m"], context: AdaptationContext) -> Scalar:
        """``V = N / f`` (3.52); meaningful inside C only."""
        return self.energy(gains, context) / self.constraint(gains, context)

    def weight(self, gains: Float[Array, "p m"], context: AdaptationContext) -> Float[Array, "n n"]:
        """``(P + V M) / (1 + V)``, evaluated as ``(f P + N M) / (f + N)`` with ``f >= 0``."""
        f = jnp.maximum(self.constraint(gains, context), 0.0)
        n = self.energy(gains, context)
        return (f * context.lyapunov_matrix + n * self.error_weight) / (f + n)

    def direction(
        self, gains: Float[Array, "p m"], context: AdaptationContext
    ) -> Float[Array, "p m"]:
        """``Y = -Phi e^T (P + V M) B / (1 + V)``."""
        weighted = vecmat(vecmat(context.error, self.weight(gains, context)), context.input_matrix)
        return -jnp.outer(context.regressor, weighted)
