"""Gradient tuning against CMA-ES, Nelder-Mead and random search, each given the same
wall-time budget on the same problem, machine and compiled simulator.

    python experiments/tune_compare.py [--problems a,b,c] [--budget-s 120]
        [--methods gradient,cmaes,nelder_mead,random_search] [--out DIR] [--t-final S]
        [--train-cases N] [--validation-cases N] [--selection-cases N] [--set KEY=VALUE]

Problems (all on the default study's flexible vehicle, command, shears and gust, over its
dispersions; configs/tuning/):

* ``a``: ``flexible_adaptive_pd.toml``, the 5-tunable adaptive PD (omega_m, zeta_m, Gamma
  per gain), validated here on 256 cases;
* ``b``: ``flexible_schedule.toml``, the chapter-3 dead-zone autopilot with 24 tunables
  (omega_m(t), zeta_m(t) at 9 knots, Gamma per gain, projection bound, dead-zone width);
* ``c``: ``flexible_schedule_cvar.toml``, problem (b) with the CVaR at alpha = 0.9, trained
  on 64 cases (a tail of 6.4).

Methods, all on the problem's smooth training objective from the same start:

* ``gradient``: L-BFGS with its zoom line search on ``a``, ``b-lbfgs`` and ``c-lbfgs``;
  Adam (learning rate 0.1) with backtracking step acceptance (a step that raises the
  objective by more than 10 % is retried at half length) on ``b`` and ``c``; no early
  stop; the gradient mode ``jaxfc tune`` picks for the problem's size (forward mode for
  5 tunables, reverse mode with each frame rematerialised for 24);
* ``cmaes``: pycma, pycma's default population ``4 + floor(3 ln N)``, sigma 0.3 in the
  unconstrained parameters, each generation flown as one batch (candidates x cases);
* ``nelder_mead``: SciPy's simplex, initial step 0.3;
* ``random_search``: Gaussian steps of 0.3 around the start.

How it is timed. Every program (gradient, single and population objective, validation) is
compiled before any method starts, and its compile time recorded; each method's clock
then runs from its first evaluation until the budget is spent (the evaluation in flight
finishes; an L-BFGS line search in flight goes on to the end of its step, but what the
evaluations it starts after the budget find is not recorded). The load average before
and after each method and the CPU cores the process used during it (its CPU time over
its wall time) are recorded. Each time a method improves its best training objective,
the time, the case evaluations so far and the candidate are recorded.

How a method's point is chosen. Afterwards those candidates (at most 12 per method,
half spread over the training values they reach and half over the run, the first and
the last always kept: ``jaxfc.tuning.thin_points``) are scored exactly (no smoothing) on the
selection cases (``--selection-cases``, 64, drawn with the tuning file's
``selection.seed``, 300) and on the validation cases. A method's choice at time t is its
candidate up to t with the least selection objective, as ``jaxfc tune`` chooses with a
``[selection]`` section; its "validation objective" at t is that of its choice, so no
method selects on validation cases. The scoring is outside the budgets and the same for
every method. "Best validation objective on the way" is what choosing on the validation
cases themselves would keep (for information only).

Writes ``experiments/results/tune_compare/<problem>/``: ``table.md`` / ``table.csv`` (per
method: best validation objective, wall time and case evaluations to reach it, diverged
validation cases, evaluations in the budget, compile time of its programs),
``trace.csv`` (every validated point), ``validation_vs_time.png``,
``validation_vs_cases.png``, ``tuned_<method>.toml`` (each method's best, a run config
that ``jaxfc run`` flies unchanged) with ``study_<method>.toml`` (its validation study for
``jaxfc mc``), and ``compare.json`` with everything, including the load averages; prints
the tables.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tomli_w
from jax.flatten_util import ravel_pytree

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

from jaxfc.studies import write_table  # noqa: E402
from jaxfc.tuning import (  # noqa: E402
    Acceptance,
    build_problem,
    cmaes,
    lbfgs,
    load_tuning,
    nelder_mead,
    optimise,
    random_search,
    selection_cases,
    thin_points,
    tuned_config,
    tuning_kind_of,
    validation_study,
)

PROBLEMS = {
    "a": "flexible_adaptive_pd.toml",
    "b": "flexible_schedule.toml",
    "c": "flexible_schedule_cvar.toml",
    "b-lbfgs": "flexible_schedule.toml",  # (b) with L-BFGS as the gradient method
    "c-lbfgs": "flexible_schedule_cvar.toml",  # (c) with L-BFGS as the gradient method
}
# Adam's step size on the problems it runs (in the unconstrained parameters): with step
# acceptance a long first step is safe, and the budget allows tens of steps. L-BFGS's
# line search chooses its own step lengths.
LEARNING_RATE = {"b": 0.1, "c": 0.1}
# The gradient method's optimiser per problem: L-BFGS's line search takes the long steps
# that the 5-tunable problem needs from the start (Adam's steps are bounded by its rate).
OPTIMIZER = {"a": "lbfgs", "b": "adam", "c": "adam", "b-lbfgs": "lbfgs", "c-lbfgs": "lbfgs"}


METHODS = ("gradient", "cmaes", "nelder_mead", "random_search")
STEP = 0.3  # initial step / sigma of the derivative-free methods, unconstrained units
ACCEPT = Acceptance(max_increase=0.1, shrink=0.5, max_tries=4)
MAX_VALIDATED = 12
COLUMNS = {
    "method": "Method",
    "train_objective": "Best training objective",
    "chosen_train": "Chosen point's training objective",
    "chosen_selection": "Its selection objective",
    "final_validation": "Its validation objective",
    "final_diverged": "Its diverged validation cases",
    "time_to_final_s": "Wall time to it (s)",
    "cases_to_final": "Case evaluations to it",
    "best_validation": "Best validation objective on the way",
    "best_diverged": "Its diverged cases",
    "evaluations": "Objective evaluations in budget",
    "compile_s": "Compile (s)",
    "load_average": "Load (1 min, before/after)",
    "cpu_cores_used": "CPU cores used",
}


class _Spent(Exception):
    """The method's wall-time budget is spent."""


