"""The update laws a run config can name (``controller.law``), each one registry entry:
the keys of the controller section it needs, and how it is built from the section.

A new law is its module in :mod:`jaxfc.adaptation` plus one entry in
:data:`UPDATE_LAWS` (and, if it has parameters of its own, their keys on the adaptive
controller section); the config's allowed values, its rule that the needed keys are
set, and the builder all read the entry.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax.numpy as jnp
import numpy as np

from ..adaptation._barrier import BarrierLaw
from ..adaptation._base import AbstractUpdateLaw
from ..adaptation._dead_zone import DeadZone
from ..adaptation._projection import ProjectionLaw
from ..adaptation._quadratic import QuadraticLaw
from ..sim._linalg import solve_lyapunov

_f = functools.partial(jnp.asarray, dtype=float)


@dataclass(frozen=True)
class UpdateLawRecipe:
    """One value of ``controller.law``.

    Attributes:
        needs: keys of the adaptive controller section the law requires (refused when
            unset, naming the key).
        build: ``(section, reference model) -> update law``.
        projected: the law bounds the gains by ``theta_max`` (so the initial gains must lie
            in the projection's inner set, Lemma 3.2).
        description: one line for the configuration reference.
    """

    needs: tuple[str, ...]
    build: Callable[[Any, Any], AbstractUpdateLaw]
    projected: bool = False
    description: str = ""


def _quadratic(section, reference) -> AbstractUpdateLaw:
    return QuadraticLaw(_f(section.gamma))


def _projection(section, reference) -> AbstractUpdateLaw:
    return ProjectionLaw(
        _quadratic(section, reference), _f([section.theta_max]), _f(section.projection_epsilon)
    )


def _dead_zone(inner: Callable[[Any, Any], AbstractUpdateLaw]):
    def build(section, reference) -> AbstractUpdateLaw:
        return DeadZone(
            inner(section, reference),
            _f(np.radians(section.dead_zone_radius_deg)),
            _f(section.dead_zone_delta),
        )

    return build


def _barrier(section, reference) -> AbstractUpdateLaw:
    # M is fixed (A.4); with a time-varying model it is designed at the design time.
    a_m, _ = reference.matrices(section.design_time_s)
    m = solve_lyapunov(a_m, jnp.diag(_f(section.barrier_error_weight)))
    return BarrierLaw(_f(section.gamma), m, _f(section.barrier_f_max))


UPDATE_LAWS: dict[str, UpdateLawRecipe] = {
    "quadratic": UpdateLawRecipe((), _quadratic, description="Theta' = -Gamma Phi e^T P B (3.26)"),
    "projection": UpdateLawRecipe(
        ("theta_max",), _projection, projected=True, description="ellipsoidal projection (3.38)"
    ),
    "dead_zone": UpdateLawRecipe(
        ("dead_zone_radius_deg",), _dead_zone(_quadratic), description="continuous dead zone (3.43)"
    ),
    "projection_dead_zone": UpdateLawRecipe(
        ("theta_max", "dead_zone_radius_deg"),
        _dead_zone(_projection),
        projected=True,
        description="projection inside the dead zone (3.43)",
    ),
    "barrier": UpdateLawRecipe(
        ("barrier_f_max", "barrier_error_weight"),
        _barrier,
        description="barrier Lyapunov function (3.58)",
    ),
}
"""``controller.law`` -> its recipe (the recipes of :mod:`jaxfc.adaptation`)."""
