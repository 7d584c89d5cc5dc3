"""Cost of a gradient through the closed loop against its forward solve, and its memory,
for every gradient mode of :class:`jaxfc.tuning.TuningProblem` side by side.

The objective is the mean IAE of a batch of dispersed cases of the default study (the
flexible launch vehicle with slosh and bending, guidance command through shears and
gust, the study's first adaptive autopilot, 100 s at the study's step, the default
study's dispersions), as a function of the reference bandwidth and the adaptation
rates: exactly the objective ``jaxfc tune`` compiles.

Modes compared (each in its own process, so that its peak resident memory is its own):

* ``forward``, ``reverse``, ``reverse_block``, ``reverse_store``: jaxfc's gradient modes
  (:func:`jaxfc.sim.simulate`, "Differentiating a flight");
* ``diffrax``: ``jax.value_and_grad`` straight through the flight as it is simulated
  (one ``diffeqsolve`` per frame, diffrax's default checkpointed adjoint): what a user
  of diffrax gets without jaxfc's gradient modes.

For each: the compiled forward evaluation (the exact flight, as ``evaluate`` flies it)
and the compiled ``value_and_grad``, timed in turn for ``--repeats`` rounds after
compilation (each figure its best round; a change of the machine's speed during the run
reaches both alike), their ratio, the median of the rounds' ratios, both compile times
(first call minus a second call), the process's peak resident memory, and the
gradient's largest relative difference from ``reverse_store``'s.

    python benchmarks/bench_gradient.py [--cases 256] [--t-final 100] [--repeats 3]
        [--modes forward,reverse,reverse_block,reverse_store,diffrax]

Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODES = ("forward", "reverse", "reverse_block", "reverse_store", "diffrax")
TARGETS = {"ratio_gradient_to_forward": 3.0, "peak_rss_gb": 1.0, "gradient_compile_s": 25.0}


def _interleaved(fns: dict, repeats: int):
    """``({name: [wall time of each round]}, {name: last result})``: the functions timed
    in turn, round after round, so that a change of the machine's speed during the run
    (other work on a shared host) reaches all of them alike."""
    import jax

    times = {k: [] for k in fns}
    out = {}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            out[k] = jax.block_until_ready(fn())
            times[k].append(time.perf_counter() - t0)
    return times, out


def _timed_twice(fn):
    """``(first call minus second call, i.e. the compile time)``."""
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    return max(first - (time.perf_counter() - t0), 0.0)


def one_mode(mode: str, cases: int, t_final: float, repeats: int) -> dict:
    import equinox as eqx
    import jax

    from jaxfc.config import build_closed_loop
    from jaxfc.studies import _study_config as S
    from jaxfc.studies import with_controller
    from jaxfc.tuning import Objective, ParameterSpace, TuningProblem, dispersed_cases

    study, base, controllers = S.load_study(
        ROOT / "configs" / "studies" / "default.toml", [f"run.t_final_s={t_final}"]
    )
    label, section = next(
        (k, v) for k, v in controllers.items() if v["kind"].startswith("adaptive")
    )
    cfg = with_controller(base, section, save_history=False)
    loop = build_closed_loop(cfg)
    space = ParameterSpace.unbounded(("omega", "gamma"))
    batch = dispersed_cases(S.build_spec(study), study.study.seed, cases)
    problem = TuningProblem(
        loop,
        space,
        Objective({"iae": 1.0}),
        batch,
        cfg.run.t_final_s,
        cfg.run.dt_s,
        cfg.run.solver,
        gradient=mode if mode in MODES[:4] else "reverse_store",
    )
    value_and_grad = problem._value_and_grad
    if mode == "diffrax":

        def smooth(z, *rest):
            out = problem._forward(z, *rest, gradient=None)
            return out["smooth"], {"exact": out["exact"]}

        value_and_grad = eqx.filter_jit(jax.value_and_grad(smooth, has_aux=True))
    z = space.initial(loop)
    args = (z, loop, batch.names, batch.values, batch.keys, problem.crossings(z))
    forward_compile = _timed_twice(lambda: problem._evaluate(*args))
    gradient_compile = _timed_twice(lambda: value_and_grad(*args))
    rounds, out = _interleaved(
        {"forward": lambda: problem._evaluate(*args), "gradient": lambda: value_and_grad(*args)},
        repeats,
    )
    forward, gradient = min(rounds["forward"]), min(rounds["gradient"])
    (value, _aux), grad = out["gradient"]
    per_round = [g / f for f, g in zip(rounds["forward"], rounds["gradient"], strict=True)]
    return {
        "mode": mode,
        "controller": label,
        "tunables": space.size(loop),
        "objective_mean_iae_deg_s": float(value),
        "gradient": {k: [float(x) for x in jax.numpy.ravel(v)] for k, v in grad.items()},
        "forward_s": forward,
        "value_and_grad_s": gradient,
        "ratio_gradient_to_forward": gradient / forward,
        "forward_rounds_s": rounds["forward"],
        "value_and_grad_rounds_s": rounds["gradient"],
        "median_ratio_per_round": statistics.median(per_round),
        "forward_compile_s": forward_compile,
        "gradient_compile_s": gradient_compile,
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
    }


def _max_relative_difference(a: dict, b: dict) -> float:
    worst = 0.0
    for k in a:
        for x, y in zip(a[k], b[k], strict=True):
            scale = max(abs(x), abs(y), 1e-30)
            worst = max(worst, abs(x - y) / scale)
    return worst


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=256)
    p.add_argument("--t-final", type=float, default=100.0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--modes", default=",".join(MODES))
    p.add_argument("--one", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.one:
        print(json.dumps(one_mode(a.one, a.cases, a.t_final, a.repeats)))
        return
    modes = [m for m in a.modes.split(",") if m]
    unknown = [m for m in modes if m not in MODES]
    if unknown:
        p.error(f"--modes: {unknown[0]!r} unknown; modes: {', '.join(MODES)}")
    results = {}
    for mode in modes:
        cmd = [sys.executable, __file__, "--one", mode, "--cases", str(a.cases)]
        cmd += ["--t-final", str(a.t_final), "--repeats", str(a.repeats)]
        done = subprocess.run(cmd, capture_output=True, text=True, env=os.environ)
        if done.returncode:
            results[mode] = {"mode": mode, "error": done.stderr.strip().splitlines()[-1:]}
            continue
        results[mode] = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"{mode}: {results[mode]['ratio_gradient_to_forward']:.2f}x", file=sys.stderr)
    reference = results.get("reverse_store", {}).get("gradient")
    for r in results.values():
        if reference is not None and "gradient" in r:
            r["max_relative_gradient_difference_to_reverse_store"] = _max_relative_difference(
                r["gradient"], reference
            )
    ok = [r for r in results.values() if "error" not in r and r["mode"] in MODES[:4]]
    best = min(ok, key=lambda r: r["value_and_grad_s"]) if ok else None
    summary = None
    if best is not None:
        summary = {
            "best_mode": best["mode"],
            **{k: best[k] for k in TARGETS},
            "targets": TARGETS,
            "met": {k: best[k] <= v for k, v in TARGETS.items()},
        }
        if "diffrax" in results and "error" not in results["diffrax"]:
            summary["speedup_over_diffrax"] = (
                results["diffrax"]["value_and_grad_s"] / best["value_and_grad_s"]
            )
    import jax

    out = {
        "cases": a.cases,
        "t_final_s": a.t_final,
        "devices": [str(d) for d in jax.devices()],
        "load_average_1min": os.getloadavg()[0],
        "modes": results,
        "summary": summary,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
