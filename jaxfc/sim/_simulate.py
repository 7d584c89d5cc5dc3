"""Fixed-step simulation of a closed loop with a sampled-data autopilot, with diffrax.

The closed loop is an :class:`~jaxfc.sim.AbstractSystem`. The autopilot samples its
sensors every ``sample_period``; the time axis is cut into frames of that length. Each
frame: take the held measurement (state + that frame's noise), then integrate the
continuous vector field across the frame with a fixed-step diffrax solver (``dt``
divides the frame), tracking running maxima at every step. A ``lax.scan`` runs the
frames.

Divergence is a result, not an error: after each frame the state is checked (finite,
attitude error and angle of attack within their limits: the system's status checks);
the first failure records its :class:`~jaxfc.sim.Status` and time and freezes the
state, so one bad case never stops or poisons a batch. The metrics returned are the ones
the system declares (:attr:`~jaxfc.sim.AbstractSystem.metrics`).

Why a fixed step: saturations, a sampled measurement and held noise make the vector
field non-smooth, so adaptive step control buys little, and a shared time grid is what
lets a batch of cases run as one vectorised solve.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, PRNGKeyArray

from ._linalg import ordered_sum
from ._system import AbstractSystem, Metric, StatusCheck, integral_metrics, peak_metrics

GRADIENT_MODES = ("reverse", "reverse_block", "reverse_store", "forward")


class FixedStepRK(diffrax.AbstractSolver):
    """An explicit Runge-Kutta method for fixed steps, as a diffrax solver with its stages
    unrolled: ``y1 = y0 + h sum_i b_i k_i``, each stage's combination written out term by
    term over the state PyTree.

    Numerically the method of its tableau (``FixedStepRK.of(diffrax.Heun)`` is Heun's
    method, to rounding). diffrax's generic Runge-Kutta step, made for adaptive steps and
    implicit stages as well, keeps the stages in a buffer, writes each stage into it and
    combines them by tensor products with the tableau, which costs a batch of cases more
    per step than writing the combinations out (docs/benchmarks.md gives the figure).
    No error estimate (use it with ``ConstantStepSize``) and no first-same-as-last reuse:
    meant for tableaux without it (Heun, midpoint, Ralston).
    """

    c: tuple[float, ...] = eqx.field(static=True)
    a: tuple[tuple[float, ...], ...] = eqx.field(static=True)
    b: tuple[float, ...] = eqx.field(static=True)
    term_structure: ClassVar = diffrax.ODETerm
    interpolation_cls: ClassVar = diffrax.LocalLinearInterpolation

    @classmethod
    def of(cls, method) -> FixedStepRK:
        """The fixed-step version of a diffrax explicit Runge-Kutta method (its tableau)."""
        t = method.tableau
        diagonal = getattr(t, "a_diagonal", None)
        if diagonal is not None and any(float(x) != 0.0 for x in diagonal):
            raise ValueError(f"FixedStepRK: {method.__name__} is implicit; need an explicit method")
        return cls(
            tuple(float(x) for x in t.c),
            tuple(tuple(float(x) for x in row) for row in t.a_lower),
            tuple(float(x) for x in t.b_sol),
        )

    def order(self, terms):
        return None

    def init(self, terms, t0, t1, y0, args):
        return None

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        h = t1 - t0
        ks = [terms.vf(t0, y0, args)]
        for c, row in zip(self.c, self.a, strict=True):
            ks.append(terms.vf(t0 + c * h, _combine(y0, h, row, ks), args))
        y1 = _combine(y0, h, self.b, ks)
        return y1, None, {"y0": y0, "y1": y1}, None, diffrax.RESULTS.successful


def _combine(y0, h, weights, ks):
    """``y0 + h sum_i w_i k_i`` leaf by leaf, zero weights left out."""

    def leaf(y, *k):
        terms = [w * ki for w, ki in zip(weights, k, strict=True) if w != 0.0]
        return y + h * ordered_sum(terms) if terms else y

    return jax.tree_util.tree_map(leaf, y0, *ks)


SOLVERS = {  # name -> a diffrax solver
    "euler": diffrax.Euler,
    "heun": lambda: FixedStepRK.of(diffrax.Heun),
    "midpoint": lambda: FixedStepRK.of(diffrax.Midpoint),
    "ralston": lambda: FixedStepRK.of(diffrax.Ralston),
    "bosh3": diffrax.Bosh3,  # first-same-as-last: diffrax's step reuses the last stage
    "tsit5": diffrax.Tsit5,
}


class SimulationResult(eqx.Module):
    """What one (or, under vmap, each) simulated case returns.

    Attributes:
        metrics: name -> value in SI units, for each metric the system declares
            (:attr:`~jaxfc.sim.AbstractSystem.metrics`): the integrals, then the peaks.
        status: int32 :class:`~jaxfc.sim.Status` code.
        fail_time: time (s) of the first failure, ``nan`` if none.
        history: name -> per-frame samples (``"t"`` included), or ``None``.
        final_state: the system's state at ``t_final`` (frozen at a failure), for parts
            that accumulate their own integrals (e.g. the tuning surrogates); case-first
            for a batch.
        saved_states: with ``simulate(..., save_at=times)``, a tuple of the system's
            states at those times, one per time (each frozen at a failure before it),
            case-first for a batch; ``None`` otherwise.
    """

    metrics: dict[str, Array]
    status: Array
    fail_time: Array
    history: dict[str, Array] | None
    final_state: Any = None
    saved_states: Any = None

    def first(self, n: int) -> SimulationResult:
        """The first ``n`` cases of a batch's result (``history["t"]`` is shared)."""
        head = lambda tree: jax.tree_util.tree_map(lambda a: a[:n], tree)  # noqa: E731
        hist = self.history
        if hist is not None:
            hist = {k: v if k == "t" else v[:n] for k, v in hist.items()}
        return SimulationResult(
            head(self.metrics),
            self.status[:n],
            self.fail_time[:n],
            hist,
            head(self.final_state),
            head(self.saved_states),
        )