class _Recorder:
    """Wraps a method's objective: records each new best training value with its time,
    case evaluations and candidate, and stops the method once the budget is spent."""

    def __init__(self, problem, budget_s: float):
        self.problem, self.budget_s = problem, budget_s
        self.points: list[dict] = []
        self.best = np.inf
        self.evaluations = 0
        self.t0 = time.perf_counter()
        self.cases0 = problem.case_evaluations

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def record(self, values, candidates, stop: bool = True, started: float = 0.0) -> None:
        """Counts the evaluations and records each new best; an evaluation that started
        (``started``, s on this clock) after the budget was spent counts, but its result
        is not the method's (an L-BFGS step's line search goes on past the budget)."""
        t, cases = self.elapsed(), self.problem.case_evaluations - self.cases0
        late = started >= self.budget_s
        for v, z in zip(values, candidates, strict=True):
            self.evaluations += 1
            v = float(v)
            if np.isfinite(v) and v < self.best and not late:
                self.best = v
                self.points.append({"t": t, "cases": cases, "train": v, "z": z})
        if stop:
            self.check()

    def check(self, *_) -> None:
        """Stop the method (raise :class:`_Spent`) once its budget is spent."""
        if self.elapsed() >= self.budget_s:
            raise _Spent

    def single(self, fn):
        def wrapped(z):
            v = fn(z)
            self.record([v], [z])
            return v

        return wrapped


def _row_of(zs, i):
    return jax.tree_util.tree_map(lambda x: x[i], zs)


def _run_method(method: str, problem, z0, budget_s: float, cfg) -> _Recorder:
    rec = _Recorder(problem, budget_s)
    try:
        if method == "gradient":
            o = cfg.optimizer

            def value_and_grad(z):
                started = rec.elapsed()
                out = problem.value_and_grad(z)
                # L-BFGS evaluates inside a host callback, where an exception cannot stop
                # it: it records there and stops between its steps.
                rec.record([out[0][0]], [z], stop=o.name != "lbfgs", started=started)
                return out

            if o.name == "lbfgs":
                lbfgs(
                    value_and_grad,
                    z0,
                    10**9,
                    o.memory_size,
                    o.max_linesearch_steps,
                    callback=rec.check,
                )
            else:
                optimise(
                    value_and_grad, z0, 10**9, o.name, o.learning_rate, o.lr_decay, accept=ACCEPT
                )
        elif method == "cmaes":
            size = ravel_pytree(z0)[0].size
            population = 4 + int(np.floor(3 * np.log(size)))

            def population_values(zs):
                values = problem.smooth_values(zs)
                rec.record(values, [_row_of(zs, i) for i in range(len(values))])
                return values

            cmaes(population_values, z0, 10**9, population, STEP, seed=0)
        elif method == "nelder_mead":
            nelder_mead(rec.single(problem.smooth_value), z0, 10**9, STEP)
        elif method == "random_search":
            # Enough points for any budget: one evaluation takes far longer than a draw.
            n = int(budget_s * 200) + 1
            random_search(rec.single(problem.smooth_value), z0, n, jax.random.key(0), STEP)
        else:
            raise ValueError(f"method {method!r} unknown; methods: {', '.join(METHODS)}")
    except _Spent:
        pass
    return rec


