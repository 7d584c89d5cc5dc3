"""Tuning objectives: metric terms, smooth surrogates, robust aggregation, margin penalties.

A tuning objective is a weighted sum of per-case terms in report units (deg, deg s, s),
aggregated over a batch of dispersed cases, plus an optional penalty on frozen-time
stability margins:

.. math::

    J(z) = \\operatorname{agg}_i \\Big(\\sum_k w_k\\, m_{k,i}(z) + p_{div} [s_i \\ne 0]\\Big)
           + w_M \\sum_{t_j} \\sum_r \\max(0, r_{min} - r(t_j; z))^2 + G(z)

with ``G`` the optional stability guard (:class:`StabilityGuard`, a barrier on the
least-damped frozen-time closed-loop pole over the flight) and ``agg`` the mean, the
mean of the worst ``k`` cases, or the conditional value at risk ``CVaR_alpha`` (the
mean of the worst ``1 - alpha`` fraction). A diverged case
(status not OK; its metrics are frozen at the failure) adds the constant
``divergence_penalty``, so stopping early is never cheaper than flying on, and gives no
gradient: the gradient of its frozen metrics would point towards failing earlier.

**Smooth surrogates.** The exact time on the position or rate limit integrates an
indicator (:mod:`jaxfc.loops`), whose gradient is zero almost everywhere. While
tuning, the gradient objective uses

.. math::

    \\tilde T_L = \\int \\sigma\\Big(\\frac{|\\delta|/L - 1 + b}{b/4}\\Big) dt,\\qquad
    \\tilde T_R = \\int \\sigma\\Big(\\frac{|\\dot\\delta|/R - 1 + b}{b/4}\\Big) dt

(``sigma`` the logistic function, ``b`` the band, 5 % of the limit by default: a
deflection on its limit counts 0.98, one 5 % below counts 0.5, one 10 % below 0.02).
The band must be wide enough for the integration step to resolve it: a signal crossing it
within a step enters the integral through the step's nodes alone, and the derivative of
that sum is a few spikes. The ``"crossing"`` surrogate (``Objective.surrogate``) needs no
band: at each evaluation it takes the fraction of the step-long window ``[t - h/2, t +
h/2]`` in which the indicator's argument ``g = |x| - L(1 - tol)``, moving at its own rate
``dg/dt`` (the actuator's derivative pushed through it, one ``jvp``), is on the limit
(:func:`crossing_fraction`). A ramp through the limit then rises linearly over one step,
centred on the crossing, and its trapezoidal integral is the time past the crossing
wherever the crossing falls between the nodes: the exact time on the limit, with the
crossing time's derivative, and nothing counted below the limit.
The integrals beyond the limits have useful gradients as they stand: the command beyond
the position limit ``int max(0, |delta_c| - L) dt`` and the rate a first-order actuator
of the same bandwidth would demand beyond the rate limit
``int max(0, omega_a |sat_L(delta_c) - delta| - R) dt``. Every reported objective —
before and after, train and validation — is re-scored with the exact metrics.

The surrogate integrals are extra states of :class:`SurrogateLoop`, a wrapper around the
closed loop (an :class:`~jaxfc.sim.AbstractWrappedSystem`; the closed loop itself is
unchanged).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..analysis._margins import loop_margins, loop_matrices
from ..loops._landing import LANDING_METRICS
from ..loops._pitch import PITCH_METRICS, PitchClosedLoop
from ..loops._pitch_metrics import ANGLE_METRICS, UNITS
from ..sim._simulate import BatchedSystem, simulate
from ..sim._system import LIMIT_TOLERANCE, AbstractWrappedSystem, Metric

SURROGATES = {
    "band": "a logistic function of the distance to the limit, over a band below it",
    "crossing": "the limit indicator averaged over one step along its argument's rate",
}
"""The smooth stand-ins for the time-on-limit indicators (module docstring)."""


def _check_surrogate(name: str, what: str) -> None:
    if name not in SURROGATES:
        raise ValueError(f"{what} {name!r} unknown; use " + " or ".join(map(repr, SURROGATES)))


SURROGATE_INTEGRALS = (
    "smooth_time_on_position_limit",
    "smooth_time_on_rate_limit",
    "position_limit_excess",
    "rate_limit_excess",
)
_DEGREES = float(180.0 / np.pi)
# Objective terms and their units; the two exact time-on-limit metrics are replaced by
# their smooth surrogates in the gradient objective.
TERMS = {
    **UNITS,
    "position_limit_excess": "deg s",
    "rate_limit_excess": "deg",
}
_SMOOTH = {
    "time_on_position_limit": "smooth_time_on_position_limit",
    "time_on_rate_limit": "smooth_time_on_rate_limit",
}
_ANGLE_TERMS = ANGLE_METRICS | {"position_limit_excess", "rate_limit_excess"}


@dataclass(frozen=True)
class TermSet:
    """The objective terms of one loop kind.

    Attributes:
        units: term -> its report unit (the weights are per report unit).
        angle: the terms converted from rad (rad s, rad/s) to deg.
        smooth: exact term -> the surrogate integral the gradient objective uses for it.
        integrals: the surrogate integrals a flight can integrate (:class:`SurrogateLoop`;
            ``()``: none, the loop flies alone).
        reported: surrogate integrals every report evaluation integrates.
        without_gradient: terms whose gradient is zero almost everywhere and which have no
            smooth surrogate: refused for a gradient method.
    """

    units: dict
    angle: frozenset
    smooth: dict
    integrals: tuple[str, ...]
    reported: frozenset = frozenset()
    without_gradient: frozenset = frozenset()


PITCH_TERMS = TermSet(
    TERMS,
    frozenset(_ANGLE_TERMS),
    _SMOOTH,
    SURROGATE_INTEGRALS,
    frozenset({"position_limit_excess", "rate_limit_excess"}),
)
"""The pitch loop's terms (:data:`TERMS`): its metrics, the smooth time-on-limit
surrogates and the two excess integrals of :class:`SurrogateLoop`."""

LANDING_TERMS = TermSet(
    {m.name: m.report_unit for m in LANDING_METRICS},
    frozenset(m.name for m in LANDING_METRICS if m.angle),
    {},
    (),
    without_gradient=frozenset({"time_on_position_limit", "time_on_rate_limit"}),
)
"""The landing loop's terms: its declared metrics (:data:`~jaxfc.loops.LANDING_METRICS`),
read by name. Its time-on-limit metrics integrate an indicator (any of three surfaces on
its limit) and have no smooth surrogate here: a gradient tuning refuses them."""

TERM_SETS = {"pitch": PITCH_TERMS, "landing": LANDING_TERMS}
"""Loop kind -> its :class:`TermSet`."""


class SurrogateLoop(AbstractWrappedSystem):
    """A pitch closed loop with the integrals of the module docstring as extra states.

    State: the closed loop's, plus ``"tuning"`` = the integrals named by ``integrals``
    (by default all of :data:`SURROGATE_INTEGRALS`: s, s, rad s, rad), which the
    objective reads from the final state. Its metrics are the pitch loop's
    (:data:`~jaxfc.loops.PITCH_METRICS`, which :data:`TERMS` names); everything but
    :meth:`init` and :meth:`vector_field` is forwarded to the closed loop
    (:class:`~jaxfc.sim.AbstractWrappedSystem`).

    Attributes:
        system: the closed loop (:class:`~jaxfc.loops.PitchClosedLoop`).
        band: the smoothing band ``b`` as a fraction of the limit (``"band"`` only).
        integrals: static; the surrogate integrals to integrate, a subset of
            :data:`SURROGATE_INTEGRALS` in its order (:meth:`Objective.surrogates`: a
            flight integrates only those its objective reads, each integrand costing
            every vector-field evaluation of every case).
        surrogate: static; the time-on-limit surrogate, a key of :data:`SURROGATES`.
        step: static; the integration step ``h`` (s) of the ``"crossing"`` surrogate.
    """

    system: PitchClosedLoop
    band: float = eqx.field(static=True, default=0.05)
    integrals: tuple[str, ...] = eqx.field(static=True, default=SURROGATE_INTEGRALS)
    surrogate: str = eqx.field(static=True, default="band")
    step: float | None = eqx.field(static=True, default=None)
    metrics: ClassVar[tuple[Metric, ...]] = PITCH_METRICS

    def __check_init__(self):
        if self.integrals != tuple(n for n in SURROGATE_INTEGRALS if n in self.integrals):
            raise ValueError(
                f"SurrogateLoop: integrals {self.integrals} must be names of "
                f"SURROGATE_INTEGRALS {SURROGATE_INTEGRALS}, in that order"
            )
        _check_surrogate(self.surrogate, "SurrogateLoop: surrogate")
        if self.surrogate == "crossing" and not (self.step is not None and self.step > 0):
            raise ValueError(
                f"SurrogateLoop: step = {self.step}: the 'crossing' surrogate needs the "
                "integration step (s), > 0"
            )

    def init(self):
        return {**self.system.init(), "tuning": jnp.zeros(len(self.integrals))}

    def _near(self, x, dx, kind: int):
        """The smooth stand-in for the indicator of the actuator state ``x`` (rate ``dx``)
        on its position (``kind`` 0) or rate (1) limit (module docstring)."""
        act = self.system.actuator
        value = (lambda s: jnp.abs(act.deflection(s)), lambda s: jnp.abs(act.rate(s)))[kind]
        limit = (act.position_limit, act.rate_limit)[kind]
        if self.surrogate == "band":
            b = self.band
            return jax.nn.sigmoid((value(x) / limit - 1.0 + b) / (b / 4.0))
        # The fraction of the step-long window centred here in which the limit
        # indicator's argument, moving at its own rate, is on the limit.
        g, g_dot = jax.jvp(value, (x,), (dx,))
        return crossing_fraction(g - limit * (1.0 - LIMIT_TOLERANCE), g_dot, self.step)

    def vector_field(self, t, y, meas):
        lp, act = self.system, self.system.actuator
        dy = lp.vector_field(t, y, meas)
        x, dx = y["actuator"], dy["actuator"]
        need = set(self.integrals)
        if need & {"position_limit_excess", "rate_limit_excess"}:
            seen = lp.autopilot_input(y, meas, t)
            delta_c = lp.controller.command(t, y["controller"], seen, lp.command(t))
        rates = {}
        if "smooth_time_on_position_limit" in need:
            rates["smooth_time_on_position_limit"] = self._near(x, dx, 0)
        if "smooth_time_on_rate_limit" in need:
            rates["smooth_time_on_rate_limit"] = self._near(x, dx, 1)
        if "position_limit_excess" in need:
            rates["position_limit_excess"] = jax.nn.relu(jnp.abs(delta_c) - act.position_limit)
        if "rate_limit_excess" in need:
            demand = act.natural_frequency * jnp.abs(
                jnp.clip(delta_c, -act.position_limit, act.position_limit) - act.deflection(x)
            )
            rates["rate_limit_excess"] = jax.nn.relu(demand - act.rate_limit)
        dy["tuning"] = jnp.stack([rates[n] for n in self.integrals])
        return dy


def crossing_fraction(g, g_dot, h):
    """The fraction of the window ``[t - h/2, t + h/2]`` in which ``g + (s - t) g_dot >= 0``:
    the indicator ``[g >= 0]`` averaged over one step ``h`` along its argument's own rate.

    A ramp through zero gives a linear rise of width ``h`` centred on the crossing, whose
    trapezoidal integral on a grid of spacing ``h`` is the time after the crossing,
    wherever the crossing falls between the nodes; its derivative is the crossing time's.
    Away from a crossing (``|g| >= |g_dot| h / 2``) it is the indicator itself.
    """
    span = jnp.abs(g_dot) * h
    inside = 2.0 * jnp.abs(g) < span
    safe = jnp.where(inside, span, 1.0)
    return jnp.where(inside, 0.5 + g / safe, (g >= 0).astype(jnp.result_type(g)))


def case_terms(
    result, smooth: bool, integrals=SURROGATE_INTEGRALS, terms: TermSet = PITCH_TERMS
) -> dict:
    """Per-case terms (of ``terms``, the loop kind's) in report units from a
    :class:`SurrogateLoop` simulation that integrated ``integrals`` (``()``: a flight of
    the closed loop alone); a term whose integral was not integrated is left out."""
    m = dict(result.metrics)
    if integrals:
        extra = result.final_state["tuning"]
        for i, name in enumerate(integrals):
            m[name] = extra[..., i]
    if smooth:
        for exact, surrogate in terms.smooth.items():
            if surrogate in m:
                m[exact] = m[surrogate]
            else:
                m.pop(exact, None)  # not its smooth value: leave it out
    return {k: v * _DEGREES if k in terms.angle else v for k, v in m.items() if k in terms.units}


def aggregate(
    values, kind: str = "mean", k: int = 1, alpha: float = 0.9, width: float | None = None
):
    """Robust aggregate of per-case values ``(n,)``: ``"mean"``, ``"worst_k"`` (mean of
    the ``k`` largest) or ``"cvar"`` (mean of the worst ``1 - alpha`` fraction, the
    boundary case weighted by its fraction: the discrete CVaR of Rockafellar-Uryasev);
    with ``width`` the CVaR is :func:`smooth_cvar`'s."""
    n = values.shape[0]
    if kind == "mean":
        return jnp.mean(values)
    if kind == "worst_k":
        if not 1 <= k <= n:
            raise ValueError(f"worst_k: k = {k} must be between 1 and the {n} cases")
        return jnp.mean(jax.lax.top_k(values, k)[0])
    if kind == "cvar":
        if not 0.0 <= alpha < 1.0:
            raise ValueError(f"cvar: alpha = {alpha} must be in [0, 1)")
        if width is not None:
            return smooth_cvar(values, alpha, width)
        tail = (1.0 - alpha) * n  # cases in the tail, possibly fractional
        whole = int(np.floor(tail + 1e-9))
        frac = tail - whole
        top = jax.lax.top_k(values, min(n, whole + 1))[0]
        weights = np.zeros(top.shape[0])
        weights[:whole] = 1.0
        if whole < top.shape[0]:
            weights[whole] = frac
        return jnp.sum(top * weights) / tail
    raise ValueError(f"aggregation {kind!r} unknown; use 'mean', 'worst_k' or 'cvar'")


CVAR_BISECTIONS = 64
"""Bisection steps of :func:`smooth_cvar`'s threshold (float32's resolution of any bracket)."""


def smooth_cvar(values, alpha: float, width: float):
    """The CVaR at ``alpha`` of per-case values ``(n,)`` with its kinks rounded off:
    Rockafellar and Uryasev's ``min_t t + sum_i relu(x_i - t) / m`` (``m = (1 - alpha) n``
    cases in the tail), each ``relu`` a softplus of ``width`` (the values' unit).

    The exact CVaR changes slope where two cases swap places at the tail's edge, a kink
    a gradient method's line search can stall at; this one is smooth. It lies between the
    exact CVaR and the exact CVaR plus ``width n ln 2 / m`` (in practice far less: only
    the cases within a few widths of the threshold add), and tends to it as ``width ->
    0``. Its gradient is ``sigmoid((x_i - t*) / width) / m``, weights that sum to one, at
    the threshold ``t*`` where they do, found by bisection (with its derivative zero
    there the threshold needs no derivative of its own: Danskin's theorem)."""
    n = values.shape[0]
    tail = (1.0 - alpha) * n
    x = jax.lax.stop_gradient(values)
    # Sum_i sigmoid((x_i - t) / width) falls from n to 0 as t rises through the values.
    lo, hi = jnp.min(x) - 40.0 * width, jnp.max(x) + 40.0 * width

    def halve(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        above = jnp.sum(jax.nn.sigmoid((x - mid) / width)) > tail
        return jnp.where(above, mid, lo), jnp.where(above, hi, mid)

    lo, hi = jax.lax.fori_loop(0, CVAR_BISECTIONS, halve, (lo, hi))
    t = jax.lax.stop_gradient(0.5 * (lo + hi))
    return t + width * jnp.sum(jax.nn.softplus((values - t) / width)) / tail


@dataclass(frozen=True)
class MarginRequirement:
    """Frozen-time margins to hold at ``times`` (s), penalised quadratically below them.

    Attributes:
        times: flight times (s) of the frozen-time loops.
        upper_gain_db: least upper (gain-increase) margin (dB), or ``None``.
        lower_gain_db: least gain-reduction margin, as a positive number of dB, or ``None``.
        phase_deg: least phase margin (deg), or ``None``.
        weight: ``w_M``.
    """

    times: tuple[float, ...]
    upper_gain_db: float | None = None
    lower_gain_db: float | None = None
    phase_deg: float | None = None
    weight: float = 1.0


MARGIN_KEYS = ("upper", "lower", "phase")  # columns of a crossings array


def _response(a, b, c, w):
    """``L(j w) = -C (j w I - A)^-1 B`` at one frequency (JAX, differentiable)."""
    cdtype = jnp.result_type(a.dtype, 1j)  # complex64 for float32 loops, complex128 for x64
    eye = jnp.eye(a.shape[0], dtype=cdtype)
    return -(c @ jnp.linalg.solve(1j * w * eye - a.astype(cdtype), b.astype(cdtype)))


def _phase_offset(response):
    """Angle of ``L`` from the negative real axis (rad), zero at a phase crossover."""
    return jnp.angle(-response)


def _log_mag(response):
    return jnp.log(jnp.abs(response))


def _refined(a, b, c, w_star, condition):
    """The crossover moved by one Newton step on ``condition(L(jw)) = 0`` from the grid
    crossover ``w_star``: its value is ``w_star`` (to the grid's accuracy) and its
    derivative in the loop's numbers is the implicit-function one, so the margin read
    there has the exact first-order sensitivity."""
    w_star = jax.lax.stop_gradient(w_star)
    g = lambda w: condition(_response(a, b, c, w))  # noqa: E731
    return w_star - g(w_star) / jax.lax.stop_gradient(jax.grad(g)(w_star))


def margin_values(a, b, c, crossing):
    """Differentiable ``[upper GM (dB), lower GM (dB, <= 0), PM (deg)]`` of the loop
    ``(A, B, C)`` at the grid crossovers ``crossing`` (rad/s, ``nan`` where there is none,
    in the order of :data:`MARGIN_KEYS`) found by :func:`jaxfc.analysis.loop_margins`:
    gain margins ``-20 log10 |L|`` at the phase crossovers, the phase margin
    ``180 deg + angle L`` at the gain crossover. ``nan`` where there is no crossover."""
    out = []
    for j, condition in enumerate((_phase_offset, _phase_offset, _log_mag)):
        present = jnp.isfinite(crossing[j])
        w_star = jnp.where(present, crossing[j], 1.0)  # a safe point for the absent case
        response = _response(a, b, c, _refined(a, b, c, w_star, condition))
        value = (
            jnp.degrees(_phase_offset(response)) if j == 2 else -20.0 * jnp.log10(jnp.abs(response))
        )
        out.append(jnp.where(present, value, jnp.nan))
    return jnp.stack(out)


def crossings(loop, times) -> np.ndarray:
    """``(len(times), 3)`` grid crossover frequencies (rad/s) of ``loop`` at ``times``, from
    :func:`~jaxfc.analysis.loop_margins`, in the order of :data:`MARGIN_KEYS`."""
    rows = []
    for t in times:
        m = loop_margins(loop, float(t))
        lower = m.lower_gain_frequency if m.lower_gain_frequency > 0 else np.nan
        rows.append([m.upper_gain_frequency, lower, m.crossover_frequency])
    return np.asarray(rows, dtype=float)


def margin_penalty(loop, requirement: MarginRequirement, found):
    """``(penalty, margins (len(times), 3))`` of a :class:`MarginRequirement` for ``loop``
    with the grid crossovers ``found`` (:func:`crossings`); traceable."""
    margins = jnp.stack(
        [margin_values(*loop_matrices(loop, t), found[i]) for i, t in enumerate(requirement.times)]
    )
    total = jnp.zeros(())
    for j, (need, sign) in enumerate(
        (
            (requirement.upper_gain_db, 1.0),
            (requirement.lower_gain_db, -1.0),
            (requirement.phase_deg, 1.0),
        )
    ):
        if need is not None:
            short = jax.nn.relu(need - sign * margins[:, j])
            total = total + jnp.sum(jnp.where(jnp.isfinite(short), short, 0.0) ** 2)
    return requirement.weight * total, margins


@dataclass(frozen=True)
class StabilityGuard:
    """A differentiable barrier on the least-damped frozen-time closed-loop pole.

    With ``sigma(t)`` the largest real part of the poles of the frozen-time loop of
    :func:`~jaxfc.analysis.loop_matrices` closed (``A + B C``, adapted gains frozen) at
    flight time ``t``, and ``sigma* = max_t sigma(t)`` the worst over ``times``, the guard

    .. math::

        G = w_G\\, \\operatorname{softplus}\\big((\\sigma^* + d_{min}) / \\Delta\\big)^2

    is added to the objective. It is negligible while the least-damped pole is well inside
    the required decay rate ``d_min`` (``G ~ w exp(-2 gap / Delta)``), grows smoothly
    over the last few ``Delta`` before the edge (``G = 0.48 w`` on it) and quadratically
    beyond, so the gradient sees the stability edge before a step crosses it, where a
    diverged case's constant penalty has no gradient at all. ``sigma*`` is a maximum over
    a finite set of times: differentiable except where two times tie.

    Attributes:
        times: flight times (s) of the frozen-time loops.
        min_decay_rate: ``d_min`` (1/s): the least-damped pole should lie left of
            ``-d_min``.
        width: ``Delta`` (1/s), how far before the edge the barrier acts.
        weight: ``w_G``.
    """

    times: tuple[float, ...]
    min_decay_rate: float = 0.0
    width: float = 0.5
    weight: float = 1.0


def worst_pole(loop, times) -> jax.Array:
    """``max_t max Re eig(A + B C)`` (1/s) over the frozen-time loops of ``loop`` at
    ``times`` (:func:`~jaxfc.analysis.closed_loop_poles`, traceable and differentiable)."""
    worst = []
    for t in times:
        a, b, c = loop_matrices(loop, t)
        worst.append(jnp.max(jnp.real(jnp.linalg.eigvals(a + b[:, None] * c[None, :]))))
    return jnp.max(jnp.stack(worst))


def stability_penalty(loop, guard: StabilityGuard):
    """``(G, sigma*)`` of a :class:`StabilityGuard` for ``loop``; traceable."""
    sigma = worst_pole(loop, guard.times)
    return guard.weight * jax.nn.softplus((sigma + guard.min_decay_rate) / guard.width) ** 2, sigma


@dataclass(frozen=True)
class Objective:
    """A weighted, aggregated objective over a batch of cases (module docstring).

    Attributes:
        weights: term name (of the loop kind's :class:`TermSet`; pitch: :data:`TERMS`)
            -> weight (per report unit).
        aggregation: ``"mean"``, ``"worst_k"`` or ``"cvar"``; ``k``, ``alpha`` its numbers.
        divergence_penalty: added to a diverged case's value.
        margins: a :class:`MarginRequirement`, or ``None``.
        band: the surrogates' smoothing band (fraction of the limit).
        stability: a :class:`StabilityGuard`, or ``None``.
        kind: the loop kind (:data:`TERM_SETS`) whose terms ``weights`` names.
        surrogate: the time-on-limit surrogate, a key of :data:`SURROGATES`.
        cvar_width: the smooth objective's CVaR is :func:`smooth_cvar` of this width
            (``None``: the exact CVaR in both); the exact objective's is always exact.
    """

    weights: dict = field(default_factory=lambda: {"iae": 1.0})
    aggregation: str = "mean"
    k: int = 1
    alpha: float = 0.9
    divergence_penalty: float = 100.0
    margins: MarginRequirement | None = None
    band: float = 0.05
    stability: StabilityGuard | None = None
    kind: str = "pitch"
    surrogate: str = "band"
    cvar_width: float | None = None

    def __post_init__(self):
        _check_surrogate(self.surrogate, "objective surrogate")
        if self.cvar_width is not None and not (self.aggregation == "cvar" and self.cvar_width > 0):
            raise ValueError(
                f"objective cvar_width = {self.cvar_width}: a positive width, only with the "
                f"'cvar' aggregation (aggregation is {self.aggregation!r})"
            )
        if self.kind not in TERM_SETS:
            raise ValueError(f"loop kind {self.kind!r} unknown; kinds: {', '.join(TERM_SETS)}")
        units = self.terms.units
        unknown = [t for t in self.weights if t not in units]
        if unknown:
            raise ValueError(
                f"objective term {unknown[0]!r} unknown for the {self.kind} loop; terms: "
                + ", ".join(units)
            )

    @property
    def terms(self) -> TermSet:
        """The loop kind's :class:`TermSet`."""
        return TERM_SETS[self.kind]

    def surrogates(self, report: bool) -> tuple[str, ...]:
        """The surrogate integrals (:data:`SURROGATE_INTEGRALS`, in order) a flight must
        integrate: those the weighted terms read, as themselves or, for the smooth
        objective, as the smooth stand-ins of the time-on-limit terms; with ``report``
        also the two excess terms of :data:`TERMS`, which every evaluation reports."""
        terms = self.terms
        need = {terms.smooth.get(k, k) for k in self.weights} | set(self.weights)
        if report:
            need |= terms.reported
        return tuple(n for n in terms.integrals if n in need)

    def simulate(
        self,
        loop,
        apply,
        values,
        keys,
        t_final,
        dt,
        solver="heun",
        gradient=None,
        block=None,
        integrals=SURROGATE_INTEGRALS,
    ):
        """Simulate the batch ``apply(loop, values_i)`` with noise ``keys_i``
        (``gradient``, ``block``: how the flight is to be differentiated, see
        :func:`~jaxfc.sim.simulate`), integrating the surrogate ``integrals``
        (:meth:`surrogates`; ``()``: the closed loop alone, as a study flies it)."""
        n = keys.shape[0]
        if integrals:
            system = BatchedSystem(
                SurrogateLoop(loop, self.band, integrals, self.surrogate, dt),
                values,
                lambda s, v: SurrogateLoop(
                    apply(s.system, v), s.band, s.integrals, s.surrogate, s.step
                ),
                n,
            )
        else:
            system = BatchedSystem(loop, values, apply, n)
        return simulate(system, keys, t_final, dt, solver, gradient=gradient, block=block)

    def parts(self, result, smooth: bool, integrals=SURROGATE_INTEGRALS) -> dict:
        """Per-case terms, per-case values and the aggregate of a batch simulation that
        integrated the surrogate ``integrals`` (:meth:`simulate`)."""
        terms = case_terms(result, smooth, integrals, self.terms)
        diverged = (result.status != 0).astype(float)
        per_case = sum(w * terms[k] for k, w in self.weights.items())
        # A diverged case's metrics are frozen at its failure, so their gradient would
        # reward failing earlier (less error accumulated before it): the case keeps its
        # value but gives no gradient. The margins and the stability guard are the terms
        # that see an edge before a step crosses it.
        per_case = jnp.where(diverged > 0, jax.lax.stop_gradient(per_case), per_case)
        per_case = per_case + self.divergence_penalty * diverged
        return {
            "case_terms": terms,
            "terms": {k: jnp.mean(terms[k]) for k in self.weights},
            "per_case": per_case,
            "diverged": jnp.mean(diverged),
            "value": self.aggregate(per_case, smooth),
        }

    def aggregate(self, per_case, smooth: bool):
        """The aggregate of per-case values ``(n,)`` (:func:`aggregate`): with ``smooth``
        the smooth objective's (its CVaR :func:`smooth_cvar` when :attr:`cvar_width` is
        set), otherwise the exact objective's."""
        width = self.cvar_width if smooth else None
        return aggregate(per_case, self.aggregation, self.k, self.alpha, width)