def frame_counts(t_final: float, dt: float, sample_period: float) -> tuple[int, int]:
    """``(num_frames, steps_per_frame)``; raises ``ValueError`` if they are not whole."""
    steps = sample_period / dt
    frames = t_final / sample_period
    if abs(steps - round(steps)) > 1e-9 * steps or round(steps) < 1:
        raise ValueError(
            f"dt = {dt} s must divide the autopilot sample period {sample_period} s "
            f"into a whole number of steps (got {steps:.6g})"
        )
    if abs(frames - round(frames)) > 1e-9 * max(frames, 1) or round(frames) < 1:
        raise ValueError(
            f"t_final = {t_final} s must be a whole number of autopilot frames of "
            f"{sample_period} s (got {frames:.6g})"
        )
    return int(round(frames)), int(round(steps))


def simulate(
    system: AbstractSystem,
    key: PRNGKeyArray,
    t_final: float,
    dt: float,
    solver: str = "heun",
    save_history: bool = False,
    gradient: str | None = None,
    block: int | None = None,
    save_at: tuple[float, ...] = (),
) -> SimulationResult:
    """Simulate one case of ``system`` (e.g. a :class:`~jaxfc.loops.PitchClosedLoop`).

    Args:
        system: an :class:`~jaxfc.sim.AbstractSystem` (or a :class:`BatchedSystem`
            of them); the result's metrics are the ones it declares.
        key: PRNG key for this case's sensor noise.
        t_final: horizon (s), a whole number of frames.
        dt: integration step (s), dividing the sample period.
        solver: a key of :data:`SOLVERS`.
        save_history: also return per-frame time histories.
        gradient: how the flight is to be differentiated, one of :data:`GRADIENT_MODES`,
            or ``None`` for a flight that is not differentiated (see below).
        block: frames per rematerialised block for ``gradient = "reverse_block"``
            (default: the divisor of the frame count nearest its square root).
        save_at: flight times (s) at which to keep the whole state, each the end of a
            frame (a whole number of frames, ``0 < t <= t_final``), increasing; returned
            as :attr:`SimulationResult.saved_states` (e.g. an adaptive autopilot's gains
            at those times, for frozen-time margins). The kept states ride in the
            scan's carry, one ``where`` per time and frame; with ``save_at = ()`` (the
            default) the flight is exactly the one without the option.

    **Differentiating a flight.** With ``gradient = None`` each frame is one
    ``diffrax.diffeqsolve``; that is the flight every simulation, study and stored result
    flies. Differentiated through, diffrax's checkpointed adjoint of each frame's solve
    (5 steps of 2 ms in a 10 ms frame) keeps about log2 of its steps and recomputes the
    rest, and the frame's own rematerialisation recomputes it again: each frame's forward
    is flown several times over in the reverse pass. With a ``gradient`` mode each frame
    is instead a loop over the same diffrax solver's ``step`` (same method, same step
    times; the values agree with the diffeqsolve flight to float32 rounding, not bit for
    bit): a ``lax.scan``, which JAX differentiates like any scan, with the frames kept as:

    * ``"reverse"``: each frame rematerialised in the reverse pass (``jax.checkpoint``):
      the scan stores one carry per frame and recomputes one frame's forward at a time;
    * ``"reverse_block"``: blocks of ``block`` frames rematerialised: one carry per block
      is stored, and one block's residuals at a time (memory ~ sqrt of the frame count);
    * ``"reverse_store"``: every step's residuals stored (no recomputation; memory grows
      with cases x frames x the loop's intermediates);
    * ``"forward"``: nothing rematerialised, and the frame's steps a ``lax.while_loop``
      (faster code than the scan, and not reverse-differentiable): for ``jax.jvp`` /
      ``jax.jacfwd`` only, whose tangents are carried along the flight and store nothing.

    Jit it with ``t_final``, ``dt``, ``solver``, ``save_history``, ``gradient``,
    ``block`` and ``save_at`` static.
    """
    if not isinstance(system, AbstractSystem):
        raise TypeError(
            f"simulate: {type(system).__name__} is not a jaxfc.sim.AbstractSystem; a "
            "system implements that protocol and declares its metrics and status checks"
        )
    if gradient is not None and gradient not in GRADIENT_MODES:
        raise ValueError(
            f"gradient = {gradient!r} unknown; use None or one of {', '.join(GRADIENT_MODES)}"
        )
    num_frames, steps = frame_counts(t_final, dt, system.sample_period)
    frame = system.sample_period
    save_frames = _save_frame_indices(save_at, t_final, frame)
    batch = system.batch_shape if isinstance(system, BatchedSystem) else ()
    if batch == (1,):
        # XLA compiles a batch of one as scalar code: fly two copies, so that it is vector
        # code like any batch. (XLA may still see that the copies are copies; a case is bit
        # for bit the same alone and in a chunk when the batch is padded at run time, as
        # jaxfc.studies.ChunkRunner does.)
        twice = dataclasses.replace(
            system,
            params=jax.tree_util.tree_map(lambda a: jnp.concatenate([a, a]), system.params),
            size=2,
        )
        r = simulate(
            twice,
            jnp.concatenate([key, key]),
            t_final,
            dt,
            solver,
            save_history,
            gradient,
            block,
            save_at,
        )
        return r.first(1)
    if batch:
        system = system.case_last()  # inside the solve a batch is laid out case-last
    # What stays the same all flight long (e.g. MRAC's P), computed once (None: nothing).
    system = system.with_constants(system.flight_constants())
    noise = system.sample_noise(key, num_frames)
    frames = jnp.arange(num_frames, dtype=jnp.result_type(float))
    y0 = system.init()
    integrals, peak_decl = _declared(system, y0, batch)
    # Each frame is solved over its own time, 0 to frame (static), from the frame's start
    # time ``args[0]``: with traced end points diffrax checks their order at run time, by
    # a host callback, which is a call XLA's CPU backend cannot compile into the loop.
    ode_solver = SOLVERS[solver]()

    def peak_fn(t, y, args):
        return system.peak_signals(args[0] + t, y)

    # The running maxima over the steps ride in the solver's state: one running maximum
    # per signal, where saving every step's signals (``SubSaveAt(steps=True)``) keeps a
    # buffer of them to reduce afterwards.
    ode_solver = RunningPeaks(ode_solver, peak_fn)
    saveat = diffrax.SaveAt(t1=True, solver_state=True)

    def one_frame(carry, inputs):
        if save_frames:
            (y, peaks, status, fail_time), saved = carry
        else:
            y, peaks, status, fail_time = carry
        k, frame_noise = inputs
        t0 = k * frame
        # What varies slowly (e.g. a scheduled MRAC's P(t)): solved once per frame.
        frozen = system.with_constants(system.frame_constants(t0))
        meas = frozen.measure(t0, y, frame_noise)
        y = frozen.at_sample(t0, y, meas)
        term = diffrax.ODETerm(lambda t, y, args: frozen.vector_field(args[0] + t, y, args[1]))
        if gradient is None:
            sol = diffrax.diffeqsolve(
                term,
                ode_solver,
                0.0,
                frame,
                dt,
                y,
                args=(t0, meas),
                saveat=saveat,
                stepsize_controller=diffrax.ConstantStepSize(),
                max_steps=steps + 1,
                throw=False,
            )
            y_end = jax.tree_util.tree_map(lambda a: a[-1], sol.ys)
            step_peaks = sol.solver_state[1]
        else:
            y_end, step_peaks = _stepped_frame(
                term, ode_solver, y, (t0, meas), frame, dt, steps, gradient == "forward"
            )
        new_status = frozen.status(t0 + frame, y_end)
        ok = status == 0
        failing = ok & (new_status != 0)
        keep = ok & ~failing
        # Case-last layout: the (batch-shaped) mask broadcasts against every leaf.
        y_next = jax.tree_util.tree_map(lambda new, old: jnp.where(keep, new, old), y_end, y)
        peaks = jnp.where(keep, jnp.maximum(peaks, step_peaks), peaks)
        status = jnp.where(failing, new_status, status)
        fail_time = jnp.where(failing, t0 + frame, fail_time)
        out = None
        if save_history:
            out = frozen.record(t0, y, meas)
            out["t"] = t0 * jnp.ones(())
        carry = (y_next, peaks, status, fail_time)
        if save_frames:
            # The state at the end of frame k_i is the state at save_at[i].
            saved = tuple(
                jax.tree_util.tree_map(lambda new, old, i=i: jnp.where(k == i, new, old), y_next, s)
                for i, s in zip(save_frames, saved, strict=True)
            )
            carry = (carry, saved)
        return carry, out

    if gradient == "reverse":
        one_frame = jax.checkpoint(one_frame)
    carry0 = (
        y0,
        jnp.zeros((len(peak_decl), *batch)),
        jnp.zeros(batch, jnp.int32),
        jnp.full(batch, jnp.nan),
    )
    if save_frames:
        carry0 = (carry0, tuple(y0 for _ in save_frames))
    if gradient == "reverse_block":
        carry, history = _blocked_scan(
            one_frame, carry0, (frames, noise), block or nearest_divisor(num_frames)
        )
    else:
        carry, history = jax.lax.scan(one_frame, carry0, (frames, noise))
    saved = None
    if save_frames:
        carry, saved = carry
    y_final, peaks, status, fail_time = carry
    metrics = {m.name: y_final["metrics"][i] for i, m in enumerate(integrals)}
    metrics.update({m.name: peaks[i] for i, m in enumerate(peak_decl)})
    if batch:
        # Back to case-first: (frames, ..., case) -> (case, frames, ...); "t" is per frame.
        if history is not None:
            history = {k: v if k == "t" else jnp.moveaxis(v, -1, 0) for k, v in history.items()}
        y_final = jax.tree_util.tree_map(lambda a: jnp.moveaxis(a, -1, 0), y_final)
        saved = jax.tree_util.tree_map(lambda a: jnp.moveaxis(a, -1, 0), saved)
    return SimulationResult(metrics, status, fail_time, history, y_final, saved)


