"""The gradient modes of a flight (jaxfc.simulate, "Differentiating a flight"): forward
and block-rematerialised reverse mode give the same gradient, the stepped flight is the
simulated flight to float32 rounding, and bad modes are refused before anything is
traced. (Forward mode, which "auto" picks for the few tunables there, is checked against
float64 central differences in test_tuning.py.)"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.build import build_closed_loop
from jaxfc.config import ConfigError, load_config
from jaxfc.simulate import BatchedSystem, nearest_divisor, simulate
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


# Each reverse-mode program is a long compile: the suite compares forward mode with
# block-rematerialised reverse mode (the two that "auto" picks); "reverse" and
# "reverse_store" differ from "reverse_block" only in where jax.checkpoint stands and are
# compared by benchmarks/bench_gradient.py.
COMPARED = ("forward", "reverse_block")


@pytest.fixture(scope="module")
def gradients():
    """``mode -> (value, gradient)`` on the same two cases (block of 6 frames)."""
    out = {}
    for mode in COMPARED:
        problem = _problem(mode, block=6)
        z = problem.space.initial(problem.loop)
        (value, _), grad = problem.value_and_grad(z)
        out[mode] = (float(value), jax.tree_util.tree_map(np.asarray, grad))
    return out


def test_forward_and_reverse_mode_give_the_same_gradient(gradients):
    value, grad = gradients["forward"]
    ref_value, ref = gradients["reverse_block"]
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
    for mode in ("forward",):  # every mode flies the same stepped frames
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
    from jaxfc.tune_config import load_tuning
    from jaxfc.tuning.run import build_problem

    path = ROOT / "configs" / "tuning" / "quick_rigid.toml"
    with pytest.raises(ConfigError, match=message):
        cfg, base, study = load_tuning(path, [override])
        build_problem(cfg, base, study)
