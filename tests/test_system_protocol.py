"""The system protocol (jaxfc.sim): what a system must implement, that a simulation's
metrics are the ones the system declares (a first-order lag with known integrals), that a
wrapped system flies as the system it wraps, and that the loops' declarations are the
ones their consumers read (the pitch loop's tables, the landing loop's Table 4.2)."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.config import parse_landing_config
from jaxfc.loops import LANDING_METRICS, PITCH_METRICS, LandingLoop, PitchClosedLoop
from jaxfc.loops import _pitch_metrics as M
from jaxfc.sim import (
    NON_FINITE,
    AbstractSystem,
    AbstractWrappedSystem,
    BatchedSystem,
    Metric,
    SimulationResult,
    Status,
    StatusCheck,
    first_failure,
    integral_metrics,
    peak_metrics,
    simulate,
)
from jaxfc.studies import table_metrics
from jaxfc.tuning import SurrogateLoop

TAU = 0.5  # s, the lag's time constant
FRAME = 0.1  # s, its sample period
DT = 0.01  # s, the integration step (Heun)
T_FINAL = 2.0  # s
# Heun's local error on exp(-t/tau) is about (dt/tau)^3 / 6 per step: relative to the
# integrals, a few 1e-5 over the flight; float32 rounding over 200 steps is below that.
RTOL = 2e-4

LAG_METRICS = (
    Metric("lag_iae", "integral", "s", "s", False, "integral of |u - x|"),
    Metric("peak_output", "peak", "1", "1", False, "max |x|"),
)
LAG_CHECKS = (NON_FINITE, StatusCheck(Status.ATTITUDE_ERROR_EXCEEDED, "x exceeded limit"))


class _AbstractLagDynamics(AbstractSystem):
    """``x' = (u - x) / tau`` with a unit step ``u = 1`` at ``t = 0`` and ``x(0) = 0``:
    the error ``e = 1 - x = exp(-t / tau)``, so ``int_0^T |e| dt = tau (1 - exp(-T/tau))``
    and ``max |x| = 1 - exp(-T/tau)``; the case fails once ``x > limit``. The state also
    counts the samples (``at_sample``). No declarations yet."""

    def init(self):
        return {"x": jnp.zeros(()), "samples": jnp.zeros(()), "metrics": jnp.zeros(1)}

    def sample_noise(self, key, num_frames: int):
        return 1e-3 * jax.random.normal(key, (num_frames,))

    def measure(self, t, y, noise):
        return y["x"] + noise

    def at_sample(self, t, y, meas):
        return {**y, "samples": y["samples"] + 1.0}

    def _rate(self):
        return 1.0 / self.tau

    def vector_field(self, t, y, meas):
        e = 1.0 - y["x"]
        return {"x": e * self._rate(), "samples": jnp.zeros(()), "metrics": jnp.abs(e)[None]}

    def peak_signals(self, t, y):
        return jnp.abs(y["x"])[None]

    def status(self, t, y):
        return first_failure(
            y, self.status_checks, {Status.ATTITUDE_ERROR_EXCEEDED: y["x"] > self.limit}
        )

    def record(self, t, y, meas):
        return {"x": y["x"], "x_meas": meas}


class _AbstractLag(_AbstractLagDynamics):
    """The lag with its declarations."""

    metrics: ClassVar[tuple[Metric, ...]] = LAG_METRICS
    status_checks: ClassVar[tuple[StatusCheck, ...]] = LAG_CHECKS


class Lag(_AbstractLag):
    """The lag with none of the protocol's constants."""

    tau: jax.Array
    limit: jax.Array
    sample_period: float = eqx.field(static=True, default=FRAME)