def _save_frame_indices(save_at, t_final: float, frame: float) -> tuple[int, ...]:
    """The frame indices ``k`` whose ends ``(k + 1) frame`` are the times ``save_at`` (s)
    of :func:`simulate`; raises ``ValueError`` unless each is finite, a whole number of
    frames, inside ``0 < t <= t_final``, and they increase."""
    out = []
    for i, t in enumerate(save_at):
        t = float(t)
        n = t / frame if math.isfinite(t) else math.nan
        if not (math.isfinite(t) and 0.0 < t <= t_final * (1 + 1e-12)):
            raise ValueError(f"save_at[{i}] = {t} s: must be finite, in 0 < t <= {t_final} s")
        if abs(n - round(n)) > 1e-9 * max(n, 1.0):
            raise ValueError(
                f"save_at[{i}] = {t} s: must be a whole number of autopilot frames of {frame} s"
            )
        if out and round(n) - 1 <= out[-1]:
            raise ValueError(f"save_at[{i}] = {t} s: the times must increase")
        out.append(int(round(n)) - 1)
    return tuple(out)


def _declared(system: AbstractSystem, y0, batch: tuple[int, ...]):
    """``(integral metrics, peak metrics)`` of the system's declaration, checked against
    its state and peak signals (shapes only: nothing is computed)."""
    declared = system.metrics
    names = [m.name for m in declared]
    if len(set(names)) != len(names):
        raise ValueError(f"{type(system).__name__}: metric names declared twice: {names}")
    integrals, peaks = integral_metrics(declared), peak_metrics(declared)
    n_int = y0["metrics"].shape[0] if isinstance(y0, dict) and "metrics" in y0 else 0
    if n_int != len(integrals):
        raise ValueError(
            f"{type(system).__name__}: its state's metrics vector holds {n_int} integrals, "
            f"the system declares {len(integrals)} ({[m.name for m in integrals]})"
        )
    signals = jax.eval_shape(system.peak_signals, jnp.zeros(()), y0).shape
    if signals != (len(peaks), *batch):
        raise ValueError(
            f"{type(system).__name__}: peak_signals has shape {signals}, the system "
            f"declares {len(peaks)} peaks ({[m.name for m in peaks]})"
        )
    return integrals, peaks


