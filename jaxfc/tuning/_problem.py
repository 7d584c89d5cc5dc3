"""A tuning problem: a closed loop, its tunables, an objective and batches of cases.

The batches are dispersed cases drawn exactly as a Monte Carlo study draws them (case
``i`` of seed ``s``: parameters from ``case_key(s, i, PARAMETER_STREAM)`` or row ``i`` of
the quasi-random table, noise from ``case_key(s, i, NOISE_STREAM)``), so a training or
validation case is the same case a study with that seed would fly.

Two functions are compiled, once each, for the batch size of the training set:
``value_and_grad`` (the smooth objective and its gradient in the unconstrained
parameters, with the exact objective and its parts as auxiliary output) and ``evaluate``
(forward only, both objectives and the per-case values). Validation sets of any size
run through ``evaluate`` in training-sized chunks (the last padded with repeats, which
are dropped), so they cost no further compilation. The loop, the case values and the
keys are arguments of the compiled functions, never constants folded into them.
"""

from __future__ import annotations

from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..sim._simulate import GRADIENT_MODES
from ..studies._dispersion import (
    NOISE_STREAM,
    DispersionSpec,
    apply_quantities,
    case_key,
    flight_key,
)
from ._objective import (
    MARGIN_KEYS,
    Objective,
    crossings,
    margin_penalty,
    stability_penalty,
)
from ._parameters import ParameterSpace, projection_load

# Forward mode carries one tangent per tunable along the flight; reverse mode pays for a
# recomputed forward pass and the adjoint whatever their number. Up to this many
# tunables forward mode is the cheaper (benchmarks/bench_gradient.py measures both).
# Beyond, reverse mode with each frame rematerialised: it stores one carry per frame
# (a few hundred kB per case over 100 s) and, measured on the default study's loop,
# runs faster and compiles in about half the time of the sqrt-memory block variant.
FORWARD_MAX_TUNABLES = 8

# A tuned MRAC with an ellipsoidal projection must keep its matched initial gains inside
# the projection's inner set (parameters.projection_load < 1); beyond PROJECTION_LOAD the
# objective pays PROJECTION_WEIGHT x (load - PROJECTION_LOAD)^2 (1.0 at 1 % over).
PROJECTION_LOAD = 0.98
PROJECTION_WEIGHT = 1.0e4


def gradient_mode(tunables: int) -> str:
    """The gradient mode ``"auto"`` picks for ``tunables`` scalar tunables: ``"forward"``
    up to :data:`FORWARD_MAX_TUNABLES`, ``"reverse"`` beyond."""
    return "forward" if tunables <= FORWARD_MAX_TUNABLES else "reverse"


class CaseBatch(eqx.Module):
    """Cases ``i`` of one seed: dispersed values ``(n, d)`` and noise keys ``(n,)``.

    Attributes:
        names: the dispersed quantities (static).
        values: ``(n, d)`` quantity values.
        keys: ``(n,)`` per-case noise keys (``(n, 2)`` key pairs for a loop with
            turbulence).
    """

    names: tuple[str, ...] = eqx.field(static=True)
    values: jax.Array
    keys: jax.Array

    @property
    def size(self) -> int:
        return int(self.keys.shape[0])

    def take(self, index) -> CaseBatch:
        index = jnp.asarray(index)
        return CaseBatch(self.names, self.values[index], self.keys[index])


def dispersed_cases(spec: DispersionSpec | None, seed: int, cases: int, loop=None) -> CaseBatch:
    """Cases ``0 .. cases - 1`` of ``seed`` (see the module docstring); ``spec = None``
    gives noise-only cases of the base loop. For a ``loop`` with turbulence each case's
    key is the pair of :func:`jaxfc.studies.flight_key` (its turbulence from stream 2)."""
    index = jnp.arange(cases)
    keys = jax.vmap(lambda i: flight_key(loop, case_key(seed, i, NOISE_STREAM), seed, i))(index)
    if spec is None or spec.size == 0:
        return CaseBatch((), jnp.zeros((cases, 0)), keys)
    table = None if spec.sampling == "random" else spec.quasi_random_table(seed, cases)
    return CaseBatch(spec.names, spec.case_values(seed, index, table), keys)


