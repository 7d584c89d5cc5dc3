"""The optimiser loops (optax with step acceptance, L-BFGS, multi-start) and the
derivative-free baselines (CMA-ES, Nelder-Mead, random search).

:func:`optimise` runs any optax optimiser, chosen by name, on a compiled
``value_and_grad``; the learning rate is an optax *injected hyperparameter*, so reducing
it after a rejected step changes the optimiser's state, not its code, and nothing is
recompiled. A step whose objective or gradient is not finite is rejected (the iterate
and the optimiser state stay where they were) and the learning rate is multiplied by
``lr_decay``. Early stopping ends the loop when the best objective has not improved by
``min_improvement`` (relative) for ``patience`` steps.

**Step acceptance** (:class:`Acceptance`, backtracking). Gradients do not see a cliff
(a case leaving the stable region) before a step crosses it, and momentum carries the
iterate on. With ``accept`` given, a proposal whose *exact* objective (``aux["exact"]``,
or the value itself when the objective has no ``"exact"``) exceeds the current one by
more than ``max_increase`` (a fraction of its magnitude), or that is not finite, is
rejected and the same update is retried shorter, scaled by ``shrink`` per try; the
optimiser's state (momentum) advances only with an accepted step. After ``max_tries``
rejections of one update the learning rate is multiplied by ``lr_decay`` and the
optimiser's moments are reset at the current iterate, so momentum built up towards the
cliff is dropped. Every try is one evaluation and one history entry (its ``step_scale``
says how far along the update it went).

**L-BFGS** (:func:`lbfgs`): ``optax.lbfgs`` with its zoom line search, each line search
starting from the unit quasi-Newton step. A line search that finds no decrease (out of
trials at a cliff the gradient does not see, or at a kink) returns its last trial, which
may be worse than the current point: that step is refused (an entry with ``accepted``
false), L-BFGS restarts at the current point with its memory cleared, and a restarted
step that finds no decrease either ends the run. The line search
needs the objective and its gradient at trial points; it gets them from the same
compiled ``value_and_grad`` through a host callback (``jax.pure_callback`` under a
``custom_vjp`` whose backward pass uses the returned gradient), so the optax update
compiles once around a callback and every trial runs the compiled simulator. Each trial
is counted (one ``value_and_grad`` call each). XLA's CPU thread pool has one thread per
CPU of the process; a compiled program that calls another from its callback holds one
while the other runs, so on one CPU (a one-core container, a process pinned to a core)
the step runs op by op instead (:func:`_one_cpu`; the same optax algorithm, about 0.4 s
of dispatch a step), and its callback calls the objective directly.

**Multi-start** (:func:`optimise_starts`): ``S`` starting points, each with its own
optimiser state, learning rate and acceptance, advance in lockstep; each step's ``S``
proposals are flown as ONE batch (``value_and_grad_batch``, e.g.
:meth:`~jaxfc.tuning.TuningProblem.value_and_grad_population`). A start whose
proposal is not finite is rejected alone (per-start NaN guard); the cases of the batch
are independent, so a diverged start changes no other. The best start is the one with
the lowest best objective.

**CMA-ES** (:func:`cmaes`) uses pycma (``cma``), the reference implementation of
Hansen's CMA-ES, rather than evosax: pycma is the algorithm as published and maintained
by its author, with its default population, step-size and restart rules, and its
ask/tell interface takes values from any evaluator, so each generation's whole
population is flown as ONE batch (candidates x cases) by the same compiled simulator as
the gradient method (:meth:`~jaxfc.tuning.TuningProblem.evaluate_population`).
What CMA-ES itself computes per generation (a covariance update in a handful of
dimensions) costs microseconds against a batch of closed-loop flights, so a JAX-native
strategy would gain nothing there, and pycma needs only NumPy (evosax pins its own
JAX-stack versions).

:func:`nelder_mead` and :func:`random_search` minimise the same objective without
gradients, over the same unconstrained parameters, for a budget of objective
evaluations; a non-finite value counts as a very bad one.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

_BAD = 1e12  # what a derivative-free method sees for a non-finite objective


def make_optimizer(name: str, learning_rate: float) -> optax.GradientTransformation:
    """The optax optimiser ``name`` (e.g. ``"adam"``, ``"sgd"``, ``"lion"``) with its
    learning rate as an injected (state) hyperparameter."""
    factory = getattr(optax, name, None)
    if factory is None or not callable(factory):
        raise ValueError(f"optax has no optimiser {name!r} (e.g. 'adam', 'sgd', 'adamw', 'lion')")
    return optax.inject_hyperparams(factory)(learning_rate=learning_rate)


def _finite(value, grad) -> bool:
    leaves = jax.tree_util.tree_leaves(grad)
    return bool(np.isfinite(value)) and all(bool(np.all(np.isfinite(g))) for g in leaves)


@dataclass(frozen=True)
class Acceptance:
    """Backtracking step acceptance (module docstring).

    Attributes:
        max_increase: the fraction by which the exact objective may rise in one step
            (0: it may not rise at all).
        shrink: the factor on the update per retry, in (0, 1).
        max_tries: rejections of one update before the learning rate is cut and the
            moments reset.
    """

    max_increase: float = 0.0
    shrink: float = 0.5
    max_tries: int = 4

    def __post_init__(self):
        if not self.max_increase >= 0:
            raise ValueError(f"Acceptance: max_increase = {self.max_increase} must be >= 0")
        if not 0 < self.shrink < 1:
            raise ValueError(f"Acceptance: shrink = {self.shrink} must be in (0, 1)")
        if not self.max_tries >= 1:
            raise ValueError(f"Acceptance: max_tries = {self.max_tries} must be >= 1")


def _exact(value, aux) -> float:
    if isinstance(aux, dict) and "exact" in aux:
        return float(aux["exact"])
    return float(value)


def _set_lr(state, lr):
    old = state.hyperparams["learning_rate"]
    state.hyperparams["learning_rate"] = jnp.asarray(lr, old.dtype)


class _Descent:
    """One start of :func:`optimise`: proposes the next point, then takes its value."""

    def __init__(self, opt, z, value, aux, grad, learning_rate, lr_decay, accept, min_improvement):
        self.opt, self.accept = opt, accept
        self.lr_decay, self.min_improvement = lr_decay, min_improvement
        self.state = opt.init(z)
        self.z, self.f, self.aux, self.g = z, float(value), aux, grad
        self.alive = _finite(float(value), grad)
        self.best_f = self.f if self.alive else np.inf
        self.best_z, self.since_best = z, 0
        self.pending = None  # (updates, new state, scale, tries) of the update being tried
        self.first = {
            "step": 0,
            "value": float(value),
            "accepted": True,
            "learning_rate": learning_rate,
            "step_scale": 1.0,
            "z": z,
            "aux": aux,
        }

    def propose(self):
        if not self.alive:
            return self.z
        if self.pending is None:
            updates, new_state = self.opt.update(self.g, self.state, self.z)
            self.pending = (updates, new_state, 1.0, 0)
        updates, _, scale, _ = self.pending
        return optax.apply_updates(self.z, jax.tree_util.tree_map(lambda u: scale * u, updates))

    def observe(self, step, z_new, value, aux, grad) -> dict:
        updates, new_state, scale, tries = self.pending
        lr = float(self.state.hyperparams["learning_rate"])
        ok = _finite(float(value), grad)
        cliff = False
        if ok and self.accept is not None:
            limit = self.exact + self.accept.max_increase * abs(self.exact)
            cliff = not _exact(value, aux) <= limit
        accepted = ok and not cliff
        entry = {
            "step": step,
            "value": float(value),
            "accepted": accepted,
            "learning_rate": lr,
            "step_scale": scale,
            "z": z_new,
            "aux": aux,
        }
        if accepted:
            self.z, self.f, self.aux, self.g, self.state = z_new, float(value), aux, grad, new_state
            self.pending = None
            if self.f < self.best_f - self.min_improvement * abs(self.best_f):
                self.best_f, self.best_z, self.since_best = self.f, self.z, 0
            else:
                self.since_best += 1
            return entry
        self.since_best += 1
        if self.accept is None:  # a non-finite step: cut the rate, recompute the update
            _set_lr(self.state, lr * self.lr_decay)
            self.pending = None
        elif tries + 1 < self.accept.max_tries:  # retry the same update, shorter
            self.pending = (updates, new_state, scale * self.accept.shrink, tries + 1)
        else:  # give up on this update: cut the rate and drop the momentum
            self.state = self.opt.init(self.z)
            _set_lr(self.state, lr * self.lr_decay)
            self.pending = None
        return entry

    @property
    def exact(self) -> float:
        return _exact(self.f, self.aux)


def optimise(
    value_and_grad: Callable,
    z0,
    steps: int,
    optimizer: str = "adam",
    learning_rate: float = 0.05,
    lr_decay: float = 0.5,
    patience: int | None = None,
    min_improvement: float = 0.0,
    callback: Callable | None = None,
    accept: Acceptance | None = None,
):
    """Minimise from ``z0``; ``value_and_grad(z) -> ((value, aux), grad)``.

    Returns ``(z_best, history)``: ``history[0]`` is the start, then one entry per
    evaluated proposal with ``value``, ``accepted``, ``learning_rate``, ``step_scale``,
    ``z`` and ``aux`` (the proposal's, also when rejected). ``callback(entry)`` is called
    after every step. ``accept``: step acceptance (module docstring).
    """
    opt = make_optimizer(optimizer, learning_rate)
    (f, aux), g = value_and_grad(z0)
    if not _finite(float(f), g):
        raise FloatingPointError(f"the objective or its gradient is not finite at the start ({f})")
    run = _Descent(opt, z0, f, aux, g, learning_rate, lr_decay, accept, min_improvement)
    history = [run.first]
    for step in range(1, steps + 1):
        z_new = run.propose()
        (f_new, aux_new), g_new = value_and_grad(z_new)
        entry = run.observe(step, z_new, f_new, aux_new, g_new)
        history.append(entry)
        if callback is not None:
            callback(entry)
        if patience is not None and run.since_best >= patience:
            break
    return run.best_z, history


def _index(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def _stack(trees):
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *trees)


def spread_starts(z0, starts: int, spread: float, key):
    """``starts`` starting points: ``z0`` and ``starts - 1`` points ``z0 + spread N(0, I)``
    in the unconstrained parameters; leaves with a leading start axis."""
    x0, unravel = ravel_pytree(z0)
    noise = jax.random.normal(key, (max(starts - 1, 0), x0.size), x0.dtype)
    points = jnp.concatenate([x0[None], x0[None] + spread * noise])
    return jax.vmap(unravel)(points)


def optimise_starts(
    value_and_grad_batch: Callable,
    zs,
    steps: int,
    optimizer: str = "adam",
    learning_rate: float = 0.05,
    lr_decay: float = 0.5,
    patience: int | None = None,
    min_improvement: float = 0.0,
    callback: Callable | None = None,
    accept: Acceptance | None = None,
):
    """Multi-start :func:`optimise` (module docstring) from the starts ``zs`` (leaves with
    a leading start axis); ``value_and_grad_batch(zs) -> ((values (S,), aux), grads)``
    with ``aux`` and ``grads`` per start on their leading axis.

    Returns ``(z_best, best_start, histories)``: one history per start (as
    :func:`optimise`'s; a start not finite at its start has only its first entry, marked
    not accepted). The loop ends after ``steps`` or when every start has stopped early;
    a stopped start is flown on at its current point (the batch keeps its size) without
    further entries. ``callback(entries)`` gets each step's new entries.
    """
    size = int(jax.tree_util.tree_leaves(zs)[0].shape[0])
    opt = make_optimizer(optimizer, learning_rate)
    (f, aux), g = value_and_grad_batch(zs)
    runs = []
    for s in range(size):
        run = _Descent(
            opt,
            _index(zs, s),
            float(f[s]),
            _index(aux, s),
            _index(g, s),
            learning_rate,
            lr_decay,
            accept,
            min_improvement,
        )
        run.first["start"] = s
        if not run.alive:
            run.first["accepted"] = False
        runs.append(run)
    if not any(r.alive for r in runs):
        raise FloatingPointError(
            f"the objective or its gradient is not finite at every start ({f})"
        )
    histories = [[r.first] for r in runs]
    stopped = [not r.alive for r in runs]
    for step in range(1, steps + 1):
        proposals = [r.z if stop else r.propose() for r, stop in zip(runs, stopped, strict=True)]
        (f, aux), g = value_and_grad_batch(_stack(proposals))
        entries = []
        for s, r in enumerate(runs):
            if stopped[s]:
                continue
            entry = r.observe(step, proposals[s], float(f[s]), _index(aux, s), _index(g, s))
            entry["start"] = s
            histories[s].append(entry)
            entries.append(entry)
            if patience is not None and r.since_best >= patience:
                stopped[s] = True
        if callback is not None:
            callback(entries)
        if all(stopped):
            break
    best = int(np.argmin([r.best_f for r in runs]))
    return runs[best].best_z, best, histories


def lbfgs(
    value_and_grad: Callable,
    z0,
    steps: int,
    memory_size: int = 10,
    max_linesearch_steps: int = 20,
    patience: int | None = None,
    min_improvement: float = 0.0,
    callback: Callable | None = None,
):
    """``optax.lbfgs`` with its zoom line search from ``z0`` (module docstring);
    ``value_and_grad(z) -> ((value, aux), grad)``, e.g. the compiled problem's.

    Returns ``(z_best, history)`` like :func:`optimise`; an entry is one L-BFGS step
    (its ``evaluations``: the ``value_and_grad`` calls it took, line-search trials
    included; ``learning_rate``: the step length the line search chose; ``accepted``:
    whether it descended). A step that does not descend is refused and L-BFGS restarts
    from the current point; a second one in a row, or a step whose objective is not
    finite, ends the run, the best point kept.
    """
    x0, unravel = ravel_pytree(z0)
    dtype = x0.dtype
    # The trial points come back through ``unravel``; start from it too, so that the start
    # and the trials have the same types (a weakly typed start would compile twice).
    z0 = unravel(x0)
    seen: list = []  # (x, value, aux, flat gradient) of every evaluation, in order
    # A host callback runs with the device it runs on as JAX's default device, which is
    # part of the key under which jit caches a compiled function: called there as it is,
    # a compiled ``value_and_grad`` that the caller has called before (a warm-up, a
    # timing) would be traced and compiled once more. The caller's default goes along.
    device = jax.config.jax_default_device

    def host(x):
        x = np.asarray(x)
        # The one-CPU path runs the step with jit off; the objective stays compiled.
        with jax.disable_jit(False), jax.default_device(device):
            (v, aux), g = value_and_grad(unravel(jnp.asarray(x, dtype)))
        flat_g = np.asarray(ravel_pytree(g)[0], dtype)
        seen.append((x, float(v), aux, flat_g))
        return np.asarray(v, dtype), flat_g

    opt, step_fn, start_fn = _lbfgs_program(
        tuple(x0.shape), np.dtype(dtype).name, memory_size, max_linesearch_steps, _one_cpu()
    )
    _LBFGS_HOST.append(host)
    try:
        return _lbfgs_run(
            opt,
            step_fn,
            start_fn,
            seen,
            x0,
            z0,
            unravel,
            steps,
            patience,
            min_improvement,
            callback,
        )
    finally:
        _LBFGS_HOST.pop()


# The objective L-BFGS calls from inside its compiled step, innermost run last. The step
# program calls it through ``_lbfgs_host``, so one compiled program per shape serves every
# run: a second run (or a warm-up run before a timed one) compiles nothing.
_LBFGS_HOST: list = []


def _lbfgs_host(x):
    return _LBFGS_HOST[-1](x)


@functools.lru_cache(maxsize=16)
def _lbfgs_program(
    shape: tuple, dtype_name: str, memory_size: int, max_linesearch_steps: int, eager: bool
):
    """``(optimiser, step, start evaluation)`` of L-BFGS on a flat vector of ``shape``,
    jitted, or run op by op when ``eager``; the objective is the innermost :func:`lbfgs`
    run's (``_LBFGS_HOST``)."""
    dtype = np.dtype(dtype_name)
    shapes = (jax.ShapeDtypeStruct((), dtype), jax.ShapeDtypeStruct(shape, dtype))

    @jax.custom_vjp
    def value_fn(x):
        return jax.pure_callback(_lbfgs_host, shapes, x)[0]

    def fwd(x):
        v, g = jax.pure_callback(_lbfgs_host, shapes, x)
        return v, g

    value_fn.defvjp(fwd, lambda g, ct: (ct * g,))
    # Every line search starts from the unit quasi-Newton step (optax.lbfgs's own default;
    # the line search's default, "keep", starts from the last step length, so once a step
    # was cut short the following ones stay short and the run crawls).
    opt = optax.lbfgs(
        memory_size=memory_size,
        linesearch=optax.scale_by_zoom_linesearch(
            max_linesearch_steps=max_linesearch_steps, initial_guess_strategy="one"
        ),
    )
    value_and_grad_fn = optax.value_and_grad_from_state(value_fn)

    def step(x, state):
        v, g = value_and_grad_fn(x, state=state)
        updates, state = opt.update(g, state, x, value=v, grad=g, value_fn=value_fn)
        return optax.apply_updates(x, updates), state

    if eager:
        # XLA's CPU thread pool has as many threads as the process has CPUs; a compiled
        # step holds the only one while its callback runs the compiled objective, which
        # then waits for it forever. With one CPU the step runs op by op (jit off), and
        # its callbacks call the objective directly: the same algorithm, about 0.4 s more
        # a step.
        def step_fn(x, state):
            with jax.disable_jit():
                return step(x, state)

        def start_fn(x):
            with jax.disable_jit():
                return jax.pure_callback(_lbfgs_host, shapes, x)

        return opt, step_fn, start_fn
    step_fn = jax.jit(step)

    # The start is evaluated through the callback too, as every trial is.
    start_fn = jax.jit(lambda x: jax.pure_callback(_lbfgs_host, shapes, x))
    return opt, step_fn, start_fn


def _one_cpu() -> bool:
    """Whether this process may run on one CPU only (its affinity, which sizes XLA's CPU
    thread pool)."""
    try:
        return len(os.sched_getaffinity(0)) < 2
    except AttributeError:  # no affinity on this platform
        return (os.cpu_count() or 1) < 2


def _lbfgs_run(
    opt, step_fn, start_fn, seen, x0, z0, unravel, steps, patience, min_improvement, callback
):
    f, g = start_fn(x0)
    _, f_start, aux, _ = seen[-1]
    if not _finite(f_start, g):
        raise FloatingPointError(
            f"the objective or its gradient is not finite at the start ({f_start})"
        )

    def fresh(x, f, g):
        # A new L-BFGS state at ``x``, its value and gradient known, so the first step
        # does not repeat the evaluation.
        return optax.tree_utils.tree_set(opt.init(x), value=f, grad=g)

    state = fresh(x0, f, g)
    x, g_x = x0, g
    f = f_start
    history = [
        {
            "step": 0,
            "value": f_start,
            "accepted": True,
            "learning_rate": 0.0,
            "step_scale": 1.0,
            "evaluations": 1,
            "z": z0,
            "aux": aux,
        }
    ]
    best_f, best_z, since_best = float(f), z0, 0
    restarted = False
    for step in range(1, steps + 1):
        before = len(seen)
        x_new, state_new = step_fn(x, state)
        x_np = np.asarray(x_new)
        trials = seen[before:]
        if trials:
            gap = [np.max(np.abs(t[0] - x_np)) for t in trials]
            _, value, aux, g_new = trials[int(np.argmin(gap))]
        else:
            value, aux, g_new = float("nan"), {}, None
        finite = bool(np.isfinite(value)) and bool(np.all(np.isfinite(x_np)))
        # A line search that found no decrease (it ran out of trials, e.g. at a cliff
        # the gradient does not see) returns its last trial, which may be worse: that
        # step is refused, and L-BFGS restarts at the current point (its memory, built
        # on the other side, goes). A restarted step that fails too ends the run.
        descended = finite and value < f
        entry = {
            "step": step,
            "value": value,
            "accepted": descended,
            "learning_rate": float(optax.tree_utils.tree_get(state_new, "learning_rate")),
            "step_scale": 1.0,
            "evaluations": len(trials),
            "z": unravel(x_new),
            "aux": aux,
        }
        history.append(entry)
        if callback is not None:
            callback(entry)
        if not finite:
            break
        if descended:
            x, f, g_x, state, restarted = x_new, value, jnp.asarray(g_new), state_new, False
        elif restarted:
            break
        else:
            state, restarted = fresh(x, jnp.asarray(f, x0.dtype), g_x), True
        if descended and value < best_f - min_improvement * abs(best_f):
            best_f, best_z, since_best = value, entry["z"], 0
        else:
            since_best += 1
        if patience is not None and since_best >= patience:
            break
    return best_z, history


def _flat(objective: Callable, z0):
    x0, unravel = ravel_pytree(z0)

    def f(x):
        v = float(objective(unravel(jnp.asarray(x, dtype=x0.dtype))))
        return v if np.isfinite(v) else _BAD

    return np.asarray(x0, dtype=float), unravel, f


def nelder_mead(objective: Callable, z0, evaluations: int, initial_step: float = 0.5):
    """SciPy Nelder-Mead on the unconstrained parameters for ``evaluations`` objective
    calls, from a simplex of ``initial_step`` around ``z0``. Returns ``(z_best, trace)``
    with ``trace`` the value of every evaluation, in order."""
    from scipy.optimize import minimize

    x0, unravel, f = _flat(objective, z0)
    trace: list[float] = []

    def counted(x):
        v = f(x)
        trace.append(v)
        return v

    simplex = np.vstack([x0] + [x0 + initial_step * e for e in np.eye(x0.size)])
    res = minimize(
        counted,
        x0,
        method="Nelder-Mead",
        options={"maxfev": evaluations, "initial_simplex": simplex, "xatol": 1e-6, "fatol": 0.0},
    )
    return unravel(jnp.asarray(res.x, dtype=jnp.result_type(float))), trace


def random_search(objective: Callable, z0, evaluations: int, key, scale: float = 1.0):
    """Random search: ``z0`` and ``evaluations - 1`` points ``z0 + scale * N(0, I)`` (in
    the unconstrained parameters); returns ``(z_best, trace)``."""
    x0, unravel, f = _flat(objective, z0)
    steps = np.asarray(jax.random.normal(key, (max(evaluations - 1, 0), x0.size)))
    points = np.vstack([x0, x0 + scale * steps])
    trace = [f(x) for x in points]
    return unravel(jnp.asarray(points[int(np.argmin(trace))])), trace


def finite_difference(objective: Callable, z: dict, name: str, index=(), rel_step: float = 1e-4):
    """Central difference of ``objective`` in ``z[name][index]`` (for checking gradients)."""
    base = z[name]
    h = rel_step * max(1.0, float(np.abs(np.asarray(base)[index])))
    plus = {**z, name: base.at[index].add(h)}
    minus = {**z, name: base.at[index].add(-h)}
    return (float(objective(plus)) - float(objective(minus))) / (2 * h)


def gradient_check(
    value_and_grad: Callable,
    value: Callable,
    z,
    directions: int = 2,
    step: float = 0.02,
    seed: int = 0,
) -> dict:
    """The gradient against the objective's own central differences at ``z``.

    Along the steepest-descent direction and ``directions`` random ones (unit vectors in
    the unconstrained parameters), the directional derivative ``g . d`` of
    ``value_and_grad(z) -> ((value, aux), grad)`` is compared with ``(value(z + h d) -
    value(z - h d)) / 2h`` (``h = step``). Each direction's error is ``|g . d - fd|``
    over ``|g|``, the largest directional derivative there is, so a direction nearly
    orthogonal to the gradient counts no more than one along it.

    A gradient that disagrees with its objective's differences is a derivative of some
    other function: typically a smooth surrogate whose band the integration step does
    not resolve (a signal that crosses the band within one step contributes to the
    integral by the step's sample points, and its derivative is a few spikes), so that
    a descent direction is not one. Returns ``{"step", "gradient_norm", "directions":
    [{"name", "gradient", "difference", "error"}], "worst_error"}``.
    """
    if directions < 0:
        raise ValueError(f"gradient_check: directions = {directions} must be >= 0")
    if not step > 0:
        raise ValueError(f"gradient_check: step = {step} must be > 0")
    x, unravel = ravel_pytree(z)
    (_, _), g = value_and_grad(z)
    g = np.asarray(ravel_pytree(g)[0], float)
    norm = float(np.linalg.norm(g))
    if not np.isfinite(norm) or norm == 0.0:
        return {"step": step, "gradient_norm": norm, "directions": [], "worst_error": None}
    rng = np.random.default_rng(seed)
    dirs = [("steepest descent", -g / norm)]
    for k in range(directions):
        d = rng.standard_normal(x.size)
        dirs.append((f"random {k + 1}", d / np.linalg.norm(d)))
    rows = []
    for name, d in dirs:
        at = lambda a, d=d: unravel(jnp.asarray(np.asarray(x) + a * d, x.dtype))  # noqa: E731
        fd = (float(value(at(step))) - float(value(at(-step)))) / (2 * step)
        ad = float(g @ d)
        rows.append({"name": name, "gradient": ad, "difference": fd, "error": abs(ad - fd) / norm})
    worst = max(r["error"] for r in rows)
    return {"step": step, "gradient_norm": norm, "directions": rows, "worst_error": worst}


def cmaes(
    population_objective: Callable,
    z0,
    evaluations: int,
    population: int,
    sigma: float,
    seed: int = 0,
):
    """CMA-ES (pycma) from the mean ``z0`` with step size ``sigma`` (in the unconstrained
    parameters) and ``population`` candidates per generation, for ``evaluations //
    population`` generations (at least one), or until pycma's own stopping rules end it.

    ``population_objective(zs) -> (population,)`` values scores a whole generation at
    once (``zs``: leaves with a leading candidate axis), e.g.
    :meth:`~jaxfc.tuning.TuningProblem.smooth_values`, which flies it as one
    batch. A non-finite value counts as a very bad one. Returns ``(z_best, trace)``,
    ``trace`` the value of every candidate, generation by generation.
    """
    import cma

    x0, unravel = ravel_pytree(z0)
    if x0.size < 2:
        raise ValueError(
            f"CMA-ES needs at least 2 unconstrained parameters; these tunables have {x0.size}"
        )
    if population < 2:
        raise ValueError(f"CMA-ES: population = {population} must be at least 2")
    options = {
        "popsize": population,
        "seed": seed + 1,  # pycma reads 0 as "seed from the clock"
        "verbose": -9,
        "maxfevals": np.inf,
        "tolfun": 0.0,
        "tolx": 0.0,
        "tolflatfitness": 10**9,
    }
    es = cma.CMAEvolutionStrategy(np.asarray(x0, dtype=float), sigma, options)
    trace: list[float] = []
    best_v, best_x = np.inf, np.asarray(x0, dtype=float)
    for _ in range(max(1, evaluations // population)):
        candidates = es.ask()
        zs = jax.vmap(unravel)(jnp.asarray(np.stack(candidates), dtype=x0.dtype))
        values = np.asarray(population_objective(zs), dtype=float).reshape(-1)
        values = np.where(np.isfinite(values), values, _BAD)
        es.tell(candidates, values.tolist())
        trace.extend(float(v) for v in values)
        i = int(np.argmin(values))
        if values[i] < best_v:
            best_v, best_x = float(values[i]), np.asarray(candidates[i])
        if es.stop():
            break
    return unravel(jnp.asarray(best_x, dtype=x0.dtype)), trace