def _stepped_frame(
    term, solver, y, args, frame: float, dt: float, steps: int, forward: bool = False
):
    """One frame as a loop over ``solver.step`` (a :class:`RunningPeaks`), at the step
    times a constant-step ``diffeqsolve`` from 0 to ``frame`` takes: ``i dt``, the last
    step ending exactly at ``frame``. Returns ``(y at frame, the frame's peaks)``.

    The loop is a ``lax.scan``, which reverse mode differentiates; for ``forward`` (a
    flight differentiated by ``jax.jvp`` only) a ``lax.while_loop`` over the same steps,
    which XLA compiles into faster code here: the five-tangent gradient of
    ``benchmarks/bench_gradient.py`` takes about 5 % less time (docs/benchmarks.md)."""

    def advance(i, y, state):
        t = i.astype(jnp.result_type(float))
        t1 = jnp.where(i == steps - 1, frame, (t + 1) * dt)
        y, _, _, state, _ = solver.step(term, t * dt, t1, y, args, state, False)
        return y, state

    state = solver.init(term, 0.0, dt, y, args)
    if forward:

        def body(carry):
            i, y, state = carry
            return (i + 1, *advance(i, y, state))

        start = (jnp.zeros((), jnp.int32), y, state)
        _, y, state = jax.lax.while_loop(lambda c: c[0] < steps, body, start)
    else:

        def one_step(carry, i):
            return advance(i, *carry), None

        (y, state), _ = jax.lax.scan(one_step, (y, state), jnp.arange(steps, dtype=jnp.int32))
    return y, state[1]