@dataclass
class TuningProblem:
    """Everything one tuning run needs (module docstring).

    Attributes:
        loop: the base closed loop (undispersed).
        space: the tunables (:class:`~jaxfc.tuning.ParameterSpace`).
        objective: the :class:`~jaxfc.tuning.Objective`.
        train: the training :class:`CaseBatch`.
        t_final, dt, solver: the simulation's horizon (s), step (s) and solver.
        gradient: how the gradient is taken: ``"auto"`` (the default: :func:`gradient_mode`
            by the number of tunables), or one of :data:`~jaxfc.sim.GRADIENT_MODES`
            (``"forward"``: ``jax.jacfwd``, one tangent per tunable carried along the
            flight; the others ``jax.value_and_grad`` with the frames kept as
            :func:`~jaxfc.sim.simulate` describes).
        block: frames per rematerialised block for ``"reverse_block"`` (``None``: the
            divisor of the frame count nearest its square root).
    """

    loop: eqx.Module
    space: ParameterSpace
    objective: Objective
    train: CaseBatch
    t_final: float
    dt: float
    solver: str = "heun"
    gradient: str = "auto"
    block: int | None = None

    def __post_init__(self):
        if self.space.kind != self.objective.kind:
            raise ValueError(
                f"the tunables are the {self.space.kind} loop's, the objective the "
                f"{self.objective.kind} loop's"
            )
        self.case_evaluations = 0
        self.traces = 0
        n = self.space.size(self.loop)
        self.gradient_mode = gradient_mode(n) if self.gradient == "auto" else self.gradient
        if self.gradient_mode not in GRADIENT_MODES:
            raise ValueError(
                f"gradient = {self.gradient!r} unknown; use 'auto' or one of "
                + ", ".join(GRADIENT_MODES)
            )
        if self.gradient_mode == "forward":
            self._value_and_grad = eqx.filter_jit(self._forward_value_and_grad)
        else:
            self._value_and_grad = eqx.filter_jit(
                jax.value_and_grad(self._smooth_with_aux, has_aux=True)
            )
        self._evaluate = eqx.filter_jit(lambda *a: self._forward(*a, gradient=None, report=True))

    def tuned_loop(self, z):
        return self.space.apply(self.loop, z)

    def _margins(self, loop, found):
        """``(penalty, margins)``: the margin penalty plus the stability guard's barrier
        (both on the tuned nominal loop), and the margins."""
        req = self.objective.margins
        if req is None:
            penalty, margins = jnp.zeros(()), jnp.zeros((0, len(MARGIN_KEYS)))
        else:
            penalty, margins = margin_penalty(loop, req, found)
        guard = self.objective.stability
        if guard is not None:
            penalty = penalty + stability_penalty(loop, guard)[0]
        load = projection_load(loop)
        if load is not None:
            # Zero inside 98 % of the projection's inner set: the tuned design stays one
            # that jaxfc.config accepts (and the projection's proof holds for).
            penalty = penalty + PROJECTION_WEIGHT * jax.nn.relu(load - PROJECTION_LOAD) ** 2
        return penalty, margins

    def stability(self, z) -> dict:
        """The stability guard of the tuned nominal loop: ``{"guard": G, "worst_pole":
        sigma*}`` (1/s), or ``{}`` without a guard."""
        guard = self.objective.stability
        if guard is None:
            return {}
        if not hasattr(self, "_stability"):

            def guarded(z, loop):
                self.traces += 1  # counts compilations
                return stability_penalty(self.space.apply(loop, z), guard)

            self._stability = eqx.filter_jit(guarded)
        g, sigma = self._stability(z, self.loop)
        return {"guard": float(g), "worst_pole": float(sigma)}

    def _forward(
        self, z, loop, names, values, keys, found, gradient="differentiated", report=False
    ):
        """The flight's objectives and parts; with ``report`` every term of
        :data:`~jaxfc.tuning.TERMS` per case (what :meth:`evaluate` reports),
        otherwise the weighted terms only (the gradient's flight integrates no surrogate
        its objective does not read)."""
        self.traces += 1  # Python runs only while tracing: counts compilations
        if gradient == "differentiated":
            gradient = self.gradient_mode
        integrals = self.objective.surrogates(report)
        tuned = self.space.apply(loop, z)
        result = self.objective.simulate(
            tuned,
            lambda lp, v: apply_quantities(names, lp, v, self.space.kind),
            values,
            keys,
            self.t_final,
            self.dt,
            self.solver,
            gradient,
            self.block,
            integrals,
        )
        penalty, margins = self._margins(tuned, found)
        smooth = self.objective.parts(result, smooth=True, integrals=integrals)
        exact = self.objective.parts(result, smooth=False, integrals=integrals)
        return {
            "smooth": smooth["value"] + penalty,
            "exact": exact["value"] + penalty,
            "margin_penalty": penalty,
            "margins": margins,
            "terms": exact["terms"],
            "smooth_terms": smooth["terms"],
            "diverged": exact["diverged"],
            "status": result.status,
            "per_case_exact": exact["per_case"],
            "per_case_terms": exact["case_terms"],
            "per_case_smooth": smooth["per_case"],
        }

    def _smooth_with_aux(self, z, loop, names, values, keys, found):
        out = self._forward(z, loop, names, values, keys, found)
        aux = {k: v for k, v in out.items() if not k.startswith("per_case") and k != "status"}
        return out["smooth"], aux

    def _forward_value_and_grad(self, z, *rest):
        """``value_and_grad`` by forward mode: ``jax.jacfwd`` pushes one tangent per
        tunable through the flight alongside the primal (one flight, batched tangents)."""

        def value(z):
            v, aux = self._smooth_with_aux(z, *rest)
            return v, (v, aux)

        grad, (v, aux) = jax.jacfwd(value, has_aux=True)(z)
        return (v, aux), grad

    def crossings(self, z) -> jax.Array:
        """Grid crossover frequencies of the tuned nominal loop (none without margins)."""
        req = self.objective.margins
        if req is None:
            return jnp.zeros((0, len(MARGIN_KEYS)))
        return jnp.asarray(crossings(self.tuned_loop(z), req.times))

    def value_and_grad(self, z):
        """``((smooth objective, aux), gradient)`` on the training batch."""
        self.case_evaluations += self.train.size
        b = self.train
        return self._value_and_grad(z, self.loop, b.names, b.values, b.keys, self.crossings(z))

    def evaluate(self, z, batch: CaseBatch | None = None, chunk: int | None = None) -> dict:
        """Both objectives, their parts and the margins on ``batch`` (default: training),
        in chunks of ``chunk`` cases (default: the training batch's size, whose program
        is compiled already; a larger chunk compiles its own, and a batch of cases costs
        far less per case than a small one); aggregates over all of ``batch``'s cases."""
        batch = self.train if batch is None else batch
        n, size = chunk or self.train.size, batch.size
        found = self.crossings(z)
        chunks = []
        for start in range(0, size, n):
            index = np.arange(start, start + n)
            part = batch.take(np.minimum(index, size - 1))
            out = self._evaluate(z, self.loop, batch.names, part.values, part.keys, found)
            keep = min(n, size - start)
            chunks.append(jax.tree_util.tree_map(np.asarray, out) | {"keep": keep})
        self.case_evaluations += size
        obj = self.objective
        per_exact = np.concatenate([c["per_case_exact"][: c["keep"]] for c in chunks])
        per_smooth = np.concatenate([c["per_case_smooth"][: c["keep"]] for c in chunks])
        penalty = float(chunks[0]["margin_penalty"])

        case_terms = {
            k: np.concatenate([c["per_case_terms"][k][: c["keep"]] for c in chunks])
            for k in chunks[0]["per_case_terms"]
        }

        return {
            "exact": float(obj.aggregate(jnp.asarray(per_exact), smooth=False)) + penalty,
            "smooth": float(obj.aggregate(jnp.asarray(per_smooth), smooth=True)) + penalty,
            "margin_penalty": penalty,
            "margins": chunks[0]["margins"],
            "terms": {k: float(np.mean(v)) for k, v in case_terms.items()},
            "diverged": float(
                np.mean(np.concatenate([c["status"][: c["keep"]] for c in chunks]) != 0)
            ),
            "per_case": per_exact,
        }

    def smooth_value(self, z) -> float:
        """The training objective the gradient method minimises (for derivative-free
        baselines: same objective, same cases)."""
        return self.evaluate(z)["smooth"]

    # -- Populations: several parameter vectors flown as one batch ---------------------
    #
    # Candidate ``p`` of a population ``zs`` (every leaf with a leading population axis)
    # flies the training cases as cases ``p * n .. p * n + n - 1`` of ONE batch of
    # ``P x n`` cases: the per-case parameters are the candidate's ``z`` and the case's
    # dispersed values, and each case builds its loop as ``evaluate`` does (tunables set,
    # then the dispersion applied), with the same noise keys for every candidate (common
    # random numbers). The cases of a batch are independent, so a candidate's results do
    # not depend on its neighbours: one that diverges (even to NaN) changes no other.

    def _set_leaves(self, loop):
        """The leaves of ``loop`` that :meth:`ParameterSpace.apply` sets: the tunables and,
        for a reference-model tunable, the re-matched initial gains."""
        space = self.space
        table = space.table
        leaves = [table[n].get(loop) for n in space.names]
        if any(table[n].reference for n in space.names):
            leaves.append(loop.controller.initial_gains)
        return leaves

    def _population_batch(self, zs, loop, values, keys):
        """Per-case parameters of a population: each candidate's tuned leaves (computed
        candidate by candidate, as :meth:`evaluate` computes them, not vectorised over
        the population, whose arithmetic may round differently) and the case's values."""
        n = keys.shape[0]
        size = self.population_size(zs)
        # Each candidate's leaves behind an optimisation barrier: computed on their own,
        # not fused into (and rounded with) whatever consumes them.
        tuned = [
            jax.lax.optimization_barrier(
                self._set_leaves(
                    self.space.apply(loop, jax.tree_util.tree_map(lambda x, p=p: x[p], zs))
                )
            )
            for p in range(size)
        ]
        stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *tuned)
        per_case = jax.tree_util.tree_map(lambda x: jnp.repeat(x, n, axis=0), stacked)
        case = jnp.tile(jnp.arange(n), size)
        return {"leaves": per_case, "v": values[case]}, keys[case], size, n, tuned

    def _forward_population(self, zs, loop, names, values, keys, found, gradient=None):
        self.traces += 1  # Python runs only while tracing: counts compilations
        # Flown for a report (every term) unless differentiated, as in _forward.
        integrals = self.objective.surrogates(report=gradient is None)
        params, case_keys, size, n, tuned = self._population_batch(zs, loop, values, keys)

        def build(lp, p):
            tuned = eqx.tree_at(self._set_leaves, lp, p["leaves"])
            return apply_quantities(names, tuned, p["v"], self.space.kind)

        result = self.objective.simulate(
            loop,
            build,
            params,
            case_keys,
            self.t_final,
            self.dt,
            self.solver,
            gradient,
            self.block,
            integrals,
        )
        # Candidate by candidate from the same leaves (vectorised, it rounds otherwise).
        penalty, margins = jax.tree_util.tree_map(
            lambda *x: jnp.stack(x),
            *[
                self._margins(eqx.tree_at(self._set_leaves, loop, tuned[p]), found[p])
                for p in range(size)
            ],
        )
        smooth = self.objective.parts(result, smooth=True, integrals=integrals)
        exact = self.objective.parts(result, smooth=False, integrals=integrals)
        rows = lambda x: x.reshape((size, n) + x.shape[1:])  # noqa: E731
        return {
            "margin_penalty": penalty,
            "margins": margins,
            "status": rows(result.status),
            "per_case_exact": rows(exact["per_case"]),
            "per_case_smooth": rows(smooth["per_case"]),
            "per_case_terms": {k: rows(v) for k, v in exact["case_terms"].items()},
            "per_case_smooth_terms": {k: rows(v) for k, v in smooth["case_terms"].items()},
        }

    def _smooth_population(self, zs, loop, names, values, keys, found):
        """Sum over the population of each candidate's smooth objective (its gradient in
        ``zs`` is each candidate's own gradient), with per-candidate parts as aux."""
        out = self._forward_population(
            zs, loop, names, values, keys, found, gradient=self.gradient_mode
        )
        o = self.objective
        smooth = jax.vmap(lambda v: o.aggregate(v, smooth=True))(out["per_case_smooth"])
        exact = jax.vmap(lambda v: o.aggregate(v, smooth=False))(out["per_case_exact"])
        smooth, exact = smooth + out["margin_penalty"], exact + out["margin_penalty"]
        aux = {
            "smooth": smooth,
            "exact": exact,
            "margin_penalty": out["margin_penalty"],
            "margins": out["margins"],
            "terms": {k: jnp.mean(out["per_case_terms"][k], axis=1) for k in o.weights},
            "smooth_terms": {
                k: jnp.mean(out["per_case_smooth_terms"][k], axis=1) for k in o.weights
            },
            "diverged": jnp.mean((out["status"] != 0).astype(float), axis=1),
        }
        return jnp.sum(smooth), aux

    def _population_crossings(self, zs, size: int):
        return jnp.stack(
            [self.crossings(jax.tree_util.tree_map(lambda x, p=p: x[p], zs)) for p in range(size)]
        )

    @staticmethod
    def population_size(zs) -> int:
        return int(jax.tree_util.tree_leaves(zs)[0].shape[0])

    def evaluate_population(self, zs) -> dict:
        """:meth:`evaluate` of every candidate of ``zs`` (leaves with a leading population
        axis ``P``) on the training cases, all ``P x n`` cases flown as one batch by one
        program (compiled once per population size). Returns per-candidate arrays:
        ``exact``, ``smooth``, ``margin_penalty`` and ``diverged`` ``(P,)``, ``margins``,
        ``terms`` (name -> ``(P,)``) and ``per_case`` ``(P, n)``. What each candidate's
        cases fly (per-case values, terms, divergence) is, bit for bit, what
        :meth:`evaluate` gives it alone; the frozen-time penalties (margins, stability
        guard: computed on the tuned nominal loop, not flown) agree to float32 rounding,
        as XLA fuses their arithmetic differently in the two programs."""
        if not hasattr(self, "_evaluate_population"):
            self._evaluate_population = eqx.filter_jit(self._forward_population)
        size = self.population_size(zs)
        b = self.train
        found = self._population_crossings(zs, size)
        out = self._evaluate_population(zs, self.loop, b.names, b.values, b.keys, found)
        out = jax.tree_util.tree_map(np.asarray, out)
        self.case_evaluations += size * b.size
        o = self.objective

        def agg(v, smooth):
            return float(o.aggregate(jnp.asarray(v), smooth))

        penalty = [float(p) for p in out["margin_penalty"]]
        return {
            "exact": np.array(
                [agg(v, False) + p for v, p in zip(out["per_case_exact"], penalty, strict=True)]
            ),
            "smooth": np.array(
                [agg(v, True) + p for v, p in zip(out["per_case_smooth"], penalty, strict=True)]
            ),
            "margin_penalty": np.array(penalty),
            "margins": out["margins"],
            "terms": {
                k: np.array([float(np.mean(row)) for row in v])
                for k, v in out["per_case_terms"].items()
            },
            "diverged": np.array([float(np.mean(row != 0)) for row in out["status"]]),
            "per_case": out["per_case_exact"],
        }

    def smooth_values(self, zs) -> np.ndarray:
        """The smooth training objective of every candidate of ``zs`` (one batch)."""
        return self.evaluate_population(zs)["smooth"]

    def value_and_grad_population(self, zs):
        """``((smooth objectives (P,), aux), gradients)`` of every candidate of ``zs`` on
        the training batch, flown as one batch of ``P x n`` cases (multi-start): the
        gradient of the sum of the candidates' objectives, whose part in candidate ``p``
        is candidate ``p``'s own gradient. ``aux`` holds per-candidate ``exact``, parts
        and margins."""
        if not hasattr(self, "_value_and_grad_population"):
            if self.gradient_mode == "forward":

                def forward(zs, *rest):
                    def value(zs):
                        v, aux = self._smooth_population(zs, *rest)
                        return v, (v, aux)

                    grad, (v, aux) = jax.jacfwd(value, has_aux=True)(zs)
                    return (v, aux), grad

                self._value_and_grad_population = eqx.filter_jit(forward)
            else:
                self._value_and_grad_population = eqx.filter_jit(
                    jax.value_and_grad(self._smooth_population, has_aux=True)
                )
        size = self.population_size(zs)
        b = self.train
        found = self._population_crossings(zs, size)
        self.case_evaluations += size * b.size
        (_, aux), grad = self._value_and_grad_population(
            zs, self.loop, b.names, b.values, b.keys, found
        )
        return (aux["smooth"], aux), grad
