"""The continuous dead zone on the tracking error (eq. 3.28, 3.42, 3.43).

With a bounded disturbance ``|xi| <= xi_max`` the quadratic law only guarantees
``V' < 0`` outside ``||e|| <= e_0 = 2 lambda_max(P) xi_max / lambda_min(Q)`` (3.28);
inside, the disturbance can make the gains drift. The dead zone stops adaptation
there, through the Lipschitz-continuous modulation

    ``mu(||e||) = max(0, min(1, (||e|| - delta e_0) / ((1 - delta) e_0)))``   (3.42)

(0 for ``||e|| <= delta e_0``, 1 for ``||e|| >= e_0``, linear between), multiplying the
adaptation direction: ``Theta' = Proj(Theta, Gamma Phi mu(||e||) e^T P B)`` (3.43).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._base import AbstractUpdateLaw, AbstractWrappedLaw, AdaptationContext

Scalar = Float[Array, ""]


def dead_zone_modulation(error_norm: Scalar, radius: Scalar, delta: Scalar) -> Scalar:
    """``mu(||e||)`` of eq. (3.42), in ``[0, 1]``, Lipschitz with ``1 / ((1 - delta) e_0)``.

    Args:
        error_norm: ``||e||`` (units of the state).
        radius: ``e_0 > 0``, where adaptation is fully on (same units).
        delta: ``0 < delta < 1``: adaptation is off for ``||e|| <= delta e_0``.
    """
    ramp = (error_norm - delta * radius) / ((1.0 - delta) * radius)
    return jnp.clip(ramp, 0.0, 1.0)


def dead_zone_radius(
    lyapunov_matrix: Float[Array, "n n"], q_weight: Float[Array, "n n"], xi_max: Scalar
) -> Scalar:
    """``e_0 = 2 lambda_max(P) xi_max / lambda_min(Q)`` of eq. (3.28) / (A.54).

    Args:
        lyapunov_matrix: ``P`` (symmetric positive definite).
        q_weight: ``Q`` of ``A_m^T P + P A_m = -Q``.
        xi_max: the bound on ``||xi(t)||`` in (3.18), units of ``x'``.
    """
    return (
        2.0 * jnp.linalg.eigvalsh(lyapunov_matrix)[-1] * xi_max / jnp.linalg.eigvalsh(q_weight)[0]
    )


class DeadZone(AbstractWrappedLaw):
    """``Theta' = mu(||e||) law(Theta, context)``: a dead zone around any update law.

    ``DeadZone(ProjectionLaw(...), e0, delta)`` is (3.43), since the projection is
    positively homogeneous in its direction; ``DeadZone(QuadraticLaw(...), ...)`` is the
    dead zone alone. Inside ``||e|| <= delta e_0`` the gains are frozen exactly.

    Attributes:
        law: the wrapped update law.
        radius: ``e_0 > 0`` (units of the state), e.g. from :func:`dead_zone_radius`.
        delta: ``0 < delta < 1``, the inner edge as a fraction of ``e_0``.

    Example:
        >>> law = DeadZone(
        ...     ProjectionLaw(QuadraticLaw(gamma), theta_max, 0.1), radius=1e-3, delta=0.5
        ... )  # doctest: +SKIP
    """

    law: AbstractUpdateLaw
    radius: Scalar = eqx.field(converter=jnp.asarray)
    delta: Scalar = eqx.field(converter=jnp.asarray)

    def modulation(self, context: AdaptationContext) -> Scalar:
        """``mu(||e||)`` (3.42)."""
        return dead_zone_modulation(_norm(context.error), self.radius, self.delta)

    def derivative(
        self, gains: Float[Array, "p m"], context: AdaptationContext
    ) -> Float[Array, "p m"]:
        return self.modulation(context) * self.law.derivative(gains, context)


def _norm(v):
    # sqrt(sum v^2) with a gradient that stays finite at v = 0 (where mu = 0 anyway).
    sq = jnp.sum(v**2)
    safe = jnp.where(sq > 0.0, sq, 1.0)
    return jnp.where(sq > 0.0, jnp.sqrt(safe), 0.0)
