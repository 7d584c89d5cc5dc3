"""The system protocol of :func:`jaxfc.sim.simulate`: what a closed loop provides.

A system is a continuous vector field with a sampled-data part. :func:`~jaxfc.sim.simulate`
cuts the flight into frames of :attr:`~AbstractSystem.sample_period`; at the start ``t0``
of each frame it takes the held measurement ``meas = measure(t0, y, noise_k)`` (the
frame's pre-drawn noise ``noise_k`` from :meth:`~AbstractSystem.sample_noise`), applies
the discrete update :meth:`~AbstractSystem.at_sample`, integrates
``dy/dt = vector_field(t, y, meas)`` across the frame, tracks the running maxima of
:meth:`~AbstractSystem.peak_signals` at every step, and checks
:meth:`~AbstractSystem.status` at the frame's end.

**What a system declares.** Its metrics (:class:`Metric`, class attribute
:attr:`~AbstractSystem.metrics`) and its status checks (:class:`StatusCheck`, class
attribute :attr:`~AbstractSystem.status_checks`):

* the ``"integral"`` metrics, in declared order, are the entries of the state's
  ``y["metrics"]`` vector, which the vector field integrates (``init`` sizes it with
  :func:`integral_metrics`);
* the ``"peak"`` metrics, in declared order, are the entries of :meth:`peak_signals`
  (non-negative magnitudes), whose maxima over every integration step ``simulate`` keeps;
* ``SimulationResult.metrics`` maps each declared name to its value (SI units), the
  integrals first, then the peaks;
* the status checks, in priority order (the first failing check names a failing state),
  are the codes :meth:`status` may return besides ``Status.OK``; :func:`first_failure`
  computes the code from them.

:class:`AbstractWrappedSystem` forwards everything to a wrapped system, for systems that
change a part of another (e.g. :class:`~jaxfc.tuning.SurrogateLoop`, which integrates
extra states).

Units: SI inside (rad, rad/s, s); degrees only in reports (:attr:`Metric.angle`).
"""

# No ``from __future__ import annotations`` here: equinox reads the ``AbstractVar`` and
# ``AbstractClassVar`` annotations below when the class is created and does not accept
# them as strings.

import abc
import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
from equinox import AbstractClassVar, AbstractVar
from jaxtyping import Array, Bool, Float, Int, PRNGKeyArray, PyTree

Scalar = Float[Array, ""]

METRIC_KINDS = ("integral", "peak")

# A deflection within this fraction of its limit counts as "on the limit".
LIMIT_TOLERANCE = 1e-3


class Status(enum.IntEnum):
    """Per-case outcome of a simulation; anything but ``OK`` is a flagged divergence.

    The codes are what stored results hold: they keep their numbers. What a code means
    for one system is that system's :class:`StatusCheck`; :attr:`reason` is the generic
    wording the reports print.
    """

    OK = 0
    NON_FINITE = 1
    ATTITUDE_ERROR_EXCEEDED = 2
    ANGLE_OF_ATTACK_EXCEEDED = 3

    @property
    def reason(self) -> str:
        return {
            0: "ok",
            1: "state became NaN or infinite",
            2: "attitude error exceeded its divergence limit",
            3: "angle of attack exceeded its divergence limit",
        }[int(self)]


@dataclass(frozen=True)
class Metric:
    """One metric a system declares.

    Attributes:
        name: the key in ``SimulationResult.metrics``.
        kind: ``"integral"`` (an entry of the state's ``"metrics"`` vector, integrated by
            the vector field) or ``"peak"`` (an entry of ``peak_signals``, maximised over
            every integration step).
        unit: SI unit of the value ``simulate`` returns (e.g. ``"rad s"``).
        report_unit: unit in reports and configs (e.g. ``"deg s"``).
        angle: the value is an angle (or its integral or rate), converted from rad to deg
            in reports; otherwise reported as it is.
        definition: one line, the math of the value (e.g. ``"integral of |u_c - theta|"``).
    """

    name: str
    kind: Literal["integral", "peak"]
    unit: str
    report_unit: str
    angle: bool
    definition: str

    def __post_init__(self):
        if self.kind not in METRIC_KINDS:
            raise ValueError(
                f"metric {self.name!r}: kind = {self.kind!r}; use one of {METRIC_KINDS}"
            )


@dataclass(frozen=True)
class StatusCheck:
    """One way a system's state can fail its frame-end check.

    Attributes:
        code: the :class:`Status` it returns.
        reason: what the check tests, for this system (one line).
    """

    code: Status
    reason: str


NON_FINITE = StatusCheck(Status.NON_FINITE, Status.NON_FINITE.reason)
"""The check every system makes first: a non-finite state is flagged, whatever else."""


def integral_metrics(metrics: Sequence[Metric]) -> tuple[Metric, ...]:
    """The ``"integral"`` metrics of a declaration, in declared order: the entries of the
    state's ``"metrics"`` vector."""
    return tuple(m for m in metrics if m.kind == "integral")


