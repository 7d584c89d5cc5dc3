"""The tuning methods beyond plain descent: step acceptance at a cliff, L-BFGS with its
line search, multi-start, CMA-ES, the stability guard, and a population flown as one
batch through the compiled simulator."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfc.tuning import (
    Acceptance,
    cmaes,
    gradient_check,
    improvement_points,
    lbfgs,
    optimise,
    optimise_starts,
    select_on_held_out,
    thin_points,
)


def _toy(f):
    """``value_and_grad`` of a toy objective, with its value as the exact one."""

    @jax.jit
    def vg(z):
        v, g = jax.value_and_grad(f)(z)
        return (v, {"exact": v}), g

    return vg


CLIFF = 1.8  # the toy's stability edge


def _cliff(z):
    """A bowl with its minimum at x = 3 beyond a cliff at x = 1.8: past the edge the
    objective jumps to a flat 50 (a diverged case's penalty, no gradient)."""
    x = z["x"]
    return jnp.where(x < CLIFF, (x - 3.0) ** 2, 50.0)


def test_backtracking_rejects_the_step_over_a_cliff_that_plain_adam_takes():
    vg = _toy(_cliff)
    z0 = {"x": jnp.array(0.0)}
    _, plain = optimise(vg, z0, steps=12, optimizer="adam", learning_rate=0.5)
    # Plain Adam walks over the edge and stays on the plateau: its momentum carries it.
    over = [h for h in plain if h["accepted"] and float(h["z"]["x"]) >= CLIFF]
    assert over and over[0]["value"] == pytest.approx(50.0)

    accept = Acceptance(max_increase=0.1, shrink=0.5, max_tries=4)
    z, guarded = optimise(vg, z0, steps=12, optimizer="adam", learning_rate=0.5, accept=accept)
    accepted = [h for h in guarded if h["accepted"]]
    rejected = [h for h in guarded if not h["accepted"]]
    assert all(float(h["z"]["x"]) < CLIFF for h in accepted)
    # The crossing proposal was flown, refused, and retried shorter on the safe side.
    assert rejected and all(float(h["z"]["x"]) >= CLIFF for h in rejected)
    first = guarded.index(rejected[0])
    retry = guarded[first + 1]
    assert retry["step_scale"] == pytest.approx(0.5 * rejected[0]["step_scale"])
    # It ends at the edge, far better than plain Adam on the plateau.
    assert 1.5 < float(z["x"]) < CLIFF
    assert float(_cliff(z)) < 2.25 < plain[-1]["value"]


def test_backtracking_takes_a_smooth_descent_as_plain_adam_does_until_it_overshoots():
    vg = _toy(lambda z: jnp.sum((z["p"] - 1.0) ** 2))
    accept = Acceptance(max_increase=0.05)
    z0 = {"p": jnp.zeros(2)}
    z, history = optimise(vg, z0, 300, "adam", 0.05, accept=accept)
    _, plain = optimise(vg, z0, 300, "adam", 0.05)
    np.testing.assert_allclose(np.asarray(z["p"]), 1.0, atol=1e-3)
    # Adam walks from 0 to 1 in about 20 steps of 0.05, every one downhill: none is
    # refused, and they are plain Adam's steps.
    first_rejected = next(i for i, h in enumerate(history) if not h["accepted"])
    assert first_rejected > 15
    for a, b in zip(history[:first_rejected], plain[:first_rejected], strict=True):
        np.testing.assert_array_equal(np.asarray(a["z"]["p"]), np.asarray(b["z"]["p"]))
    # The first refusal is where plain Adam overshoots: its objective rose there.
    assert plain[first_rejected]["value"] > plain[first_rejected - 1]["value"]


def _rosenbrock(z):
    x = z["x"]
    return jnp.sum((1.0 - x[:-1]) ** 2 + 100.0 * (x[1:] - x[:-1] ** 2) ** 2)


def test_lbfgs_with_its_line_search_converges_on_rosenbrock_and_counts_every_evaluation():
    calls = []
    vg = _toy(_rosenbrock)

    def counted(z):
        calls.append(1)
        return vg(z)

    z0 = {"x": jnp.array([-1.2, 1.0, -0.5])}
    z, history = lbfgs(counted, z0, steps=80)
    np.testing.assert_allclose(np.asarray(z["x"]), 1.0, atol=1e-3)
    assert history[-1]["value"] < 1e-6
    # Every evaluation (line-search trials included) went through the given function.
    assert sum(h["evaluations"] for h in history) == len(calls)
    assert len(calls) < 200  # far fewer than a first-order method needs here


def test_lbfgs_minimises_a_quadratic_in_a_few_steps():
    a = jnp.array([[3.0, 0.5], [0.5, 1.0]])
    target = jnp.array([0.7, -0.4])
    vg = _toy(lambda z: 0.5 * (z["p"] - target) @ a @ (z["p"] - target))
    z, history = lbfgs(vg, {"p": jnp.zeros(2)}, steps=20, patience=3, min_improvement=1e-9)
    np.testing.assert_allclose(np.asarray(z["p"]), np.asarray(target), atol=1e-4)
    assert len(history) - 1 < 20


def test_lbfgs_tries_the_unit_step_first_so_it_crosses_badly_scaled_valleys():
    """Each line search starts from the unit quasi-Newton step. On a pseudo-Huber valley
    whose curvatures span three decades, started far out, the first steps must be cut;
    a line search that kept the last step length would keep them short (60 steps leave it
    above the minimum, 1111). Starting from the unit step L-BFGS reaches the minimum."""
    w = jnp.array([1.0, 10.0, 100.0, 1000.0])
    vg = _toy(lambda z: jnp.sum(w * jnp.sqrt(1.0 + z["x"] ** 2)))
    z, history = lbfgs(vg, {"x": jnp.full(4, 10.0)}, steps=40)
    assert history[-1]["value"] == pytest.approx(float(jnp.sum(w)), rel=1e-6)
    # (Within float32 resolution of 1111: the flattest coordinate moves the value by
    # x^2 / 2, under it inside |x| < 1e-2.)
    np.testing.assert_allclose(np.asarray(z["x"]), 0.0, atol=1e-2)


def test_lbfgs_refuses_a_failed_line_search_restarts_and_stops_at_a_cliff():
    """Descending (x - 3)^2 towards x = 3, with a cliff at x = 1 (beyond it the objective
    is 100, the gradient 0): the line search runs out of trials at the edge and returns
    its last trial, on the plateau. That step is refused (L-BFGS would otherwise go on
    from the plateau, where nothing moves it again), the run restarts at the edge, and
    it ends once a restarted step fails too, its accepted values never rising."""
    cliff = 1.0
    vg = _toy(lambda z: jnp.sum(jnp.where(z["x"] < cliff, (z["x"] - 3.0) ** 2, 100.0)))
    z, history = lbfgs(vg, {"x": jnp.array([-2.0])}, steps=60)
    refused = [h for h in history if not h["accepted"]]
    assert refused and all(h["value"] == 100.0 for h in refused)
    accepted = [h["value"] for h in history if h["accepted"]]
    assert all(np.diff(accepted) < 0)
    # Two refusals in a row end it, long before the 60 steps.
    assert not history[-1]["accepted"] and not history[-2]["accepted"]
    assert len(history) - 1 < 60
    assert 0.999 < float(z["x"][0]) < cliff
    assert history[-1]["value"] == 100.0 and min(accepted) == pytest.approx(4.0, abs=1e-3)


def test_lbfgs_runs_of_one_shape_share_a_program_and_each_minimises_its_own_objective():
    """The compiled L-BFGS step is cached per shape and calls the running objective: runs
    of one shape after each other each minimise their own objective."""
    for centre in (1.5, -2.0, 0.25):
        vg = _toy(lambda w, c=centre: jnp.sum((w["p"] - c) ** 2))
        z, _ = lbfgs(vg, {"p": jnp.zeros(3)}, steps=20, patience=3)
        np.testing.assert_allclose(np.asarray(z["p"]), [centre] * 3, atol=1e-4)


def test_lbfgs_calls_the_objective_the_caller_compiled_without_compiling_it_again():
    """L-BFGS calls the objective from a host callback, where JAX's default device is the
    callback's device, part of the key of jit's cache: called there as it is, a compiled
    objective that the caller has called before (a warm-up, a timing) is traced and
    compiled once more, which for a flight's gradient is minutes. Its one trace serves
    the caller's call and every line-search trial."""
    traces = []

    @jax.jit
    def vg(z):
        traces.append(1)  # runs only while tracing
        v, g = jax.value_and_grad(lambda w: jnp.sum((w["p"] - 0.5) ** 2))(z)
        return (v, {"exact": v}), g

    z0 = {"p": jnp.zeros(3)}
    vg(z0)  # the caller's own call
    z, history = lbfgs(vg, z0, steps=10, patience=3)
    assert sum(h["evaluations"] for h in history) > 2  # the callback called it
    assert len(traces) == 1
    np.testing.assert_allclose(np.asarray(z["p"]), 0.5, atol=1e-4)


def test_lbfgs_on_one_cpu_runs_its_step_op_by_op_and_takes_the_same_steps(monkeypatch):
    """With one CPU (XLA's CPU pool then has one thread, which a compiled step would hold
    while its callback runs the compiled objective) the step runs with jit off and calls
    the objective from this thread; it is the same optax L-BFGS: the same iterates, line
    searches and values."""
    import threading

    from jaxfc.tuning import _optimise

    threads = set()
    vg = _toy(_rosenbrock)

    def counted(z):
        threads.add(threading.get_ident())
        return vg(z)

    z0 = {"x": jnp.array([-1.2, 1.0, -0.5, 0.3])}
    monkeypatch.setattr(_optimise, "_one_cpu", lambda: False)  # (a toy objective is safe)
    compiled, compiled_history = lbfgs(vg, z0, steps=12)
    monkeypatch.setattr(_optimise, "_one_cpu", lambda: True)
    eager, eager_history = lbfgs(counted, z0, steps=12)
    assert threads == {threading.get_ident()}
    assert len(eager_history) == len(compiled_history)
    # Op by op and fused, float32 rounds differently: the iterates agree to its rounding
    # as 12 L-BFGS steps amplify it.
    np.testing.assert_allclose(np.asarray(eager["x"]), np.asarray(compiled["x"]), atol=1e-4)
    for e, c in zip(eager_history, compiled_history, strict=True):
        assert e["evaluations"] == c["evaluations"]
        np.testing.assert_allclose(e["value"], c["value"], rtol=1e-3, atol=1e-6)


def test_one_cpu_is_read_from_the_process_affinity(monkeypatch):
    from jaxfc.tuning import _optimise

    monkeypatch.setattr(_optimise.os, "sched_getaffinity", lambda pid: {3}, raising=False)
    assert _optimise._one_cpu()
    monkeypatch.setattr(_optimise.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert not _optimise._one_cpu()


def _double_well(z):
    """Two basins: x = -1 (value 0.5) and x = +2 (value 0)."""
    x = z["x"]
    return jnp.minimum((x + 1.0) ** 2 + 0.5, (x - 2.0) ** 2)


def _batched(f, poison=None):
    """A batched ``value_and_grad`` over a start axis; ``poison``: the start made to
    diverge (NaN) after its first evaluation."""
    vg = jax.jit(jax.vmap(jax.value_and_grad(f)))
    count = [0]

    def batch(zs):
        v, g = vg(zs)
        if poison is not None and count[0] > 0:
            v = v.at[poison].set(jnp.nan)
            g = jax.tree_util.tree_map(lambda x: x.at[poison].set(jnp.nan), g)
        count[0] += 1
        return (v, {"exact": v}), g

    return batch


def test_multi_start_returns_the_best_start():
    zs = {"x": jnp.array([-1.5, 0.2, 3.5])}  # two in the shallow basin, one in the deep
    z, best, histories = optimise_starts(_batched(_double_well), zs, 60, "adam", 0.1)
    assert best == 2
    assert float(z["x"]) == pytest.approx(2.0, abs=1e-2)
    assert len(histories) == 3 and all(h[0]["start"] == s for s, h in enumerate(histories))
    assert float(histories[0][-1]["z"]["x"]) == pytest.approx(-1.0, abs=0.05)


def test_a_diverging_start_does_not_poison_the_others():
    zs = {"x": jnp.array([-1.5, 0.2, 3.5])}
    _, best, clean = optimise_starts(_batched(_double_well), zs, 30, "adam", 0.1)
    _, best_p, poisoned = optimise_starts(_batched(_double_well, poison=2), zs, 30, "adam", 0.1)
    # Start 2 (the deep basin) diverges from its first step on: all its steps are
    # rejected, it never leaves its start, and it cannot be the best.
    assert not any(h["accepted"] for h in poisoned[2][1:])
    assert all(float(h["aux"]["exact"]) != float(h["aux"]["exact"]) for h in poisoned[2][1:])
    assert best == 2 and best_p != 2
    # The other starts took exactly the steps they take without it.
    for s in (0, 1):
        assert len(poisoned[s]) == len(clean[s])
        for a, b in zip(poisoned[s], clean[s], strict=True):
            assert a["value"] == b["value"] and a["accepted"] == b["accepted"]
            assert float(a["z"]["x"]) == float(b["z"]["x"])


def test_multi_start_with_backtracking_keeps_every_start_off_the_cliff():
    zs = {"x": jnp.array([0.0, -0.5])}
    accept = Acceptance(max_increase=0.1)
    z, _, histories = optimise_starts(_batched(_cliff), zs, 15, "adam", 0.5, accept=accept)
    for h in histories:
        assert all(float(e["z"]["x"]) < CLIFF for e in h if e["accepted"])
        assert any(not e["accepted"] for e in h)
    assert float(z["x"]) < CLIFF


def test_selection_takes_the_improvement_that_generalises_not_the_last_one():
    """A run that overfits: its training value keeps falling, the held-out objective falls
    until step 3 and then rises. Selection returns step 3; rejected and non-finite points
    are never candidates; the start is one."""
    train = [10.0, 8.0, 9.5, 6.0, 5.0, float("nan"), 4.0, 3.0]
    accepted = [True, True, True, True, False, True, True, True]
    held_out = {0: 11.0, 1: 9.0, 3: 6.5, 6: 8.0, 7: 40.0}
    history = [
        {"step": i, "value": v, "accepted": a, "z": {"x": jnp.asarray(float(i))}}
        for i, (v, a) in enumerate(zip(train, accepted, strict=True))
    ]
    assert improvement_points(train, accepted) == [0, 1, 3, 6, 7]
    scored = []

    def score(z):
        i = int(z["x"])
        scored.append(i)
        return {"exact": held_out[i], "diverged": float(i == 7)}

    chosen, rows = select_on_held_out(history, score, keep=12)
    assert chosen == 3 and scored == [0, 1, 3, 6, 7]
    assert [r["chosen"] for r in rows] == [False, False, True, False, False]
    assert rows[-1]["diverged"] == 1.0 and rows[2]["train"] == 6.0


def test_selection_thins_to_its_budget_keeping_the_last_and_prefers_the_earlier_of_equals():
    assert thin_points(list(range(100)), 5) == [0, 25, 50, 74, 99]
    assert thin_points([2, 4], 5) == [2, 4]
    with pytest.raises(ValueError, match="keep = 0"):
        thin_points([1], 0)
    # A fast fall then a long crawl (a line search): thinning by value keeps the fall.
    values = [10.0, 4.3, 3.6] + list(np.linspace(3.5, 3.23, 80))
    picked = thin_points(list(range(len(values))), 5, values)
    assert picked[0] == 0 and picked[-1] == len(values) - 1 and len(picked) <= 5
    assert 1 in picked  # 4.3, which index thinning would skip
    assert 1 not in thin_points(list(range(len(values))), 5)
    history = [{"step": i, "value": 10.0 - i, "accepted": True, "z": i} for i in range(6)]
    chosen, rows = select_on_held_out(history, lambda z: {"exact": 1.0, "diverged": 0.0}, 3)
    # the value level between 10 and 5 (in log) is 7.07: the point at 7
    assert [r["index"] for r in rows] == [0, 3, 5] and chosen == 0
    with pytest.raises(ValueError, match="no finite accepted point"):
        select_on_held_out([{"value": float("inf"), "accepted": True, "z": 0}], None)


def test_cmaes_finds_a_toy_optimum_within_its_budget_a_generation_per_batch():
    target = np.array([0.3, -1.2, 2.0])
    batches = []

    def population(zs):
        p = np.asarray(zs["p"])
        batches.append(p.shape[0])
        return np.sum((p - target) ** 2, axis=1) + 0.1 * np.sum(
            np.cos(3 * (p - target)) - 1, axis=1
        )

    z, trace = cmaes(population, {"p": jnp.zeros(3)}, evaluations=800, population=10, sigma=0.5)
    assert len(trace) <= 800 and set(batches) == {10}
    assert len(trace) == 10 * len(batches)
    np.testing.assert_allclose(np.asarray(z["p"]), target, atol=1e-3)
    assert min(trace) == pytest.approx(float(population({"p": jnp.asarray(z["p"])[None]})[0]))


def test_cmaes_treats_a_diverged_candidate_as_a_bad_one():
    def population(zs):
        p = np.asarray(zs["p"])
        v = np.sum((p - 1.0) ** 2, axis=1)
        return np.where(p[:, 0] > 1.5, np.nan, v)  # NaN beyond x0 = 1.5

    z, trace = cmaes(population, {"p": jnp.zeros(2)}, 400, 8, 0.5, seed=3)
    assert all(np.isfinite(trace))
    np.testing.assert_allclose(np.asarray(z["p"]), 1.0, atol=1e-2)


# -- The stability guard ------------------------------------------------------------


def test_stability_guard_gradient_equals_its_central_difference_float64():
    from jaxfc.config import build_closed_loop, load_config, load_vehicle_cached
    from jaxfc.tuning import ParameterSpace, StabilityGuard, stability_penalty

    with jax.enable_x64(True):
        load_vehicle_cached.cache_clear()
        loop = build_closed_loop(load_config(RUNS / "ch2_guidance.toml"))
        load_vehicle_cached.cache_clear()
        space = ParameterSpace.unbounded(("omega", "zeta", "integral_pole"))
        # Required decay 0.1 1/s: the least-damped pole (-0.017 1/s at 20 s) is past the
        # edge, where the barrier's gradient is what pushes the tuner back.
        guard = StabilityGuard((20.0, 50.0), min_decay_rate=0.1, width=0.1, weight=2.0)
        value = jax.jit(lambda z: stability_penalty(space.apply(loop, z), guard)[0])
        grad = jax.jit(jax.grad(lambda z: stability_penalty(space.apply(loop, z), guard)[0]))
        z = space.initial(loop)
        g = grad(z)
        assert float(value(z)) > 0
        # h = 1e-4: the eigenvalues carry rounding of about 1e-13, so smaller steps are
        # limited by it (the difference quotient's truncation error is ~1e-12 here).
        for name in ("omega", "zeta", "integral_pole"):
            h = 1e-4
            fd = float(value({**z, name: z[name] + h})) - float(value({**z, name: z[name] - h}))
            fd /= 2 * h
            assert g[name].dtype == jnp.float64
            assert abs(float(g[name])) > 0
            assert float(g[name]) == pytest.approx(fd, rel=1e-5, abs=1e-14)


def test_stability_guard_grows_towards_the_edge_and_is_negligible_well_inside():
    from jaxfc.tuning import StabilityGuard

    guard = StabilityGuard((0.0,), min_decay_rate=0.5, width=0.1)
    barrier = lambda sigma: float(  # noqa: E731
        guard.weight * jax.nn.softplus((sigma + guard.min_decay_rate) / guard.width) ** 2
    )
    inside, near, edge, beyond = barrier(-1.5), barrier(-0.6), barrier(-0.5), barrier(0.0)
    assert inside < 1e-8 < near < edge < beyond
    assert edge == pytest.approx(np.log(2.0) ** 2)


# -- Populations through the compiled simulator -------------------------------------

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
RUNS = ROOT / "configs" / "runs"
QUICK = ROOT / "configs" / "tuning" / "quick_rigid.toml"
SMALL = [
    "run.solver=euler",
    "tuning.t_final_s=2.0",
    "train.cases=2",
    "validation.cases=3",
    "objective.stability_guard.times_s=[1.0]",
    "objective.stability_guard.min_decay_rate_per_s=0.05",
]


@pytest.fixture(scope="module")
def small_problem():
    from jaxfc.tuning import build_problem, load_tuning

    cfg, base, study = load_tuning(QUICK, SMALL)
    problem, _ = build_problem(cfg, base, study)
    return problem


def test_a_population_batch_gives_each_candidate_its_result_bit_for_bit(small_problem):
    problem = small_problem
    z0 = problem.space.initial(problem.loop)
    # The start, two neighbours and one far out (bandwidth and Gamma near their bounds).
    zs = jax.tree_util.tree_map(lambda x: jnp.stack([x, x + 0.3, x - 0.2, x + 4.0]), z0)
    traces = problem.traces
    pop = problem.evaluate_population(zs)
    assert problem.traces == traces + 1  # one program for the whole population
    before = problem.case_evaluations
    again = problem.evaluate_population(zs)
    assert problem.traces == traces + 1  # and not compiled again
    assert problem.case_evaluations == before + 4 * problem.train.size
    np.testing.assert_array_equal(again["per_case"], pop["per_case"])
    for p in range(4):
        alone = problem.evaluate(jax.tree_util.tree_map(lambda x, p=p: x[p], zs))
        # What the cases fly: bit for bit.
        np.testing.assert_array_equal(pop["per_case"][p], alone["per_case"])
        assert pop["diverged"][p] == alone["diverged"]
        for term, value in alone["terms"].items():
            assert pop["terms"][term][p] == value, (p, term)
        # The frozen-time guard on the nominal loop (not flown): to float32 rounding.
        assert pop["margin_penalty"][p] == pytest.approx(alone["margin_penalty"], rel=2e-6)
        for key in ("exact", "smooth"):
            assert pop[key][p] == pytest.approx(alone[key], rel=2e-6, abs=0), (p, key)
    assert np.all(pop["margin_penalty"] > 0)  # the guard took part
    assert len(set(pop["per_case"][:, 0].tolist())) == 4  # and the candidates differ


# -- Bad configs of the new methods ---------------------------------------------------


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            ["optimizer.accept.max_increase=-0.1"],
            r"optimizer\.accept\.max_increase = -0\.1: Input should be greater than or equal to 0",
        ),
        (
            ["optimizer.accept.shrink=1.5"],
            r"optimizer\.accept\.shrink = 1\.5: Input should be less than 1",
        ),
        (
            ["optimizer.accept.max_tries=0"],
            r"optimizer\.accept\.max_tries = 0: Input should be greater than or equal to 1",
        ),
        (
            ["optimizer.starts=0"],
            r"optimizer\.starts = 0: Input should be greater than or equal to 1",
        ),
        (
            ["optimizer.name=lbfgs", "optimizer.accept.max_increase=0.1"],
            r"optimizer\.accept = \{.*'max_increase': 0\.1.*\}: with optimizer\.name = 'lbfgs' the line search accepts the steps",
        ),
        (
            ["optimizer.name=lbfgs", "optimizer.starts=3"],
            r"optimizer\.starts = 3: multi-start flies its starts in lockstep as one batch, which the per-start line searches of 'lbfgs' cannot share",
        ),
        (["baseline.method=cma"], r"baseline\.method = 'cma': Input should be 'cmaes'"),
        (
            ["baseline.method=cmaes", "baseline.population=1"],
            r"baseline\.population = 1: CMA-ES needs at least 2 candidates per generation",
        ),
        (
            ["baseline.method=cmaes", "baseline.population=8", "baseline.evaluations=5"],
            r"baseline\.evaluations = 5: fewer than one generation \(baseline\.population = 8\)",
        ),
        (
            ["baseline.method=cmaes", "baseline.sigma=0"],
            r"baseline\.sigma = 0: Input should be greater than 0",
        ),
        (
            ["baseline.population=8"],
            r"baseline\.population = 8: only for baseline\.method = 'cmaes' \(method is 'nelder_mead'\)",
        ),
        (
            ["baseline.method=random_search", "baseline.sigma=0.5"],
            r"baseline\.sigma = 0\.5: only for baseline\.method = 'cmaes'",
        ),
        (
            ["objective.surrogate=sigmoid"],
            r"objective\.surrogate = 'sigmoid': Input should be 'band' or 'crossing'",
        ),
        (
            ["objective.surrogate=crossing", "objective.smoothing_band=0.1"],
            r"objective\.smoothing_band = 0\.1: only for objective\.surrogate = 'band' "
            r"\(surrogate is 'crossing', which has no band\)",
        ),
        (
            ["objective.stability_guard.times_s=[]"],
            r"objective\.stability_guard\.times_s: give at least one time",
        ),
        (
            ["objective.stability_guard.times_s=[50.0]"],
            r"objective\.stability_guard\.times_s\[0\] = 50\.0: after the end of the flight \(run\.t_final_s = 12\.0\)",
        ),
        (
            ["objective.stability_guard.times_s=[1.0]", "objective.stability_guard.width_per_s=0"],
            r"objective\.stability_guard\.width_per_s = 0: Input should be greater than 0",
        ),
        (
            [
                "objective.stability_guard.times_s=[1.0]",
                "objective.stability_guard.min_decay_rate_per_s=-1",
            ],
            r"objective\.stability_guard\.min_decay_rate_per_s = -1: Input should be greater than or equal to 0",
        ),
    ],
)
def test_bad_method_configs_are_refused_naming_field_value_and_rule(overrides, message):
    from jaxfc.config import ConfigError
    from jaxfc.tuning import load_tuning

    with pytest.raises(ConfigError, match=message):
        load_tuning(QUICK, overrides)