def nearest_divisor(n: int) -> int:
    """The divisor of ``n`` nearest ``sqrt(n)`` (the block length of ``reverse_block``)."""
    root = n**0.5
    return min((d for d in range(1, n + 1) if n % d == 0), key=lambda d: (abs(d - root), d))


def _blocked_scan(body, carry, xs, block: int):
    """``lax.scan(body, carry, xs)`` as a scan over blocks of ``block`` steps, each block
    rematerialised in the reverse pass (one stored carry per block)."""
    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    if n % block:
        raise ValueError(f"block = {block} frames must divide the {n} frames of the flight")

    @jax.checkpoint
    def one_block(c, block_xs):
        return jax.lax.scan(body, c, block_xs)

    split = jax.tree_util.tree_map(lambda a: a.reshape(n // block, block, *a.shape[1:]), xs)
    carry, out = jax.lax.scan(one_block, carry, split)
    out = jax.tree_util.tree_map(lambda a: a.reshape(n, *a.shape[2:]), out)
    return carry, out


class RunningPeaks(diffrax.AbstractWrappedSolver):
    """A diffrax solver that steps as ``solver`` does and also carries, in its state, the
    running elementwise maxima of ``fn(t1, y1, args)`` over the ends of its steps.

    Non-finite values of ``fn`` count as 0 (a diverging case is flagged by its status,
    and its maxima stay those of the flight before); the maxima start at 0, so ``fn``
    should be non-negative (magnitudes). Read them from ``sol.solver_state[1]`` with
    ``SaveAt(solver_state=True)``. Meant for fixed steps: every step is accepted.
    """

    solver: diffrax.AbstractSolver
    fn: Callable = eqx.field(static=True)

    @property
    def term_structure(self):
        return self.solver.term_structure

    @property
    def interpolation_cls(self):  # pyright: ignore
        return self.solver.interpolation_cls

    def order(self, terms):
        return self.solver.order(terms)

    def strong_order(self, terms):
        return self.solver.strong_order(terms)

    def init(self, terms, t0, t1, y0, args):
        shape = jax.eval_shape(self.fn, t1, y0, args)
        return self.solver.init(terms, t0, t1, y0, args), jnp.zeros(shape.shape, shape.dtype)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        state, peaks = solver_state
        y1, y_error, dense_info, state, result = self.solver.step(
            terms, t0, t1, y0, args, state, made_jump
        )
        value = self.fn(t1, y1, args)
        peaks = jnp.maximum(peaks, jnp.where(jnp.isfinite(value), value, 0.0))
        return y1, y_error, dense_info, (state, peaks), result

    def func(self, terms, t0, y0, args):
        return self.solver.func(terms, t0, y0, args)


class BatchedSystem(AbstractSystem):
    """A batch of cases presented to :func:`simulate` as ONE system.

    Case ``i`` is ``apply(base, params_i)``: ``base`` is one closed loop (unbatched),
    ``params`` a PyTree whose leaves carry a leading case axis, and ``apply`` builds a
    case from them (e.g. :meth:`~jaxfc.studies.DispersionSpec.apply`). Every method is
    the per-case method under ``jax.vmap`` over ``params`` only, so what does not depend
    on the dispersed numbers (the vehicle's tables at the shared time ``t``) is computed
    once per batch, not once per case.

    Since all cases share the fixed-step time grid, the batch runs as one scan with one
    ``diffeqsolve`` per frame over the batched state, the per-case vector field vmapped
    *inside* it, rather than ``vmap`` around the whole solve (which batches the solver's
    bookkeeping too). The ``key`` given to :func:`simulate` is then an array of per-case
    keys.

    States, measurements, noise and outputs carry the case on ``case_axis``: first by
    default, last in :meth:`case_last`, the layout :func:`simulate` integrates in. Case-last,
    each state component of all cases is one contiguous row that the per-case code reads
    and writes as a whole vector; case-first, every component is a strided column and XLA
    adds copies and gathers (``benchmarks/bench_vector_field.py`` measures both).
    Parameters and keys are always case-first.

    It is an :class:`~jaxfc.sim.AbstractSystem` whose declarations (metrics, status
    checks, sample period) are those of ``base``, but not an
    :class:`~jaxfc.sim.AbstractWrappedSystem`: none of its methods forwards to the
    base, each maps it over the cases. A forwarding default inherited for a method added
    to the protocol later would hand the batch's state to one case's method; as an
    ``AbstractSystem`` it cannot be instantiated until that method is written for a batch.
    """

    base: AbstractSystem
    params: Any
    apply: Callable = eqx.field(static=True)
    size: int = eqx.field(static=True)
    case_axis: int = eqx.field(static=True, default=0)
    constants: Any = None

    @classmethod
    def stacked(cls, loops: list) -> BatchedSystem:
        """A batch of fully built closed loops of the same structure."""
        arrays = [eqx.filter(lp, eqx.is_array) for lp in loops]
        static = eqx.filter(loops[0], eqx.is_array, inverse=True)
        params = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *arrays)
        return cls(static, params, eqx.combine, len(loops))

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return (self.size,)

    def case_last(self) -> BatchedSystem:
        """The same batch with states, measurements, noise and outputs case-last."""
        return dataclasses.replace(self, case_axis=-1)

    @property
    def sample_period(self) -> float:
        return self.base.sample_period

    @property
    def metrics(self) -> tuple[Metric, ...]:
        return self.base.metrics

    @property
    def status_checks(self) -> tuple[StatusCheck, ...]:
        return self.base.status_checks

    def _case(self, p, constants):
        case = self.apply(self.base, p)
        return case if constants is None else case.with_constants(constants)

    def _map(self, fn, *batched):
        # Parameters (and keys) are always case-first; states and outputs on case_axis.
        ax = self.case_axis
        return jax.vmap(
            lambda p, c, *a: fn(self._case(p, c), *a),
            in_axes=(0, 0) + (ax,) * len(batched),
            out_axes=ax,
        )(self.params, self.constants, *batched)

    def flight_constants(self):
        """Each case's per-flight constants, case-first (``None`` if a case has none)."""
        return jax.vmap(lambda p: self.apply(self.base, p).flight_constants())(self.params)

    def frame_constants(self, t):
        """Each case's per-frame constants at ``t``, case-first (``None`` if none)."""
        return jax.vmap(lambda p, c: self._case(p, c).frame_constants(t))(
            self.params, self.constants
        )

    def with_constants(self, constants) -> BatchedSystem:
        """The batch with each case's constants (flight or frame) replaced."""
        if constants is None:
            return self
        return dataclasses.replace(self, constants=constants)

    def init(self):
        return self._map(lambda c: c.init())

    def sample_noise(self, keys, num_frames: int):
        """Per-case noise, frames first (for the scan): ``(frames, case, ...)`` or, case-last,
        ``(frames, ..., case)``."""
        noise = jax.vmap(
            lambda p, k: self.apply(self.base, p).sample_noise(k, num_frames),
            out_axes=self.case_axis,
        )(self.params, keys)
        return noise if self.case_axis == -1 else jnp.moveaxis(noise, 0, 1)

    def measure(self, t, y, noise):
        return self._map(lambda c, y, n: c.measure(t, y, n), y, noise)

    def vector_field(self, t, y, meas):
        return self._map(lambda c, y, m: c.vector_field(t, y, m), y, meas)

    def at_sample(self, t, y, meas):
        return self._map(lambda c, y, m: c.at_sample(t, y, m), y, meas)

    def peak_signals(self, t, y):
        return self._map(lambda c, y: c.peak_signals(t, y), y)

    def status(self, t, y):
        return self._map(lambda c, y: c.status(t, y), y)

    def record(self, t, y, meas):
        return self._map(lambda c, y, m: c.record(t, y, m), y, meas)
