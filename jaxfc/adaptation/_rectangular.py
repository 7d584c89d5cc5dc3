"""The rectangular projection operator: every adapted gain between its own bounds (4.30-4.40).

Chapter 4 of the thesis constrains each controller parameter separately, in the convex
hypercube (4.30)

    ``Omega = {theta : theta_i^min <= theta_i <= theta_i^max, i = 1..n}``

with an inner box ``Omega_delta`` shrunk by ``delta`` on every side (4.31). Per element,

    ``Proj_i(theta, y) = (theta_i - theta_i^min) / delta * y_i``
        if ``theta_i < theta_i^min + delta`` and ``y_i < 0``,
    ``Proj_i(theta, y) = (theta_i^max - theta_i) / delta * y_i``
        if ``theta_i > theta_i^max - delta`` and ``y_i > 0``,
    ``Proj_i(theta, y) = y_i`` otherwise.                                     (4.32)

Across the boundary layer the inward-pointing part of ``y`` is untouched and the outward
part is scaled down linearly to zero at the bound (and reversed beyond it), so
``theta' = Proj(theta, y)`` started in ``Omega`` never leaves it, element by element. For
every ``theta*`` in ``Omega_delta`` and any ``theta`` in ``Omega`` (4.33-4.39)

    ``(theta_i - theta*_i) (Proj_i(theta, y) - y_i) <= 0``  for each ``i``,

and since the operator only scales each element by a factor it does not depend on the
diagonal adaptation rates: ``Gamma^-1 Proj(theta, Gamma y) - y`` has the sign of
``Proj(theta, y) - y`` element-wise. With (4.40), ``Theta' = Proj(Theta, Gamma Y)``, the
trace term of the Lyapunov derivative (4.41) is therefore ``<= 0`` and
``V' <= -e^T Q e + 2 e^T P xi`` (4.42): the error and the gains are uniformly ultimately
bounded (4.43), the gains strictly inside the stated box.

Strictly inside ``Omega_delta`` the operator is the identity, so the wrapped law is
exactly the law it wraps (e.g. the quadratic law 3.26).

**Sign.** jaxfc's gains are the negated thesis parameters (``Theta = -theta_thesis``, see
:mod:`jaxfc.adaptation`); the operator is odd under that map when the box is
mirrored, ``Proj(-theta, -y; [-max, -min]) = -Proj(theta, y; [min, max])``, so the box
here is simply stated for jaxfc's ``Theta``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._base import AbstractUpdateLaw, AbstractWrappedLaw, AdaptationContext

Scalar = Float[Array, ""]


def rectangular_project(
    theta: Float[Array, "*s"],
    y: Float[Array, "*s"],
    lower: Float[Array, "*s"],
    upper: Float[Array, "*s"],
    delta: ArrayLike,
) -> Float[Array, "*s"]:
    """``Proj(theta, y)`` of eq. (4.32), element-wise over arrays of one shape.

    Args:
        theta: the projected parameters (adapted gains).
        y: their unprojected rate (already multiplied by ``Gamma``).
        lower, upper: the box ``theta^min < theta^max``, element-wise.
        delta: the boundary-layer width ``delta > 0`` (``2 delta < upper - lower``), a
            scalar or element-wise.

    Returns:
        The projected rate, the shape of ``theta``.
    """
    near_lower = (theta < lower + delta) & (y < 0.0)
    near_upper = (theta > upper - delta) & (y > 0.0)
    scale = jnp.where(near_lower, (theta - lower) / delta, 1.0)
    scale = jnp.where(near_upper, (upper - theta) / delta, scale)
    return scale * y


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


class RectangularProjectionLaw(AbstractWrappedLaw):
    """``Theta' = Proj(Theta, law(Theta, context))`` on a box of bounds per gain (4.40).

    Wraps any update law (the quadratic law gives (4.40) exactly; a barrier law gives BLF
    gains held in the box). Every gain ``Theta_ij`` started in ``[min_ij, max_ij]`` stays
    there for all t, whatever the error, noise and disturbance; with the ideal gains in the
    inner box and a diagonal-``Gamma`` gradient law the Lyapunov argument of (4.41)-(4.43)
    holds.

    Attributes:
        law: the wrapped update law.
        lower: ``theta^min``, ``(p, m)`` (or broadcastable to the gains), SI.
        upper: ``theta^max``, same shape, ``> lower`` element-wise.
        delta: the boundary-layer width of (4.31), ``> 0`` and ``< (upper - lower) / 2``;
            a scalar (the thesis's single ``delta``) or one per gain.

    **Fixed-step integration.** The bound holds for all t of the continuous-time law. An
    explicit step of length ``dt`` stays in the box as long as it does not jump the
    boundary layer, ``dt |Gamma Y_ij| < delta_ij``: pick ``delta`` (per gain) and the
    rates with the step in mind, as for any stiff term.

    Raises:
        ValueError: at construction (concrete values), naming the offending element, when
            ``lower >= upper``, ``delta <= 0``, ``2 delta >= upper - lower`` or a bound is
            not finite.

    Example:
        >>> law = RectangularProjectionLaw(
        ...     QuadraticLaw(jnp.full(3, 10.0)), jnp.full((3, 1), -2.0), jnp.full((3, 1), 2.0), 0.1
        ... )
    """

    law: AbstractUpdateLaw
    lower: Float[Array, "p m"] = eqx.field(converter=jnp.asarray)
    upper: Float[Array, "p m"] = eqx.field(converter=jnp.asarray)
    delta: Float[Array, "*d"] = eqx.field(converter=jnp.asarray)

    def __check_init__(self):
        if not all(_concrete(x) for x in (self.lower, self.upper, self.delta)):
            return
        lower, upper, delta = np.broadcast_arrays(
            np.asarray(self.lower), np.asarray(self.upper), np.asarray(self.delta)
        )
        if not np.all(np.isfinite(lower)) or not np.all(np.isfinite(upper)):
            raise ValueError(
                "RectangularProjectionLaw: lower and upper bounds must be finite "
                f"(got lower = {lower.tolist()}, upper = {upper.tolist()})"
            )
        if not np.all(delta > 0.0):
            d = float(delta[tuple(np.argwhere(~(delta > 0.0))[0])])
            raise ValueError(f"RectangularProjectionLaw: delta = {d}: must be > 0")
        bad = np.argwhere(lower >= upper)
        if bad.size:
            i = tuple(int(k) for k in bad[0])
            raise ValueError(
                f"RectangularProjectionLaw: lower{list(i)} = {lower[i]:.6g} >= upper{list(i)} "
                f"= {upper[i]:.6g}: every gain needs min < max"
            )
        thin = np.argwhere(upper - lower <= 2.0 * delta)
        if thin.size:
            i = tuple(int(k) for k in thin[0])
            raise ValueError(
                f"RectangularProjectionLaw: box [{lower[i]:.6g}, {upper[i]:.6g}] of gain "
                f"{list(i)} is {upper[i] - lower[i]:.6g} wide: it must be wider than "
                f"2 delta = {2.0 * delta[i]:.6g} so that the inner box (4.31) is not empty"
            )

    def contains(self, gains: Float[Array, "p m"]) -> Array:
        """``True`` where ``min <= Theta <= max`` (element-wise)."""
        return (gains >= self.lower) & (gains <= self.upper)

    def check_inside(self, gains: ArrayLike, name: str = "initial_gains") -> None:
        """Raise ``ValueError`` naming the first gain of ``gains`` outside its box.

        The operator keeps a gain in the box only if it starts there; call this on the
        initial gains before simulating.
        """
        g = np.asarray(gains, dtype=float)
        lower, upper = np.broadcast_to(self.lower, g.shape), np.broadcast_to(self.upper, g.shape)
        outside = np.argwhere((g < lower) | (g > upper))
        if outside.size:
            i = tuple(int(k) for k in outside[0])
            raise ValueError(
                f"{name}{list(i)} = {g[i]:.6g}: outside its projection box "
                f"[{lower[i]:.6g}, {upper[i]:.6g}]; the rectangular projection (4.32) keeps "
                "a gain in its box only if it starts inside: widen the bounds"
            )

    def derivative(
        self, gains: Float[Array, "p m"], context: AdaptationContext
    ) -> Float[Array, "p m"]:
        raw = self.law.derivative(gains, context)
        return rectangular_project(gains, raw, self.lower, self.upper, self.delta)