def peak_metrics(metrics: Sequence[Metric]) -> tuple[Metric, ...]:
    """The ``"peak"`` metrics of a declaration, in declared order: the entries of
    ``peak_signals``."""
    return tuple(m for m in metrics if m.kind == "peak")


def first_failure(
    y: PyTree[Array],
    checks: Sequence[StatusCheck],
    exceeded: Mapping[Status, Bool[Array, "*batch"]],
) -> Int[Array, "*batch"]:
    """The status code (int32) of state ``y`` under ``checks`` in priority order.

    The first check in ``checks`` that fails gives the code, ``Status.OK`` if none does.
    ``NON_FINITE`` fails when any leaf of ``y`` is NaN or infinite; every other check
    fails where ``exceeded[check.code]`` is true. ``exceeded`` must hold exactly the
    codes of the checks other than ``NON_FINITE``, which must come first (a non-finite
    state makes every limit comparison meaningless).
    """
    codes = [c.code for c in checks]
    if not codes or codes[0] != Status.NON_FINITE:
        raise ValueError(f"status checks {codes}: the first must be Status.NON_FINITE")
    if set(exceeded) != set(codes[1:]) or len(codes) != len(set(codes)):
        raise ValueError(
            f"status checks {codes}: limit tests given for {list(exceeded)}; need one for "
            "each check after NON_FINITE, each code once"
        )
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in jax.tree_util.tree_leaves(y)]))
    code = Status.OK
    for check in reversed(checks[1:]):
        code = jnp.where(exceeded[check.code], check.code, code)
    return jnp.where(finite, code, Status.NON_FINITE).astype(jnp.int32)


class AbstractSystem(eqx.Module):
    """A closed loop as :func:`~jaxfc.sim.simulate` flies it (module docstring).

    A concrete system implements every abstract method and declares :attr:`metrics` and
    :attr:`status_checks` as class attributes; the defaults of :meth:`at_sample`,
    :meth:`flight_constants`, :meth:`frame_constants` and :meth:`with_constants` suit a
    system without a discrete update or cached constants. Following equinox's
    abstract-or-final rule, a concrete system is not subclassed again: share code through
    an abstract base or a wrapper (:class:`AbstractWrappedSystem`).

    Everything is in SI units (rad, rad/s, s, m, Pa). ``y`` is the system's state, a PyTree
    of arrays; ``meas`` the measurement held over the current frame; ``t`` the flight time
    (s). Under :class:`~jaxfc.sim.BatchedSystem` every method is the one-case method
    mapped over the cases.

    Attributes:
        sample_period: the autopilot frame (s), static: a field or a property.
        metrics: the declared metrics (:class:`Metric`), a class attribute.
        status_checks: the declared status checks (:class:`StatusCheck`), in priority
            order, ``NON_FINITE`` first; a class attribute.
    """

    sample_period: AbstractVar[float]
    metrics: AbstractClassVar[tuple[Metric, ...]]
    status_checks: AbstractClassVar[tuple[StatusCheck, ...]]

    @abc.abstractmethod
    def init(self) -> PyTree[Array]:
        """The state ``y0`` at ``t = 0``, SI units.

        It holds ``"metrics"``, the zeros of the integral metrics
        ``(len(integral_metrics(metrics)),)``, when the system declares any.
        """

    @abc.abstractmethod
    def sample_noise(self, key: PRNGKeyArray, num_frames: int) -> PyTree[Array]:
        """The sensor noise of a whole flight, drawn at once before it.

        A PyTree whose leaves have a leading axis of ``num_frames``: frame ``k`` gets the
        slice ``k`` as the ``noise`` of :meth:`measure`. A system without noise returns
        e.g. ``jnp.zeros((num_frames, 0))``.

        Args:
            key: this case's PRNG key.
            num_frames: the flight's number of autopilot frames.
        """

    @abc.abstractmethod
    def measure(self, t: Scalar, y: PyTree[Array], noise: PyTree[Array]) -> PyTree[Array]:
        """The sampled measurement ``meas`` (SI, e.g. ``(theta_m, rate_m)`` in rad and
        rad/s), held over the frame that starts at ``t`` and passed to
        :meth:`at_sample`, :meth:`vector_field` and :meth:`record`.

        Args:
            t: the frame's start time (s).
            y: the state at ``t``.
            noise: this frame's slice of :meth:`sample_noise`.
        """

    def at_sample(self, t: Scalar, y: PyTree[Array], meas: PyTree[Array]) -> PyTree[Array]:
        """The discrete part of a frame (e.g. an estimator's measurement update), applied
        once at the frame's start ``t`` (s) after :meth:`measure`: the state the frame's
        integration starts from. By default ``y`` itself (no discrete update)."""
        return y

    @abc.abstractmethod
    def vector_field(self, t: Scalar, y: PyTree[Array], meas: PyTree[Array]) -> PyTree[Array]:
        """``dy/dt``: a PyTree of the structure of ``y``, in the state's units per second.

        Its ``"metrics"`` entry holds the integrands of the integral metrics in declared
        order (e.g. ``|u_c - theta|`` in rad for an IAE in rad s).

        Args:
            t: the time (s), inside the frame.
            y: the state at ``t``.
            meas: the frame's held measurement.
        """

    @abc.abstractmethod
    def peak_signals(self, t: Scalar, y: PyTree[Array]) -> Float[Array, " peaks"]:
        """The signals whose running maxima over every integration step are the peak
        metrics: ``(len(peak_metrics(metrics)),)`` non-negative magnitudes in SI units
        (e.g. ``|delta|`` in rad), in declared order, at time ``t`` (s) and state ``y``.
        Non-finite entries count as 0 (the status flags a diverging case)."""

    @abc.abstractmethod
    def status(self, t: Scalar, y: PyTree[Array]) -> Int[Array, ""]:
        """The :class:`Status` code (int32) of state ``y`` at a frame's end ``t`` (s):
        ``Status.OK``, or the code of the first of :attr:`status_checks` that fails
        (:func:`first_failure`). A failing case is frozen and flagged."""

    @abc.abstractmethod
    def record(self, t: Scalar, y: PyTree[Array], meas: PyTree[Array]) -> dict[str, Array]:
        """The signals of the per-frame time histories (name -> array, SI units) at a
        frame's start ``t`` (s), with its state ``y`` and held measurement ``meas``;
        :func:`~jaxfc.sim.simulate` adds ``"t"``."""

    def flight_constants(self) -> PyTree[Array] | None:
        """What stays the same all flight long and costs more than reading it (e.g. MRAC's
        Lyapunov matrix), computed once per flight and handed back through
        :meth:`with_constants`. ``None`` (the default): nothing to compute."""
        return None

    def frame_constants(self, t: Scalar) -> PyTree[Array] | None:
        """What varies slowly (e.g. a scheduled MRAC's ``P(t)``), computed at the start
        ``t`` (s) of every frame and held over it, through :meth:`with_constants`.
        ``None`` (the default): nothing to compute."""
        return None

    def with_constants(self, constants: PyTree[Array] | None) -> "AbstractSystem":
        """The system using ``constants`` (from :meth:`flight_constants` or
        :meth:`frame_constants`); by default, and for ``None``, the system itself."""
        return self