def _timed(fn) -> float:
    """Compile time of ``fn``: its first call minus its second."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    return max(first - (time.perf_counter() - t0), 0.0)


def _cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system


def compare(problem_key: str, args) -> dict:
    path = ROOT / "configs" / "tuning" / PROBLEMS[problem_key]
    overrides = [
        f"validation.cases={args.validation_cases}",
        f"optimizer.name={OPTIMIZER[problem_key]}",
    ]
    if problem_key in LEARNING_RATE:
        overrides.append(f"optimizer.learning_rate={LEARNING_RATE[problem_key]}")
    if args.train_cases:
        overrides.append(f"train.cases={args.train_cases}")
    if args.t_final:
        overrides.append(f"tuning.t_final_s={args.t_final}")
    overrides += args.set
    overrides.append(f"selection.cases={args.selection_cases}")
    cfg, base, study = load_tuning(path, overrides)
    problem, validation = build_problem(cfg, base, study)
    selection = selection_cases(cfg, base, study, problem)
    flat, unravel = ravel_pytree(problem.space.initial(problem.loop))
    z0 = unravel(flat)  # strongly typed, as every later iterate is
    size = int(flat.size)
    population = 4 + int(np.floor(3 * np.log(size)))
    zs0 = jax.tree_util.tree_map(lambda x: jnp.stack([x] * population), z0)
    print(f"problem {problem_key}: {size} tunables, mode {problem.gradient_mode}", file=sys.stderr)

    # One program scores a candidate (Nelder-Mead, random search), one a CMA-ES
    # generation, one takes the gradient, one scores the validation cases in one batch.
    compile_s = {
        "validation": _timed(lambda: problem.evaluate(z0, validation, validation.size)["exact"]),
        "objective": _timed(lambda: problem.smooth_value(z0)),
        "population": _timed(lambda: problem.smooth_values(zs0)),
        "gradient": _timed(lambda: problem.value_and_grad(z0)[1]),
    }
    if cfg.optimizer.name == "lbfgs":  # its step program (line search), compiled once
        o = cfg.optimizer
        compile_s["gradient"] += _timed(
            lambda: lbfgs(problem.value_and_grad, z0, 1, o.memory_size, o.max_linesearch_steps)[0]
        )
    programs = {
        "gradient": "gradient",
        "cmaes": "population",
        "nelder_mead": "objective",
        "random_search": "objective",
    }
    start = problem.evaluate(z0, validation, chunk=validation.size)
    results = {}
    for method in args.methods:
        load_before = os.getloadavg()[0]
        cpu_before = _cpu_seconds()
        rec = _run_method(method, problem, z0, args.budget_s, cfg)
        seconds = rec.elapsed()
        cpu = (_cpu_seconds() - cpu_before) / seconds
        load_after = os.getloadavg()[0]
        print(
            f"  {method}: {rec.evaluations} evaluations in {seconds:.0f} s, "
            f"best train {rec.best:.4g}",
            file=sys.stderr,
        )
        validated = []
        trains = [p["train"] for p in rec.points]
        for i in thin_points(range(len(rec.points)), MAX_VALIDATED, trains):
            p = rec.points[i]
            e = problem.evaluate(p["z"], validation, chunk=validation.size)
            chosen = problem.evaluate(p["z"], selection, chunk=selection.size)
            validated.append(
                {
                    "t": p["t"],
                    "cases": p["cases"],
                    "train": p["train"],
                    "selection": chosen["exact"],
                    "validation": e["exact"],
                    "diverged": int(round(e["diverged"] * validation.size)),
                    "z": p["z"],
                }
            )
        results[method] = {
            "points": validated,
            "evaluations": rec.evaluations,
            "case_evaluations": problem.case_evaluations - rec.cases0,
            "seconds": seconds,
            "compile_s": compile_s[programs[method]],
            "load_average": [load_before, load_after],
            "cpu_cores_used": cpu,
        }
    return {
        "problem": problem_key,
        "config": PROBLEMS[problem_key],
        "overrides": overrides,
        "tunables": size,
        "gradient_mode": problem.gradient_mode,
        "train_cases": problem.train.size,
        "validation_cases": validation.size,
        "selection_cases": selection.size,
        "selection_seed": cfg.selection.seed,
        "budget_s": args.budget_s,
        "compile_s": compile_s,
        "start": {
            "validation": start["exact"],
            "diverged": int(round(start["diverged"] * validation.size)),
        },
        "methods": results,
        "_cfg": (cfg, base, study, problem.space, problem.loop),
    }


def _choices(points: list[dict]) -> list[dict]:
    """The method's choice after each validated point: of the points so far, the one with
    the least selection objective (the earliest of equals), as ``jaxfc tune`` selects."""
    out, best = [], None
    for p in points:
        if best is None or p["selection"] < best["selection"]:
            best = p
        out.append(best)
    return out


def _final(points: list[dict]) -> dict:
    """The method's final choice: its point with the least selection objective."""
    return _choices(points)[-1]


