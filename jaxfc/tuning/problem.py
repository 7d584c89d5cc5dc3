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

from ..dispersion import NOISE_STREAM, DispersionSpec, apply_quantities, case_key
from ..simulate import GRADIENT_MODES
from .objective import MARGIN_KEYS, Objective, aggregate, crossings, margin_penalty
from .parameters import ParameterSpace

__all__ = ["CaseBatch", "TuningProblem", "dispersed_cases", "gradient_mode", "FORWARD_MAX_TUNABLES"]

# Forward mode carries one tangent per tunable along the flight; reverse mode pays for a
# recomputed forward pass and the adjoint whatever their number. Up to this many
# tunables forward mode is the cheaper (benchmarks/bench_gradient.py measures both).
FORWARD_MAX_TUNABLES = 8


def gradient_mode(tunables: int) -> str:
    """The gradient mode ``"auto"`` picks for ``tunables`` scalar tunables: ``"forward"``
    up to :data:`FORWARD_MAX_TUNABLES`, ``"reverse_block"`` beyond."""
    return "forward" if tunables <= FORWARD_MAX_TUNABLES else "reverse_block"


class CaseBatch(eqx.Module):
    """Cases ``i`` of one seed: dispersed values ``(n, d)`` and noise keys ``(n,)``.

    Attributes:
        names: the dispersed quantities (static).
        values: ``(n, d)`` quantity values.
        keys: ``(n,)`` per-case noise keys.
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


def dispersed_cases(spec: DispersionSpec | None, seed: int, cases: int) -> CaseBatch:
    """Cases ``0 .. cases - 1`` of ``seed`` (see the module docstring); ``spec = None``
    gives noise-only cases of the base loop."""
    index = jnp.arange(cases)
    keys = jax.vmap(lambda i: case_key(seed, i, NOISE_STREAM))(index)
    if spec is None or spec.size == 0:
        return CaseBatch((), jnp.zeros((cases, 0)), keys)
    if spec.sampling == "random":
        u = spec.uniforms(seed, index)
    else:
        u = jnp.asarray(spec.quasi_random_table(seed, cases))
    return CaseBatch(spec.names, jax.vmap(spec.transform)(u), keys)


@dataclass
class TuningProblem:
    """Everything one tuning run needs (module docstring).

    Attributes:
        loop: the base closed loop (undispersed).
        space: the tunables (:class:`~jaxfc.tuning.parameters.ParameterSpace`).
        objective: the :class:`~jaxfc.tuning.objective.Objective`.
        train: the training :class:`CaseBatch`.
        t_final, dt, solver: the simulation's horizon (s), step (s) and solver.
        gradient: how the gradient is taken: ``"auto"`` (the default: :func:`gradient_mode`
            by the number of tunables), or one of :data:`~jaxfc.simulate.GRADIENT_MODES`
            (``"forward"``: ``jax.jacfwd``, one tangent per tunable carried along the
            flight; the others ``jax.value_and_grad`` with the frames kept as
            :func:`~jaxfc.simulate.simulate` describes).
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
        self._evaluate = eqx.filter_jit(lambda *a: self._forward(*a, gradient=None))

    def tuned_loop(self, z):
        return self.space.apply(self.loop, z)

    def _margins(self, loop, found):
        req = self.objective.margins
        if req is None:
            return jnp.zeros(()), jnp.zeros((0, len(MARGIN_KEYS)))
        return margin_penalty(loop, req, found)

    def _forward(self, z, loop, names, values, keys, found, gradient="differentiated"):
        self.traces += 1  # Python runs only while tracing: counts compilations
        if gradient == "differentiated":
            gradient = self.gradient_mode
        tuned = self.space.apply(loop, z)
        result = self.objective.simulate(
            tuned,
            lambda lp, v: apply_quantities(names, lp, v),
            values,
            keys,
            self.t_final,
            self.dt,
            self.solver,
            gradient,
            self.block,
        )
        penalty, margins = self._margins(tuned, found)
        smooth = self.objective.parts(result, smooth=True)
        exact = self.objective.parts(result, smooth=False)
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

    def evaluate(self, z, batch: CaseBatch | None = None) -> dict:
        """Both objectives, their parts and the margins on ``batch`` (default: training),
        in training-sized chunks; aggregates over all of ``batch``'s cases."""
        batch = self.train if batch is None else batch
        n, size = self.train.size, batch.size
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
            "exact": float(aggregate(jnp.asarray(per_exact), obj.aggregation, obj.k, obj.alpha))
            + penalty,
            "smooth": float(aggregate(jnp.asarray(per_smooth), obj.aggregation, obj.k, obj.alpha))
            + penalty,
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
