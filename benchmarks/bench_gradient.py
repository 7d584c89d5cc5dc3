"""Cost of a gradient through the closed loop against its forward solve, and its memory.

The objective is the mean IAE of a batch of dispersed cases of the default study (the
flexible launch vehicle with slosh and bending, guidance command through shears and
gust, the study's first adaptive autopilot, 100 s at the study's step, the default
study's dispersions), as a function of the reference bandwidth and the adaptation
rates: exactly the objective ``jaxfc tune`` compiles (:class:`jaxfc.tuning.TuningProblem`).
Times the compiled forward evaluation and the compiled ``value_and_grad`` (best of
``--repeats``, after compilation), and reports the process's peak resident memory and
XLA's own account of the compiled gradient's working memory.

    python benchmarks/bench_gradient.py [--cases 256] [--t-final 100] [--no-checkpoint-frames]
        [--xla-memory]

Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import jax

from jaxfc import study_config as S
from jaxfc.tuning import Objective, ParameterSpace, TuningProblem, dispersed_cases

ROOT = Path(__file__).resolve().parent.parent


def _best(fn, repeats: int):
    """``(best wall time of repeats, last result)``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=256)
    p.add_argument("--t-final", type=float, default=100.0)
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument(
        "--no-checkpoint-frames",
        action="store_true",
        help="store every frame's residuals instead of rematerialising them (the default)",
    )
    p.add_argument("--xla-memory", action="store_true", help="also report XLA's memory analysis")
    a = p.parse_args()
    study, base, controllers = S.load_study(
        ROOT / "configs" / "studies" / "default.toml", [f"run.t_final_s={a.t_final}"]
    )
    from jaxfc.build import build_closed_loop
    from jaxfc.studies import with_controller

    label, section = next(
        (k, v) for k, v in controllers.items() if v["kind"].startswith("adaptive")
    )
    cfg = with_controller(base, section, save_history=False)
    loop = build_closed_loop(cfg)
    space = ParameterSpace.unbounded(("omega", "gamma"))
    cases = dispersed_cases(S.build_spec(study), study.study.seed, a.cases)
    problem = TuningProblem(
        loop,
        space,
        Objective({"iae": 1.0}),
        cases,
        cfg.run.t_final_s,
        cfg.run.dt_s,
        cfg.run.solver,
        checkpoint_frames=not a.no_checkpoint_frames,
    )
    z = space.initial(loop)
    args = (z, loop, cases.names, cases.values, cases.keys, problem.crossings(z))

    t0 = time.perf_counter()
    jax.block_until_ready(problem._evaluate(*args))
    forward_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(problem._value_and_grad(*args))
    gradient_compile = time.perf_counter() - t0

    forward, _ = _best(lambda: problem._evaluate(*args), a.repeats)
    gradient, ((value, aux), grad) = _best(lambda: problem._value_and_grad(*args), a.repeats)
    memory = None
    if a.xla_memory:  # one more compile: XLA's own account of the gradient's buffers
        lowered = jax.jit(
            jax.value_and_grad(problem._smooth_with_aux, has_aux=True), static_argnums=2
        ).lower(*args)
        stats = lowered.compile().memory_analysis()
        memory = {
            "temp_gb": stats.temp_size_in_bytes / 1e9,
            "argument_gb": stats.argument_size_in_bytes / 1e9,
            "output_gb": stats.output_size_in_bytes / 1e9,
        }
    out = {
        "controller": label,
        "cases": a.cases,
        "t_final_s": cfg.run.t_final_s,
        "dt_s": cfg.run.dt_s,
        "solver": cfg.run.solver,
        "plant": cfg.vehicle.plant,
        "checkpoint_frames": not a.no_checkpoint_frames,
        "objective_mean_iae_deg_s": float(value),
        "diverged_fraction": float(aux["diverged"]),
        "gradient": {k: [float(x) for x in jax.numpy.ravel(v)] for k, v in grad.items()},
        "forward_s": forward,
        "value_and_grad_s": gradient,
        "ratio_gradient_to_forward": gradient / forward,
        "target_ratio": 3.0,
        "forward_compile_s": forward_compile,
        "gradient_compile_s": gradient_compile,
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
        "target_peak_gb": 1.0,
        "xla_gradient_memory": memory,
        "devices": [str(d) for d in jax.devices()],
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
