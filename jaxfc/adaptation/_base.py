"""The interface of a parameter update law (adaptation law), and what it may read.

Convention used throughout jaxfc: the adaptive control is ``u = Theta^T Phi`` with the
adapted gains ``Theta`` of shape ``(p, m)`` (``p`` regressor entries, ``m`` inputs), the
regressor ``Phi`` of shape ``(p,)``, the tracking error ``e = x - x_m`` of shape ``(n,)``,
and ``PB = P B`` of shape ``(n, m)`` from the reference model's Lyapunov matrix
(``A_m^T P + P A_m = -Q``) and the known input direction ``B``. With the plant
``x' = A x + B Lambda u + xi`` matched by ``Theta*`` (``A + B Lambda K*^T = A_m``, ...),
the error dynamics are

    ``e' = A_m e + B Lambda (Theta - Theta*)^T Phi + xi``

and ``V = e^T P e + tr((Theta - Theta*)^T Gamma^-1 (Theta - Theta*) Lambda)`` gives the
baseline law ``Theta' = -Gamma Phi e^T P B`` (eq. 2.28, 2.30, 2.37).

**Sign map to thesis chapter 3.** Eq. (3.18)-(3.26) write the plant with the uncertainty
added, ``u + theta^T Phi``, so that the thesis's estimate enters the error with the
opposite sign (3.23) and its law reads ``theta' = +Gamma Phi e^T P B`` (3.26). The two
are the same law under ``Theta = -theta_thesis``. The projection (3.38) is odd in its
arguments for the centred ellipsoid (3.44), ``Proj(-theta, -y) = -Proj(theta, y)``, so
``Theta' = Proj(Theta, -Gamma Phi e^T P B)`` here is exactly (3.38) there. The BLF law
(3.47)-(3.58) is written in jaxfc's sign already (``u = K pi``, ``K^T' = -Gamma pi ...``).

Robustifying modifications (projection, dead zone, barrier Lyapunov function) are
further update laws that wrap or replace the baseline; they read the instantaneous
signals through one :class:`AdaptationContext`.
"""

# No ``from __future__ import annotations``: equinox reads the ``AbstractVar`` annotations
# below when the classes are created, and a string annotation would make them plain fields.

import abc
from collections.abc import Iterator

import equinox as eqx
import jax.numpy as jnp
from equinox import AbstractVar
from jaxtyping import Array, Float

from ..sim._linalg import matmul, vecmat


class AdaptationContext(eqx.Module):
    """The signals an update law may read at one instant (all SI).

    Attributes:
        error: ``e = x - x_m``, shape ``(n,)``, in the units of the state.
        regressor: ``Phi``, shape ``(p,)``.
        lyapunov_matrix: ``P`` solving ``A_m^T P + P A_m = -Q``, shape ``(n, n)``.
        input_matrix: the known input direction ``B``, shape ``(n, m)``.
        nominal_gains: the design-point gains ``Theta_0``, shape ``(p, m)``: the
            controller's initial gains, the centre of the barrier law's constraint set.
    """

    error: Float[Array, " n"]
    regressor: Float[Array, " p"]
    lyapunov_matrix: Float[Array, "n n"]
    input_matrix: Float[Array, "n m"]
    nominal_gains: Float[Array, "p m"]

    @property
    def pb(self) -> Float[Array, "n m"]:
        """``P B``."""
        return matmul(self.lyapunov_matrix, self.input_matrix)

    @property
    def direction(self) -> Float[Array, "p m"]:
        """``Y = -Phi e^T P B``, the Lyapunov-gradient direction (before ``Gamma``)."""
        return -jnp.outer(self.regressor, vecmat(self.error, self.pb))


class AbstractUpdateLaw(eqx.Module):
    """``Theta' = law(Theta, context)``."""

    @abc.abstractmethod
    def derivative(
        self, gains: Float[Array, "p m"], context: AdaptationContext
    ) -> Float[Array, "p m"]:
        """Time derivative of the adapted gains ``Theta`` (per second)."""


class AbstractWrappedLaw(AbstractUpdateLaw):
    """An update law that modifies another, :attr:`law`: ``Theta' = W(Theta, context,
    law)`` (a dead zone scales it, a projection removes its outward part at the bound).

    Wrappers compose (``DeadZone(ProjectionLaw(QuadraticLaw(...)))``);
    :func:`law_chain` walks them from the outermost to the law they end in, so code that
    looks for one law of a chain (a tuner reading ``Gamma`` or the projection bound)
    needs no list of the wrapper types.

    Attributes:
        law: the wrapped update law.
    """

    law: AbstractVar[AbstractUpdateLaw]


def law_chain(law: AbstractUpdateLaw) -> Iterator[AbstractUpdateLaw]:
    """``law``, the law it wraps, the law that one wraps, ..., down to the law that wraps
    none (an :class:`AbstractWrappedLaw` chain, outermost first)."""
    while True:
        yield law
        if not isinstance(law, AbstractWrappedLaw):
            return
        law = law.law


class AbstractGradientLaw(AbstractUpdateLaw):
    """A law of the form ``Theta' = Gamma Y(Theta, context)``, ``Gamma = diag(gamma)``.

    The quadratic and barrier laws are of this form; exposing ``Gamma`` and the direction
    ``Y`` separately is what lets :class:`~jaxfc.adaptation.ProjectionLaw` project with
    the matching ``Gamma``-weighted normal that Lemma 3.1 requires.
    """

    gamma: AbstractVar[Float[Array, " p"]]

    @abc.abstractmethod
    def direction(
        self, gains: Float[Array, "p m"], context: AdaptationContext
    ) -> Float[Array, "p m"]:
        """``Y``, the adaptation direction before the rates ``Gamma``."""

    def derivative(
        self, gains: Float[Array, "p m"], context: AdaptationContext
    ) -> Float[Array, "p m"]:
        return self.gamma[:, None] * self.direction(gains, context)
