"""The quadratic-Lyapunov update law (eq. 2.28, 2.30, 2.37, 3.26)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._base import AbstractGradientLaw, AdaptationContext


class QuadraticLaw(AbstractGradientLaw):
    """``Theta' = -Gamma Phi (e^T P B)`` with a diagonal adaptation-rate matrix.

    With ``V = e^T P e + tr(Theta~^T Gamma^-1 Theta~ Lambda)`` this law makes
    ``V' = -e^T Q e + 2 e^T P xi`` (eq. 2.24-2.31, 3.25-3.27): ``V' <= 0`` without
    disturbance, but only ``||e|| -> E_0`` (3.28) with one, and the gains may then drift
    (section 3.3: wrap or replace this law by a projection, dead zone or barrier law).

    Attributes:
        gamma: ``(p,)`` adaptation rates (the diagonal of ``Gamma``), each > 0, in
            ``1 / (s * unit(Phi) * unit(e^T P B))``.

    Example:
        >>> law = QuadraticLaw(jnp.array([1e4, 1e4, 1e4]))
        >>> gains_dot = law.derivative(gains, context)  # doctest: +SKIP
    """

    gamma: Float[Array, " p"] = eqx.field(converter=jnp.asarray)

    def direction(
        self, gains: Float[Array, "p m"], context: AdaptationContext
    ) -> Float[Array, "p m"]:
        """``Y = -Phi e^T P B``."""
        return context.direction