def test_cmaes_on_a_single_tuned_number_is_refused(tmp_path):
    from jaxfc.config import ConfigError
    from jaxfc.tuning import load_tuning

    text = QUICK.read_text().replace("../runs/ch2_guidance.toml", str(RUNS / "ch2_guidance.toml"))
    start, end = text.index("[tunables.gamma]"), text.index("[objective]")
    path = tmp_path / "one.toml"
    path.write_text(text[:start] + text[end:])
    with pytest.raises(
        ConfigError,
        match=r"baseline\.method = 'cmaes': CMA-ES needs at least 2 tuned numbers; the tunables \['omega'\] have 1",
    ):
        load_tuning(path, ["baseline.method=cmaes"])
    load_tuning(path, ["baseline.method=nelder_mead"])  # the same file is fine otherwise


def test_the_new_methods_parse_from_a_tuning_file():
    from jaxfc.tuning import load_tuning

    cfg, _, _ = load_tuning(
        QUICK,
        [
            "optimizer.accept.max_increase=0.05",
            "optimizer.starts=4",
            "baseline.method=cmaes",
            "baseline.population=6",
            "baseline.sigma=0.4",
            "objective.stability_guard.times_s=[1.0,5.0]",
        ],
    )
    assert cfg.optimizer.accept.max_increase == 0.05 and cfg.optimizer.accept.shrink == 0.5
    assert cfg.optimizer.starts == 4
    assert (cfg.baseline.method, cfg.baseline.population, cfg.baseline.sigma) == ("cmaes", 6, 0.4)
    assert cfg.objective.stability_guard.times_s == [1.0, 5.0]
    cfg, _, _ = load_tuning(QUICK, ["optimizer.name=lbfgs"])
    assert cfg.optimizer.name == "lbfgs"