def _best_seen(points: list[dict]) -> dict:
    """The validated point with the lowest validation objective (the earliest of equals):
    what stopping on the validation cases would have kept."""
    return min(points, key=lambda p: (p["validation"], p["t"]))


def _time_to(points: list[dict], target: float):
    """``(time, case evaluations)`` at which the method's choice first has a validation
    objective <= ``target`` (or None)."""
    for p, c in zip(points, _choices(points), strict=True):
        if c["validation"] <= target * (1 + 1e-9):
            return {"t": p["t"], "cases": p["cases"]}
    return None


def summarise(result: dict) -> tuple[list[dict], dict]:
    """The table rows and the verdict against the issue's targets, from the validated
    points alone (so ``--report-only`` rebuilds them from ``compare.json``)."""
    rows, methods = [], result["methods"]
    for method, r in methods.items():
        final, best = _final(r["points"]), _best_seen(r["points"])
        rows.append(
            {
                "method": method.replace("_", "-"),
                "train_objective": r["points"][-1]["train"],
                "chosen_train": final["train"],
                "chosen_selection": final["selection"],
                "final_validation": final["validation"],
                "final_diverged": final["diverged"],
                "time_to_final_s": final["t"],
                "cases_to_final": final["cases"],
                "best_validation": best["validation"],
                "best_diverged": best["diverged"],
                "evaluations": r["evaluations"],
                "compile_s": r["compile_s"],
                "load_average": "/".join(f"{x:.1f}" for x in r["load_average"]),
                "cpu_cores_used": r.get("cpu_cores_used", float("nan")),
            }
        )
    verdict = {}
    if "gradient" not in methods:
        return rows, verdict
    grad = methods["gradient"]["points"]
    for other in [m for m in methods if m != "gradient"]:
        target = _final(methods[other]["points"])
        reach = _time_to(grad, target["validation"])
        verdict[other] = {
            "its_validation": target["validation"],
            "its_time_s": target["t"],
            "gradient_time_to_it_s": None if reach is None else reach["t"],
            "time_ratio_gradient_to_it": (
                None if reach is None or not target["t"] else reach["t"] / target["t"]
            ),
        }
    return rows, verdict


def _figures(result: dict, folder: Path) -> None:
    from matplotlib.figure import Figure

    for axis, label, name in (
        ("t", "wall-clock time (s)", "validation_vs_time.png"),
        ("cases", "case evaluations", "validation_vs_cases.png"),
    ):
        fig = Figure(figsize=(7, 4.2))
        ax = fig.add_subplot()
        for method, r in result["methods"].items():
            xs = [max(p[axis], 1e-3) for p in r["points"]]
            ys = [c["validation"] for c in _choices(r["points"])]
            end = max(xs[-1], result["budget_s"]) if axis == "t" else r["case_evaluations"]
            ax.step(xs + [end], ys + ys[-1:], where="post", label=method.replace("_", "-"))
        ax.axhline(result["start"]["validation"], color="0.6", lw=0.8, ls="--", label="start")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel(f"validation objective ({result['validation_cases']} cases)")
        ax.set_title(
            f"problem ({result['problem']}): {result['tunables']} tunables, "
            f"{result['train_cases']} training cases, {result['budget_s']:.0f} s each"
        )
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(folder / name, dpi=120)


SAME_SETUP = (
    "problem",
    "tunables",
    "budget_s",
    "train_cases",
    "validation_cases",
    "selection_cases",
    "selection_seed",
)


