"""The optimiser loop (optax, NaN/inf guard, early stopping) and derivative-free baselines.

:func:`optimise` runs any optax optimiser, chosen by name, on a compiled
``value_and_grad``; the learning rate is an optax *injected hyperparameter*, so reducing
it after a rejected step changes the optimiser's state, not its code, and nothing is
recompiled. A step whose objective or gradient is not finite is rejected (the iterate
and the optimiser state stay where they were) and the learning rate is multiplied by
``lr_decay``. Early stopping ends the loop when the best objective has not improved by
``min_improvement`` (relative) for ``patience`` steps.

:func:`nelder_mead` and :func:`random_search` minimise the same objective without
gradients, over the same unconstrained parameters, for a budget of objective
evaluations; a non-finite value counts as a very bad one.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

__all__ = ["optimise", "make_optimizer", "nelder_mead", "random_search", "finite_difference"]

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
):
    """Minimise from ``z0``; ``value_and_grad(z) -> ((value, aux), grad)``.

    Returns ``(z_best, history)``: ``history[0]`` is the start, then one entry per step
    with ``value``, ``accepted``, ``learning_rate``, ``z`` and ``aux`` (the proposal's,
    also when rejected). ``callback(entry)`` is called after every step.
    """
    opt = make_optimizer(optimizer, learning_rate)
    state = opt.init(z0)
    z = z0
    (f, aux), g = value_and_grad(z)
    if not _finite(float(f), g):
        raise FloatingPointError(f"the objective or its gradient is not finite at the start ({f})")
    best_f, best_z, since_best = float(f), z, 0
    history = [
        {
            "step": 0,
            "value": float(f),
            "accepted": True,
            "learning_rate": learning_rate,
            "z": z,
            "aux": aux,
        }
    ]
    for step in range(1, steps + 1):
        updates, new_state = opt.update(g, state, z)
        z_new = optax.apply_updates(z, updates)
        (f_new, aux_new), g_new = value_and_grad(z_new)
        ok = _finite(float(f_new), g_new)
        lr = float(state.hyperparams["learning_rate"])
        entry = {
            "step": step,
            "value": float(f_new),
            "accepted": ok,
            "learning_rate": lr,
            "z": z_new,
            "aux": aux_new,
        }
        history.append(entry)
        if ok:
            z, f, g, state = z_new, f_new, g_new, new_state
            if float(f) < best_f - min_improvement * abs(best_f):
                best_f, best_z, since_best = float(f), z, 0
            else:
                since_best += 1
        else:
            old = state.hyperparams["learning_rate"]
            state.hyperparams["learning_rate"] = jnp.asarray(lr * lr_decay, old.dtype)
            since_best += 1
        if callback is not None:
            callback(entry)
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