# -- jaxfc tune with the new methods ----------------------------------------------------


@pytest.fixture(scope="module")
def lbfgs_cmaes_folder(tmp_path_factory):
    from jaxfc.app import main

    out = tmp_path_factory.mktemp("tune_methods")
    args = [
        "tune",
        str(QUICK),
        *SMALL[:4],
        "optimizer.name=lbfgs",
        "optimizer.steps=2",
        "baseline.method=cmaes",
        "baseline.population=3",
        "baseline.evaluations=6",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(args) == 0
    return out / "quick_rigid"


def test_tune_with_lbfgs_and_cmaes_writes_the_usual_folder_and_counts_honestly(
    lbfgs_cmaes_folder,
):
    import csv
    import json

    folder = lbfgs_cmaes_folder
    for name in ("tuned.toml", "study.toml", "tuning.json", "history.csv", "baseline.csv"):
        assert (folder / name).is_file(), name
    for fig in ("trajectories.png", "baseline.png"):
        assert (folder / "figures" / fig).stat().st_size > 1000
    info = json.loads((folder / "tuning.json").read_text())
    g, b, n = info["gradient"], info["baseline"], info["train_cases"]
    # Gradient, forward and population programs: one compile each.
    assert info["compiles"] == 3
    # Every line-search trial is a counted case evaluation, and the trace says so.
    history = list(csv.DictReader((folder / "history.csv").open()))
    trials = sum(int(r["evaluations"]) for r in history)
    assert g["method"] == "lbfgs" and trials >= len(history)
    assert g["case_evaluations"] == n * trials == g["cases"][-1]
    # CMA-ES: two generations of three, each generation one batch.
    assert (b["method"], b["population"], b["evaluations"]) == ("cmaes", 3, 6)
    assert b["case_evaluations"] == 6 * n
    rows = list(csv.DictReader((folder / "baseline.csv").open()))
    assert [int(r["generation"]) for r in rows] == [1, 1, 1, 2, 2, 2]
    report = (folder / "report.md").read_text()
    assert "L-BFGS, zoom line search" in report and "population 3" in report
    # The gradient check ran at the start and at the tuned point, on the programs
    # compiled for the run (the compile count above).
    for where in ("start", "tuned"):
        check = info["gradient_check"][where]
        assert [d["name"] for d in check["directions"]] == [
            "steepest descent",
            "random 1",
            "random 2",
        ]
        assert check["directions"][0]["gradient"] == pytest.approx(-check["gradient_norm"])
        assert 0 <= check["worst_error"] < 0.1
    assert "Gradient check" in report and "| tuned | steepest descent |" in report


def test_the_comparison_problems_have_the_sizes_and_objectives_they_state():
    """experiments/tune_compare.py's problems: (a) 5 tunables, (b) 24 (omega_m, zeta_m at
    9 knots, 4 Gammas, projection bound, dead-zone width) on the mean over 32 training
    cases, (c) the same on the CVaR at alpha = 0.9 over 64 (a tail of 6.4 cases); and (b)
    starts at the constant chapter-3 dead-zone design: its flat schedule's loop has the
    constant design's vector field to the bit."""
    from jaxfc.config import build_closed_loop
    from jaxfc.studies import load_controllers, with_controller
    from jaxfc.tuning import build_problem, load_tuning

    sizes = {}
    for name in ("flexible_adaptive_pd", "flexible_schedule", "flexible_schedule_cvar"):
        cfg, base, study = load_tuning(ROOT / "configs" / "tuning" / f"{name}.toml")
        problem, validation = build_problem(cfg, base, study)
        sizes[name] = (
            problem.space.size(problem.loop),
            cfg.objective.aggregation,
            problem.objective.surrogate,
            problem.space.floor_load,
            problem.train.size,
        )
        if name == "flexible_schedule":
            assert validation.size == 256 and problem.train.size == 32
            assert problem.gradient_mode == "reverse"
            chapter3 = load_controllers(ROOT / "configs" / "controllers" / "chapter3.toml", True)
            constant = with_controller(base, chapter3["adaptive_dead_zone"][1])
            flat, const = problem.loop, build_closed_loop(constant)
            y = jax.tree_util.tree_map(lambda v: v + 0.01, const.init())
            meas = jnp.array([0.01, 0.02])
            for t in (3.0, 55.0):
                for a, b in zip(
                    jax.tree_util.tree_leaves(flat.vector_field(t, y, meas)),
                    jax.tree_util.tree_leaves(const.vector_field(t, y, meas)),
                    strict=True,
                ):
                    assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    assert sizes == {
        "flexible_adaptive_pd": (5, "mean", "band", None, 32),
        "flexible_schedule": (24, "mean", "crossing", 0.97, 32),
        "flexible_schedule_cvar": (24, "cvar", "crossing", 0.97, 64),
    }


def test_a_design_leaving_the_projections_inner_set_is_penalised_and_zero_inside():
    """Re-matching the initial gains to a tuned reference model can push them out of the
    ellipsoidal projection's inner set (a config jaxfc.config refuses): the objective's
    penalty is zero while their load stays under PROJECTION_LOAD and grows past it; with
    (b)'s floor on the bound the load stays at the floor's and the penalty at zero."""
    from jaxfc.tuning import PROJECTION_LOAD, build_problem, load_tuning, projection_load

    cfg, base, study = load_tuning(
        ROOT / "configs" / "tuning" / "flexible_schedule.toml", ["train.cases=2"]
    )
    problem, _ = build_problem(cfg, base, study)
    z0 = problem.space.initial(problem.loop)
    start = problem.space.apply(problem.loop, z0)
    g0 = np.linalg.norm(np.asarray(start.controller.initial_gains))
    eps = float(start.controller.law.law.epsilon)
    want = g0 * np.sqrt(1 + eps) / float(start.controller.law.law.theta_max[0])
    assert float(projection_load(start)) == pytest.approx(want, rel=1e-6)
    assert float(problem._margins(start, problem.crossings(z0))[0]) == 0.0
    # A faster reference model at lift-off re-matches larger gains: past the load limit.
    # (b) floors the bound at the gains' need (tunables.theta_max.floor_load); the same
    # tunables without the floor:
    floored = problem.space
    free = type(floored)(*(getattr(floored, f) for f in ("names", "bounds", "design_time")))
    values = free.to_values(z0)
    omega = np.asarray(values["omega"]).copy()
    omega[0] = 7.5
    z = free.from_values({**values, "omega": omega})
    tuned = free.apply(problem.loop, z)
    load = float(projection_load(tuned))
    assert load > 1.0  # jaxfc.config would refuse this design
    penalty = float(problem._margins(tuned, problem.crossings(z0))[0])
    assert penalty == pytest.approx(1.0e4 * (load - PROJECTION_LOAD) ** 2, rel=1e-5)
    # With the floor the bound follows the gains: the load stays at the floor's, no penalty.
    tuned = floored.apply(problem.loop, z)
    assert float(projection_load(tuned)) == pytest.approx(floored.floor_load, rel=1e-5)
    assert float(problem._margins(tuned, problem.crossings(z0))[0]) == 0.0


def test_the_comparison_keeps_no_result_of_an_evaluation_started_after_the_budget():
    """experiments/tune_compare.py: an L-BFGS line search in flight runs past the budget;
    its evaluations count, but a better value found by one that started after the budget
    is not the method's result."""
    import importlib.util
    import types

    spec = importlib.util.spec_from_file_location(
        "tune_compare", ROOT / "experiments" / "tune_compare.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    rec = module._Recorder(types.SimpleNamespace(case_evaluations=0), budget_s=10.0)
    rec.record([2.0], ["early"], stop=False, started=9.9)
    rec.record([1.0], ["late"], stop=False, started=10.0)
    assert rec.evaluations == 2
    assert [p["z"] for p in rec.points] == ["early"] and rec.best == 2.0


def test_gradient_check_measures_a_wrong_derivative_and_refuses_bad_settings():
    @jax.custom_jvp
    def cube(x):
        return x**3

    cube.defjvp(lambda p, t: (cube(p[0]), 1.5 * 3 * p[0] ** 2 * t[0]))  # 50 % too steep

    def f(z):
        return jnp.sum(cube(z["x"]))

    vg = _toy(f)
    z = {"x": jnp.array([1.0, -0.5, 2.0])}
    check = gradient_check(vg, jax.jit(f), z, directions=3)
    # Along steepest descent: g . d = -|g|, the difference -|g| / 1.5.
    assert check["directions"][0]["error"] == pytest.approx(1 / 3, rel=1e-2)
    assert check["worst_error"] == pytest.approx(1 / 3, rel=1e-2)
    right = gradient_check(_toy(lambda z: jnp.sum(z["x"] ** 3)), jax.jit(f), z, directions=3)
    assert right["worst_error"] < 1e-3
    # jaxfc tune warns about the wrong one, naming the surrogate band, and not the right one.
    from types import SimpleNamespace

    from jaxfc.tuning._run import _check_gradient

    cfg = SimpleNamespace(
        tuning=SimpleNamespace(name="toy"),
        objective=SimpleNamespace(smoothing_band=0.05, surrogate="band"),
    )
    wrong = SimpleNamespace(value_and_grad=vg, smooth_value=jax.jit(f))
    with pytest.warns(UserWarning, match=r"start the gradient disagrees .* by 33% .*band = 0\.05"):
        _check_gradient(cfg, wrong, z, "start")
    cfg.objective.surrogate = "crossing"
    with pytest.warns(UserWarning, match=r"by 33% .*rough on the check's scale"):
        _check_gradient(cfg, wrong, z, "start")
    cfg.objective.surrogate = "band"
    # The CLI prints it as a jaxfc warning (no source line), and other warnings as before.
    import io

    from jaxfc.app._cli import _cli_warnings
    from jaxfc.tuning._run import GradientCheckWarning

    seen = []
    shown = _cli_warnings(lambda *a: seen.append(a[0]))
    out = io.StringIO()
    shown(GradientCheckWarning("the gradient disagrees"), GradientCheckWarning, "f.py", 1, out)
    shown(UserWarning("other"), UserWarning, "f.py", 1, out)
    assert out.getvalue() == "jaxfc: warning: the gradient disagrees\n"
    assert [str(m) for m in seen] == ["other"]
    fine = SimpleNamespace(value_and_grad=_toy(lambda z: jnp.sum(z["x"] ** 3)), smooth_value=f)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _check_gradient(cfg, fine, z, "start")["worst_error"] < 1e-3
    with pytest.raises(ValueError, match=r"directions = -1 must be >= 0"):
        gradient_check(vg, f, z, directions=-1)
    with pytest.raises(ValueError, match=r"step = 0.0 must be > 0"):
        gradient_check(vg, f, z, step=0.0)
