"""The gradient modes of a flight (jaxfc.simulate, "Differentiating a flight"): on a small
sampled-data loop every mode gives the gradient of the flight differentiated as it is
flown (diffrax's own adjoint of each frame's solve), to float32 rounding, and its float64
central difference; on the chapter-2 adaptive loop the two modes that "auto" picks
(forward, and reverse with each frame rematerialised) agree; the stepped flight is the
simulated flight to float32 rounding; bad modes are refused before anything is traced.
(Forward mode on the tuning problem is checked against float64 central differences in
test_tuning.py.)"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.config import ConfigError, build_closed_loop, load_config
from jaxfc.sim import (
    GRADIENT_MODES,
    NON_FINITE,
    AbstractSystem,
    BatchedSystem,
    Metric,
    first_failure,
    nearest_divisor,
    simulate,
)
from jaxfc.tuning import (
    FORWARD_MAX_TUNABLES,
    Objective,
    ParameterSpace,
    TuningProblem,
    dispersed_cases,
    gradient_mode,
)

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
RUN = ROOT / "configs" / "runs" / "ch2_guidance.toml"
# 0.6 s = 60 frames of 10 ms: the command ramp has started, the gains adapt (Gamma hot).
OVERRIDES = ["run.t_final_s=0.6", "controller.gamma=[1e5,1e5,1e5,1e5]"]
NAMES = ("omega", "gamma")
OBJECTIVE = Objective({"iae": 1.0, "control_effort": 0.01, "time_on_rate_limit": 0.1})


def _problem(mode, block=None, cases=2):
    cfg = load_config(RUN, OVERRIDES)
    loop = build_closed_loop(cfg)
    space = ParameterSpace.unbounded(NAMES)
    return TuningProblem(
        loop,
        space,
        OBJECTIVE,
        dispersed_cases(None, 0, cases),
        cfg.run.t_final_s,
        cfg.run.dt_s,
        gradient=mode,
        block=block,
    )


# The two modes "auto" picks (FORWARD_MAX_TUNABLES), compared on the adaptive loop; every
# mode is compared on the small loop below, whose programs compile in seconds.
COMPARED = ("forward", "reverse")


class _SampledLag(AbstractSystem):
    """``x' = -a x + k (r(t) - x_held)``, ``r = sin t``, ``x(0) = 1``, the held ``x`` sampled
    every 10 ms: a sampled-data loop with an integral metric (IAE) and a peak (``|x|``)."""

    metrics = (
        Metric("iae", "integral", "s", "s", False, "integral of |r - x|"),
        Metric("peak_x", "peak", "-", "-", False, "max |x|"),
    )
    status_checks = (NON_FINITE,)
    gain: jax.Array
    pole: jax.Array
    sample_period: float = eqx.field(static=True, default=0.01)

    def init(self):
        return {"x": jnp.ones_like(self.gain), "metrics": jnp.zeros(1, self.gain.dtype)}

    def sample_noise(self, key, num_frames):
        return jnp.zeros((num_frames, 0))

    def measure(self, t, y, noise):
        return y["x"]

    def vector_field(self, t, y, meas):
        error = jnp.sin(t) - y["x"]
        dx = -self.pole * y["x"] + self.gain * (jnp.sin(t) - meas)
        return {"x": dx, "metrics": jnp.abs(error)[None]}

    def peak_signals(self, t, y):
        return jnp.abs(y["x"])[None]

    def status(self, t, y):
        return first_failure(y, self.status_checks, {})

    def record(self, t, y, meas):
        return {"x": y["x"]}


def _lag_objective(gradient, dtype=jnp.float32):
    """``(gain, pole) -> IAE + peak`` of two cases over 0.5 s (50 frames of 5 steps)."""

    def value(params):
        cases = [_SampledLag(params[0] * s, params[1]) for s in (1.0, 1.5)]
        r = simulate(
            BatchedSystem.stacked(cases),
            jax.random.split(jax.random.key(0), 2),
            0.5,
            0.002,
            gradient=gradient,
        )
        return jnp.sum(r.metrics["iae"] + r.metrics["peak_x"])

    return value, jnp.array([2.0, 0.5], dtype)


def test_every_mode_gives_the_gradient_of_the_flight_as_flown():
    value, params = _lag_objective(None)
    flown = jax.jit(jax.grad(value))(params)
    assert np.all(np.abs(flown) > 1e-3), "a zero gradient would prove nothing"
    for mode in GRADIENT_MODES:
        v, _ = _lag_objective(mode)
        diff = jax.jacfwd if mode == "forward" else jax.grad
        grad = jax.jit(diff(v))(params)
        np.testing.assert_allclose(grad, flown, rtol=1e-4, err_msg=mode)


def test_the_reverse_mode_gradient_is_the_float64_central_difference():
    with jax.enable_x64(True):
        value, params = _lag_objective("reverse", jnp.float64)
        grad = np.asarray(jax.jit(jax.grad(value))(params))
        f = jax.jit(value)
        h = 1e-6
        central = [
            (float(f(params.at[i].add(h))) - float(f(params.at[i].add(-h)))) / (2 * h)
            for i in range(params.shape[0])
        ]
    np.testing.assert_allclose(grad, central, rtol=1e-6)


@pytest.fixture(scope="module")
def gradients():
    """``mode -> (value, gradient)`` on the same two cases."""
    out = {}
    for mode in COMPARED:
        problem = _problem(mode)
        z = problem.space.initial(problem.loop)
        (value, _), grad = problem.value_and_grad(z)
        out[mode] = (float(value), jax.tree_util.tree_map(np.asarray, grad))
    return out


def test_forward_and_reverse_mode_give_the_same_gradient(gradients):
    value, grad = gradients["forward"]
    ref_value, ref = gradients["reverse"]
    assert value == pytest.approx(ref_value, rel=1e-6)
    for name in NAMES:
        scale = np.max(np.abs(ref[name]))
        assert scale > 0, f"{name}: gradient is zero, the comparison would prove nothing"
        np.testing.assert_allclose(grad[name], ref[name], rtol=2e-4, atol=2e-4 * scale)


def test_stepped_flight_is_the_simulated_flight_to_float32_rounding():
    cfg = load_config(RUN, OVERRIDES)
    loop = build_closed_loop(cfg)
    batch = BatchedSystem.stacked([loop, loop])
    keys = jax.random.split(jax.random.key(3), 2)

    def fly(gradient):
        return jax.jit(
            lambda s, k: simulate(s, k, cfg.run.t_final_s, cfg.run.dt_s, gradient=gradient)
        )(batch, keys)

    exact = fly(None)
    # The reverse modes step a frame in a scan (they differ only in what the reverse pass
    # keeps), forward mode in a while_loop: one of each.
    for mode in ("forward", "reverse"):
        stepped = fly(mode)
        for name, value in exact.metrics.items():
            np.testing.assert_allclose(stepped.metrics[name], value, rtol=1e-5, atol=1e-9)
        np.testing.assert_array_equal(stepped.status, exact.status)


def test_auto_mode_counts_scalar_tunables():
    assert gradient_mode(1) == "forward"
    assert gradient_mode(FORWARD_MAX_TUNABLES) == "forward"
    assert gradient_mode(FORWARD_MAX_TUNABLES + 1) == "reverse"
    problem = _problem("auto")
    assert problem.space.size(problem.loop) == 5  # omega and four Gammas
    assert problem.gradient_mode == "forward"


def test_block_is_the_divisor_nearest_the_square_root():
    assert nearest_divisor(10_000) == 100
    assert nearest_divisor(60) in (6, 10)
    assert nearest_divisor(7) == 1


def test_bad_modes_are_refused_before_tracing():
    with pytest.raises(ValueError, match="gradient = 'sideways' unknown"):
        _problem("sideways")
    problem = _problem("reverse_block", block=7)  # 60 frames
    z = problem.space.initial(problem.loop)
    with pytest.raises(ValueError, match="block = 7 frames must divide the 60 frames"):
        problem.value_and_grad(z)
    cfg = load_config(RUN, OVERRIDES)
    with pytest.raises(ValueError, match="gradient = 'x' unknown"):
        simulate(
            BatchedSystem.stacked([build_closed_loop(cfg)] * 2),
            jnp.stack([jax.random.key(0)] * 2),
            0.6,
            cfg.run.dt_s,
            gradient="x",
        )


@pytest.mark.parametrize(
    "override, message",
    [
        ("optimizer.gradient='sideways'", r"optimizer\.gradient"),
        ("optimizer.block_frames=0", r"optimizer\.block_frames"),
        ("optimizer.block_frames=7", r"optimizer\.block_frames = 7: must divide the flight's"),
    ],
)
def test_bad_gradient_settings_in_a_tuning_config_are_refused(override, message):
    from jaxfc.tuning import build_problem, load_tuning

    path = ROOT / "configs" / "tuning" / "quick_rigid.toml"
    with pytest.raises(ConfigError, match=message):
        cfg, base, study = load_tuning(path, [override])
        build_problem(cfg, base, study)