class CachedLag(_AbstractLag):
    """The lag with ``1 / tau`` as a flight constant (and ``t`` as a frame constant)."""

    tau: jax.Array
    limit: jax.Array
    rate: jax.Array | None = None
    sample_period: float = eqx.field(static=True, default=FRAME)

    def flight_constants(self):
        return 1.0 / self.tau

    def frame_constants(self, t):
        return None

    def with_constants(self, constants):
        if constants is None:
            return self
        return eqx.tree_at(lambda s: s.rate, self, constants, is_leaf=lambda x: x is None)

    def _rate(self):
        return 1.0 / self.tau if self.rate is None else self.rate


class Wrapped(AbstractWrappedSystem):
    """A wrapper that changes nothing."""

    system: AbstractSystem


def _lag(cls=Lag, limit=10.0):
    return cls(jnp.asarray(TAU), jnp.asarray(limit))


@eqx.filter_jit
def _flight(system, key, t_final: float, save_history: bool):
    return simulate(system, key, t_final, DT, "heun", save_history)


def _fly(system, t_final=T_FINAL, key=None, save_history=True):
    key = jax.random.PRNGKey(0) if key is None else key
    return _flight(system, key, t_final, save_history)


def _same_bits(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    return all(
        np.asarray(x).tobytes() == np.asarray(y).tobytes() for x, y in zip(la, lb, strict=True)
    )


# --------------------------------------------------------------------------------------
# The protocol
# --------------------------------------------------------------------------------------


def test_a_system_missing_a_method_or_a_declaration_cannot_be_instantiated():
    class NoRecord(AbstractSystem):
        sample_period: float = 0.1
        metrics: ClassVar[tuple[Metric, ...]] = LAG_METRICS
        status_checks: ClassVar[tuple[StatusCheck, ...]] = LAG_CHECKS

        def init(self):
            return {}

        def sample_noise(self, key, num_frames):
            return jnp.zeros((num_frames, 0))

        def measure(self, t, y, noise):
            return noise

        def vector_field(self, t, y, meas):
            return y

        def peak_signals(self, t, y):
            return jnp.zeros(1)

        def status(self, t, y):
            return jnp.zeros((), jnp.int32)

    with pytest.raises(TypeError, match="record"):
        NoRecord()

    class NoMetrics(_AbstractLagDynamics):  # every method, but no metrics declared
        tau: jax.Array
        limit: jax.Array
        sample_period: float = FRAME
        status_checks: ClassVar[tuple[StatusCheck, ...]] = LAG_CHECKS

    with pytest.raises(TypeError, match="metrics"):
        NoMetrics(jnp.asarray(TAU), jnp.asarray(1.0))

    class NoPeriod(_AbstractLag):
        tau: jax.Array
        limit: jax.Array

    with pytest.raises(TypeError, match="sample_period"):
        NoPeriod(jnp.asarray(TAU), jnp.asarray(1.0))

    class Unwrapped(AbstractWrappedSystem):  # no wrapped system
        pass

    with pytest.raises(TypeError, match="system"):
        Unwrapped()


def test_simulate_refuses_what_is_not_an_abstract_system():
    class DuckTyped(eqx.Module):
        sample_period: float = FRAME

        def init(self):
            return {"x": jnp.zeros(())}

    with pytest.raises(TypeError, match="AbstractSystem"):
        simulate(DuckTyped(), jax.random.PRNGKey(0), T_FINAL, DT)


def test_a_declaration_that_does_not_match_the_state_is_refused():
    class TwoPeaks(_AbstractLag):
        tau: jax.Array
        limit: jax.Array
        sample_period: float = eqx.field(static=True, default=FRAME)

        def peak_signals(self, t, y):
            return jnp.stack([jnp.abs(y["x"]), jnp.abs(1.0 - y["x"])])

    with pytest.raises(ValueError, match="declares 1 peaks"):
        simulate(_lag(TwoPeaks), jax.random.PRNGKey(0), T_FINAL, DT)

    class NoIntegrals(_AbstractLag):
        tau: jax.Array
        limit: jax.Array
        sample_period: float = eqx.field(static=True, default=FRAME)

        def init(self):
            return {"x": jnp.zeros(()), "samples": jnp.zeros(())}

    with pytest.raises(ValueError, match="holds 0 integrals"):
        simulate(_lag(NoIntegrals), jax.random.PRNGKey(0), T_FINAL, DT)


def test_first_failure_takes_the_declared_checks_in_priority_order():
    y = {"a": jnp.ones(2)}
    att, aoa = Status.ATTITUDE_ERROR_EXCEEDED, Status.ANGLE_OF_ATTACK_EXCEEDED
    checks = (NON_FINITE, StatusCheck(att, "a"), StatusCheck(aoa, "b"))
    assert int(first_failure(y, checks, {att: False, aoa: False})) == Status.OK
    assert int(first_failure(y, checks, {att: True, aoa: True})) == att
    assert int(first_failure(y, checks, {att: False, aoa: True})) == aoa
    assert int(first_failure(y, checks[:1] + checks[:0:-1], {att: True, aoa: True})) == aoa
    bad = {"a": jnp.array([1.0, jnp.nan])}
    assert int(first_failure(bad, checks, {att: True, aoa: True})) == Status.NON_FINITE
    with pytest.raises(ValueError, match="first must be"):
        first_failure(y, checks[1:], {att: True, aoa: True})
    with pytest.raises(ValueError, match="limit tests"):
        first_failure(y, checks, {att: True})


# --------------------------------------------------------------------------------------
# Flying a toy system
# --------------------------------------------------------------------------------------


def test_a_simulation_returns_the_declared_metrics_with_their_analytic_values():
    r = _fly(_lag())
    assert list(r.metrics) == [m.name for m in LAG_METRICS]
    decay = np.exp(-T_FINAL / TAU)
    assert float(r.metrics["lag_iae"]) == pytest.approx(TAU * (1.0 - decay), rel=RTOL)
    assert float(r.metrics["peak_output"]) == pytest.approx(1.0 - decay, rel=RTOL)
    assert int(r.status) == Status.OK and np.isnan(float(r.fail_time))
    frames = round(T_FINAL / FRAME)
    assert float(r.final_state["samples"]) == frames  # at_sample ran once per frame
    np.testing.assert_allclose(r.history["t"], FRAME * np.arange(frames), atol=1e-6)
    np.testing.assert_allclose(r.history["x"], 1.0 - np.exp(-r.history["t"] / TAU), atol=1e-4)


def test_a_declared_status_check_flags_the_case_and_freezes_it():
    # x = 1 - exp(-t/tau) passes 0.5 at tau ln 2 = 0.347 s: flagged at the end of the frame
    # that crosses it (0.4 s), the state and peaks frozen at that frame's start (0.3 s).
    limit = 0.5
    r = _fly(_lag(limit=limit))
    crossing = TAU * np.log(1.0 / (1.0 - limit))
    fail = FRAME * np.ceil(crossing / FRAME)
    kept = fail - FRAME
    assert int(r.status) == Status.ATTITUDE_ERROR_EXCEEDED
    assert float(r.fail_time) == pytest.approx(fail, abs=1e-6)
    assert float(r.metrics["lag_iae"]) == pytest.approx(TAU * (1 - np.exp(-kept / TAU)), rel=RTOL)
    assert float(r.metrics["peak_output"]) == pytest.approx(1 - np.exp(-kept / TAU), rel=RTOL)


def test_flight_constants_are_handed_back_through_with_constants():
    plain, cached = _fly(_lag(Lag)), _fly(_lag(CachedLag))
    assert _same_bits(plain.metrics, cached.metrics)  # 1/tau once or at every step
    assert _lag(CachedLag).with_constants(jnp.asarray(2.0)).rate == 2.0
    assert _lag(Lag).flight_constants() is None and _lag(Lag).frame_constants(0.0) is None
    lag = _lag(Lag)
    assert lag.with_constants(jnp.asarray(2.0)) is lag  # the protocol's default


@pytest.mark.parametrize("cls", [Lag, CachedLag])
def test_a_wrapped_system_flies_as_the_system_it_wraps_bit_for_bit(cls):
    base = _lag(cls)
    wrapped = Wrapped(base)
    assert wrapped.metrics == base.metrics and wrapped.status_checks == base.status_checks
    assert wrapped.sample_period == base.sample_period
    a, b = _fly(base), _fly(wrapped)
    assert list(a.metrics) == list(b.metrics)
    for part in ("metrics", "status", "fail_time", "history", "final_state"):
        assert _same_bits(getattr(a, part), getattr(b, part)), part


def test_every_method_of_a_wrapped_system_is_the_wrapped_systems():
    base = _lag(CachedLag)
    wrapped = Wrapped(base)
    key, t = jax.random.PRNGKey(1), jnp.asarray(0.3)
    y = jax.tree_util.tree_map(lambda a: a + 0.25, base.init())
    noise = base.sample_noise(key, 4)
    meas = base.measure(t, y, noise[0])
    calls = {
        "init": (),
        "sample_noise": (key, 4),
        "measure": (t, y, noise[0]),
        "at_sample": (t, y, meas),
        "vector_field": (t, y, meas),
        "peak_signals": (t, y),
        "status": (t, y),
        "record": (t, y, meas),
        "flight_constants": (),
        "frame_constants": (t,),
    }
    protocol = {
        name
        for name in dir(AbstractSystem)
        if callable(getattr(AbstractSystem, name, None)) and not name.startswith("_")
    }
    assert protocol == set(calls) | {"with_constants"}, "a protocol method is untested here"
    for name, args in calls.items():
        got, want = getattr(wrapped, name)(*args), getattr(base, name)(*args)
        assert _same_bits(got, want), name
    rewrapped = wrapped.with_constants(jnp.asarray(3.0))
    assert isinstance(rewrapped, Wrapped) and float(rewrapped.system.rate) == 3.0


def test_a_batch_exposes_its_base_declarations_and_constants():
    loops = [_lag(), Lag(jnp.asarray(2 * TAU), jnp.asarray(10.0))]
    batch = BatchedSystem.stacked(loops)
    assert batch.metrics == LAG_METRICS and batch.status_checks == LAG_CHECKS
    assert batch.sample_period == FRAME
    assert batch.flight_constants() is None and batch.frame_constants(0.0) is None
    cached = BatchedSystem.stacked([_lag(CachedLag)] * 2)
    np.testing.assert_allclose(cached.flight_constants(), [1 / TAU, 1 / TAU], rtol=1e-6)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    r = _fly(batch, key=keys)
    assert list(r.metrics) == [m.name for m in LAG_METRICS]
    for i, lp in enumerate(loops):
        one = _fly(lp, key=keys[i])
        for name in r.metrics:
            np.testing.assert_allclose(r.metrics[name][i], one.metrics[name], rtol=1e-5)


# --------------------------------------------------------------------------------------
# The loops' declarations
# --------------------------------------------------------------------------------------


def test_the_package_metric_tables_are_the_pitch_loops_declaration():
    # The names, order and units stored results and configs use.
    assert M.INTEGRAL_METRICS == (
        "iae",
        "control_effort",
        "time_on_position_limit",
        "time_on_rate_limit",
    )
    assert M.PEAK_METRICS == (
        "peak_deflection",
        "peak_alpha",
        "peak_deflection_rate",
        "peak_attitude_error",
    )
    assert M.UNITS == {
        "iae": "deg s",
        "control_effort": "deg s",
        "time_on_position_limit": "s",
        "time_on_rate_limit": "s",
        "peak_deflection": "deg",
        "peak_alpha": "deg",
        "peak_deflection_rate": "deg/s",
        "peak_attitude_error": "deg",
    }
    assert M.ANGLE_METRICS == set(M.UNITS) - {"time_on_position_limit", "time_on_rate_limit"}
    assert PitchClosedLoop.metrics is PITCH_METRICS and SurrogateLoop.metrics is PITCH_METRICS
    assert [int(s) for s in Status] == [0, 1, 2, 3]
    assert M.to_report_units({"iae": np.radians(2.0), "time_on_rate_limit": 0.5}) == {
        "iae": pytest.approx(2.0),
        "time_on_rate_limit": 0.5,
    }


def test_every_declared_metric_is_well_formed():
    for declared in (PITCH_METRICS, LANDING_METRICS):
        names = [m.name for m in declared]
        assert len(set(names)) == len(names)
        assert len(integral_metrics(declared)) + len(peak_metrics(declared)) == len(declared)
        for m in declared:
            assert m.definition and m.unit and m.report_unit
            assert ("rad" in m.unit) == m.angle, m.name
            assert m.report_unit == (m.unit.replace("rad", "deg") if m.angle else m.unit)
    with pytest.raises(ValueError, match="kind"):
        Metric("x", "mean", "s", "s", False, "x")


@pytest.fixture(scope="module")
def landing_cfg(root):
    import tomllib

    return parse_landing_config(
        tomllib.loads((root / "configs" / "landing" / "approach.toml").read_text())
    )


def test_the_landing_declaration_maps_onto_its_table_values(landing_cfg):
    """Table 4.2's maximum alpha error, times on the limits and peak surface rate are the
    landing loop's declared metrics, converted as its declaration says."""
    values = {m.name: 0.01 * (i + 1) for i, m in enumerate(LANDING_METRICS)}
    frames = 5
    t = FRAME * np.arange(frames)
    history = {
        "t": t,
        **{k: np.zeros((1, frames)) for k in ("phi", "phi_command", "beta", "alpha")},
        "alpha_command": np.zeros((1, frames)),
        "surfaces": np.zeros((1, frames, 3)),
        "altitude": np.full((1, frames), 100.0),
        "airspeed": np.full((1, frames), 90.0),
    }
    result = SimulationResult(
        {k: np.array([v]) for k, v in values.items()},
        np.array([0], np.int32),
        np.array([np.nan]),
        history,
    )
    row = table_metrics(landing_cfg, result, 0)
    report = M.to_report_units(values, LANDING_METRICS)
    assert row["max_alpha_error_deg"] == pytest.approx(report["peak_alpha_error"])
    assert row["peak_surface_rate_deg_s"] == pytest.approx(report["peak_surface_rate"])
    assert row["time_on_position_limit_s"] == values["time_on_position_limit"]
    assert row["time_on_rate_limit_s"] == values["time_on_rate_limit"]
    units = {m.name: m.report_unit for m in LANDING_METRICS}
    assert units["peak_alpha_error"] == "deg" and units["peak_surface_rate"] == "deg/s"


def test_the_landing_loops_state_and_peaks_match_its_declaration(landing_cfg):
    from jaxfc.config import build_landing

    loop = build_landing(landing_cfg, "quadratic", gusts=False)
    assert isinstance(loop, LandingLoop) and loop.metrics is LANDING_METRICS

    def shapes():  # traced only: nothing of the 6-DoF loop is computed
        y0 = loop.init()
        meas = loop.measure(0.0, y0, jnp.zeros(0))
        return (
            y0["metrics"],
            loop.vector_field(0.0, y0, meas)["metrics"],
            loop.peak_signals(0.0, y0),
        )

    state, integrands, peaks = jax.eval_shape(shapes)
    n_int, n_peak = len(integral_metrics(LANDING_METRICS)), len(peak_metrics(LANDING_METRICS))
    assert state.shape == integrands.shape == (n_int,) and peaks.shape == (n_peak,)
    assert [c.code for c in loop.status_checks] == [
        Status.NON_FINITE,
        Status.ANGLE_OF_ATTACK_EXCEEDED,
        Status.ATTITUDE_ERROR_EXCEEDED,
    ]