class AbstractWrappedSystem(AbstractSystem):
    """A system that is another, :attr:`system`, with some parts changed.

    Every method, the sample period and the declarations are forwarded to ``system``;
    a subclass overrides only what it changes (e.g. an extra state in :meth:`init` and
    :meth:`vector_field`), as diffrax's ``AbstractWrappedSolver`` does for solvers.
    :meth:`with_constants` rebuilds the wrapper around the wrapped system with its
    constants.

    Attributes:
        system: the wrapped system (a field or a property).
    """

    system: AbstractVar[AbstractSystem]

    @property
    def sample_period(self) -> float:
        return self.system.sample_period

    @property
    def metrics(self) -> tuple[Metric, ...]:
        return self.system.metrics

    @property
    def status_checks(self) -> tuple[StatusCheck, ...]:
        return self.system.status_checks

    def init(self) -> PyTree[Array]:
        return self.system.init()

    def sample_noise(self, key: PRNGKeyArray, num_frames: int) -> PyTree[Array]:
        return self.system.sample_noise(key, num_frames)

    def measure(self, t: Scalar, y: PyTree[Array], noise: PyTree[Array]) -> PyTree[Array]:
        return self.system.measure(t, y, noise)

    def at_sample(self, t: Scalar, y: PyTree[Array], meas: PyTree[Array]) -> PyTree[Array]:
        return self.system.at_sample(t, y, meas)

    def vector_field(self, t: Scalar, y: PyTree[Array], meas: PyTree[Array]) -> PyTree[Array]:
        return self.system.vector_field(t, y, meas)

    def peak_signals(self, t: Scalar, y: PyTree[Array]) -> Float[Array, " peaks"]:
        return self.system.peak_signals(t, y)

    def status(self, t: Scalar, y: PyTree[Array]) -> Int[Array, ""]:
        return self.system.status(t, y)

    def record(self, t: Scalar, y: PyTree[Array], meas: PyTree[Array]) -> dict[str, Array]:
        return self.system.record(t, y, meas)

    def flight_constants(self) -> PyTree[Array] | None:
        return self.system.flight_constants()

    def frame_constants(self, t: Scalar) -> PyTree[Array] | None:
        return self.system.frame_constants(t)

    def with_constants(self, constants: PyTree[Array] | None) -> "AbstractWrappedSystem":
        return eqx.tree_at(lambda s: s.system, self, self.system.with_constants(constants))