def _keep_earlier_methods(result: dict, path: Path) -> None:
    """A run of some methods (``--methods``) into a folder whose ``compare.json`` has the
    same problem, budget and cases keeps the other methods' results from it (a method
    run again replaces its own), so methods run in separate processes form one table."""
    if not path.is_file():
        return
    old = json.loads(path.read_text())
    if any(old.get(k) != result[k] for k in SAME_SETUP):
        return
    kept = [m for m in old["methods"] if m not in result["methods"]]
    for m in kept:
        result["methods"][m] = old["methods"][m]
    if kept:
        print(f"kept from the earlier run in {path.parent}: {', '.join(kept)}", file=sys.stderr)


def write(result: dict, out: Path) -> Path:
    """The problem's folder: tuned configs and their studies, the trace and
    ``compare.json``; then :func:`report`."""
    cfg, base, study, space, loop = result.pop("_cfg")
    folder = out / result["problem"]
    folder.mkdir(parents=True, exist_ok=True)
    for method, r in result["methods"].items():
        name = f"{cfg.tuning.name}-{method}"
        tuned = tuned_config(base, space, _final(r["points"])["z"], name, loop=loop)
        (folder / f"tuned_{method}.toml").write_text(
            tomli_w.dumps(tuning_kind_of(tuned).portable(tuned))
        )
        s = validation_study(cfg, study)
        s["study"]["name"] = f"{name}-validation"
        s["study"]["base"] = f"tuned_{method}.toml"
        (folder / f"study_{method}.toml").write_text(tomli_w.dumps(s))
        for p in r["points"]:
            p["config_values"] = space.config_values(p.pop("z"), loop)
    _keep_earlier_methods(result, folder / "compare.json")
    result["devices"] = [str(d) for d in jax.devices()]
    result["cpus"] = os.cpu_count()
    (folder / "compare.json").write_text(json.dumps(result, indent=2, default=float))
    report(folder)
    return folder


def report(folder: Path) -> dict:
    """``table.md`` / ``table.csv``, ``trace.csv``, the figures and the verdict, from
    ``folder/compare.json``; prints the table and the verdict."""
    result = json.loads((folder / "compare.json").read_text())
    # Methods in the order of METHODS, however many processes ran them.
    result["methods"] = {m: result["methods"][m] for m in METHODS if m in result["methods"]}
    rows, verdict = summarise(result)
    write_table(rows, COLUMNS, folder / "table.md", folder / "table.csv")
    with open(folder / "trace.csv", "w") as f:
        f.write(
            "method,t_s,case_evaluations,train_smooth,selection,validation,diverged,"
            "chosen_validation\n"
        )
        for method, r in result["methods"].items():
            for p, c in zip(r["points"], _choices(r["points"]), strict=True):
                f.write(
                    f"{method},{p['t']:.3f},{p['cases']},{p['train']:.6g},"
                    f"{p['selection']:.6g},{p['validation']:.6g},{p['diverged']},"
                    f"{c['validation']:.6g}\n"
                )
    _figures(result, folder)
    (folder / "verdict.json").write_text(json.dumps(verdict, indent=2))
    print(f"\n## problem ({result['problem']}), start {result['start']}\n")
    print((folder / "table.md").read_text())
    print(json.dumps(verdict, indent=2))
    return verdict


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--problems", default="a,b,c")
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--budget-s", type=float, default=120.0)
    p.add_argument("--out", default=str(ROOT / "experiments" / "results" / "tune_compare"))
    p.add_argument("--t-final", type=float, default=None, help="shorter horizon (s)")
    p.add_argument("--train-cases", type=int, default=None)
    p.add_argument("--validation-cases", type=int, default=256)
    p.add_argument(
        "--selection-cases", type=int, default=64, help="held-out cases choosing a method's point"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a tuning-config override for every problem (e.g. optimizer.name=lbfgs); repeatable",
    )
    p.add_argument(
        "--report-only", action="store_true", help="rebuild tables and figures from compare.json"
    )
    a = p.parse_args()
    a.methods = [m for m in a.methods.split(",") if m]
    for m in a.methods:
        if m not in METHODS:
            p.error(f"--methods: {m!r} unknown; methods: {', '.join(METHODS)}")
    problems = [k for k in a.problems.split(",") if k]
    for k in problems:
        if k not in PROBLEMS:
            p.error(f"--problems: {k!r} unknown; problems: {', '.join(PROBLEMS)}")
    if not a.budget_s > 0:
        p.error(f"--budget-s = {a.budget_s}: must be > 0")
    out = Path(a.out)
    for k in problems:
        if a.report_only:
            report(out / k)
        else:
            write(compare(k, a), out)


if __name__ == "__main__":
    main()
