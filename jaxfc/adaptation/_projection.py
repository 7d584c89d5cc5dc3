"""The continuous projection operator on an ellipsoid (eq. 3.32, 3.44, 3.63, A.12).

For a convex function ``f`` with ``Omega_0 = {f <= 0}`` inside ``Omega_1 = {f <= 1}``,

    ``Proj(theta, y) = y - Gamma grad f (grad f^T y) f / (grad f^T Gamma grad f)``
    if ``f(theta) >= 0`` and ``y^T grad f > 0``, else ``y``                    (A.12)

is Lipschitz in ``theta``, leaves ``y`` untouched in ``Omega_0``, removes a growing share of
its outward normal component across the annulus ``0 <= f <= 1``, and is tangent to
``{f = 1}`` on it. Hence (Lemma 3.2 / A.4) ``theta' = Proj(theta, y)`` started in
``Omega_1`` never leaves it, and (Lemma 3.1, A.13) for every ``theta*`` in ``Omega_0``

    ``(theta - theta*)^T (Gamma^-1 Proj(theta, Gamma y) - y) <= 0``,

so projecting the adaptation direction keeps the Lyapunov argument of (3.25) intact.

The convex function is the ellipsoid of (3.44) and (3.63),

    ``f(theta) = ((1 + eps) sum_i (theta_i / a_i)^2 - 1) / eps``,

so ``Omega_1`` is the ellipsoid with semi-axes ``a`` and ``Omega_0`` the one with semi-axes
``a / sqrt(1 + eps)``. With all ``a_i = theta_max`` it is (3.44),
``((1 + eps) |theta|^2 - theta_max^2) / (eps theta_max^2)``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..sim._linalg import dot
from ._base import AbstractGradientLaw, AbstractWrappedLaw, AdaptationContext

Scalar = Float[Array, ""]


class EllipsoidBound(eqx.Module):
    """The convex function ``f`` of eq. (3.44) / (3.63) for a vector of size ``k``.

    Attributes:
        semi_axes: ``a``, shape ``(k,)``, each > 0: ``Omega_1 = {f <= 1}`` is the
            ellipsoid ``sum (theta_i / a_i)^2 <= 1``.
        epsilon: ``eps > 0``, the width of the annulus: ``Omega_0`` has semi-axes
            ``a / sqrt(1 + eps)``.
    """

    semi_axes: Float[Array, " k"] = eqx.field(converter=jnp.asarray)
    epsilon: Scalar = eqx.field(converter=jnp.asarray)

    def value(self, theta: Float[Array, " k"]) -> Scalar:
        """``f(theta)``; ``<= 0`` in ``Omega_0``, ``<= 1`` in ``Omega_1``."""
        r2 = jnp.sum((theta / self.semi_axes) ** 2)
        return ((1.0 + self.epsilon) * r2 - 1.0) / self.epsilon

    def gradient(self, theta: Float[Array, " k"]) -> Float[Array, " k"]:
        """``grad f = 2 (1 + eps) theta / (eps a^2)``."""
        return 2.0 * (1.0 + self.epsilon) * theta / (self.epsilon * self.semi_axes**2)


def project(
    theta: Float[Array, " k"],
    y: Float[Array, " k"],
    gamma: Float[Array, " k"],
    bound: EllipsoidBound,
) -> Float[Array, " k"]:
    """``Proj(theta, y)`` of eq. (A.12) with the diagonal weight ``Gamma = diag(gamma)``.

    Args:
        theta: the projected state (adapted vector, actuator state, ...), ``(k,)``.
        y: the unprojected rate ``theta'`` (already multiplied by ``Gamma``), ``(k,)``.
        gamma: the diagonal of the symmetric positive-definite ``Gamma``, ``(k,)``; use
            the adaptation rates that produced ``y`` for Lemma 3.1 to hold.
        bound: the convex function ``f``.

    Returns:
        The projected rate, ``(k,)``.
    """
    f = bound.value(theta)
    grad = bound.gradient(theta)
    outward = dot(grad, y)
    active = (f >= 0.0) & (outward > 0.0)
    weight = jnp.where(active, dot(grad, gamma * grad), 1.0)  # > 0 whenever active
    correction = gamma * grad * (outward * f / weight)
    return jnp.where(active, y - correction, y)


class ProjectionLaw(AbstractWrappedLaw):
    """``Theta_j' = Proj(Theta_j, Gamma Y_j)`` per input channel (3.38, 3.44, A.12).

    Wraps a gradient law ``Theta' = Gamma Y`` (``QuadraticLaw``: ``Y = -Phi e^T P B``, so
    this is (3.38); ``BarrierLaw``: bounded BLF gains) and projects each column
    ``Theta_j`` (the gains of input ``j``) with the law's own ``Gamma`` on the ball
    ``|Theta_j| <= theta_max_j`` (3.41, 3.45). Started with ``|Theta_j| <= theta_max_j``,
    every column stays there for all t (Lemma 3.2), whatever the error, noise and
    disturbance; with the ideal gains inside ``Omega_0``
    (``|Theta*_j| <= theta_max_j / sqrt(1 + eps)``) the quadratic law keeps
    ``V' <= -e^T Q e + 2 e^T P xi`` (3.39, 3.40): ``e`` and ``Theta`` are uniformly
    ultimately bounded, without parameter drift.

    For the dead zone of (3.43) wrap this law in :class:`~jaxfc.adaptation.DeadZone`:
    the projection is positively homogeneous in its direction,
    ``mu Proj(Theta, Gamma Y) = Proj(Theta, Gamma mu Y)`` for ``mu >= 0``.

    Attributes:
        law: the wrapped gradient law (it supplies ``Gamma`` and ``Y``).
        theta_max: ``(m,)`` bound on the Euclidean norm of each column of ``Theta``.
        epsilon: the annulus width ``eps_1 > 0`` of (3.44) (e.g. 0.1: adaptation is
            untouched up to ``theta_max / sqrt(1.1) = 0.953 theta_max``).

    Example:
        >>> law = ProjectionLaw(QuadraticLaw(jnp.full(3, 1e4)), jnp.array([6.0]), jnp.array(0.1))
    """

    law: AbstractGradientLaw
    theta_max: Float[Array, " m"] = eqx.field(converter=jnp.asarray)
    epsilon: Scalar = eqx.field(converter=jnp.asarray)

    def derivative(
        self, gains: Float[Array, "p m"], context: AdaptationContext
    ) -> Float[Array, "p m"]:
        gamma = self.law.gamma
        raw = self.law.derivative(gains, context)  # Gamma Y
        axes = jnp.broadcast_to(self.theta_max[None, :], gains.shape)

        def one_column(theta_j, raw_j, axes_j):
            return project(theta_j, raw_j, gamma, EllipsoidBound(axes_j, self.epsilon))

        return jax.vmap(one_column, in_axes=1, out_axes=1)(gains, raw, axes)
