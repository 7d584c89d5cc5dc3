"""How wide the rate-limit surrogate's band must be for its gradient to be the derivative
of the objective: problem (b)'s gradient against its own central differences, per band.

    python experiments/surrogate_band.py [--bands 0.05,0.1,0.15,0.2,0.3] [--crossing] [--out DIR]

Problem (b) (``configs/tuning/flexible_schedule.toml``: 24 tunables, 32 training cases,
100 s flights at the 2 ms Heun step) with ``objective.smoothing_band`` set to each band,
at two points: the constant chapter-3 design it starts from, and the L-BFGS choice of
the 540-s comparison tuned at the default band 0.05 (``results/surrogate_band/
point.json``), where that run ended. At each: :func:`jaxfc.tuning.gradient_check`
(steepest descent and two random unit directions in the unconstrained parameters,
central differences of step 0.02), the smooth time-near-the-rate-limit term and the
exact time on the rate limit (s, mean over the cases).

With ``--crossing`` it also checks the ``"crossing"`` surrogate (``objective.surrogate``),
which has no band (``results/surrogate_band/crossing/``: ``--bands "" --crossing``).

Writes ``table.md`` and ``surrogate_band.json`` to ``--out``
(``experiments/results/surrogate_band/``); prints the table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

from jaxfc.studies import write_table  # noqa: E402
from jaxfc.tuning import build_problem, gradient_check, load_tuning  # noqa: E402

CONFIG = ROOT / "configs" / "tuning" / "flexible_schedule.toml"
POINT = ROOT / "experiments" / "results" / "surrogate_band" / "point.json"


def _z_of(problem, config_values: dict):
    """The unconstrained parameters of a point given in config units."""
    space = problem.space
    start = space.initial(problem.loop)  # shapes and dtype of the parameters
    by_key = {space.table[n].config_key: n for n in space.names}
    si = {}
    for key, v in config_values.items():
        n = by_key[key]
        si[n] = jnp.reshape(jnp.asarray(v) * space.table[n].scale, jnp.shape(start[n]))
    z = space.from_values(si)
    return {n: jnp.asarray(z[n], jnp.result_type(start[n])) for n in space.names}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bands", default="0.05,0.1,0.15,0.2,0.3")
    p.add_argument(
        "--crossing",
        action="store_true",
        help="add the 'crossing' surrogate (objective.surrogate), which has no band",
    )
    p.add_argument("--out", default=str(POINT.parent))
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    point = json.loads(POINT.read_text())
    rows, checks = [], []
    variants = [("band", float(b)) for b in a.bands.split(",") if b]
    if a.crossing:
        variants.append(("crossing", None))
    for surrogate, band in variants:
        sets = ["validation.cases=8", f"objective.surrogate={surrogate}"]
        if band is not None:
            sets.append(f"objective.smoothing_band={band}")
        cfg, base, study = load_tuning(CONFIG, sets)
        problem, _ = build_problem(cfg, base, study)
        flat, unravel = ravel_pytree(problem.space.initial(problem.loop))
        points = {
            "start": unravel(flat),
            "L-BFGS end at band 0.05": _z_of(problem, point["config_values"]),
        }
        for name, z in points.items():
            check = gradient_check(problem.value_and_grad, problem.smooth_value, z)
            scored = problem.evaluate(z)
            (_, aux), _ = problem.value_and_grad(z)
            rows.append(
                {
                    "surrogate": surrogate,
                    "band": band,
                    "point": name,
                    "gradient_norm": check["gradient_norm"],
                    "worst_error": check["worst_error"],
                    "steepest_descent_gradient": check["directions"][0]["gradient"],
                    "steepest_descent_difference": check["directions"][0]["difference"],
                    "smooth_rate_term_s": float(aux["smooth_terms"]["time_on_rate_limit"]),
                    "exact_time_on_rate_limit_s": scored["terms"]["time_on_rate_limit"],
                    "smooth_objective": scored["smooth"],
                }
            )
            checks.append({"surrogate": surrogate, "band": band, "point": name, **check})
            print(
                f"{surrogate} {band}: {name}: error {check['worst_error']:.3f} of |g|, along "
                f"steepest descent {rows[-1]['steepest_descent_gradient']:.4g} against "
                f"{rows[-1]['steepest_descent_difference']:.4g}",
                file=sys.stderr,
            )
    record = {"point": point, "rows": rows, "checks": checks}
    (out / "surrogate_band.json").write_text(json.dumps(record, indent=1))
    columns = {
        "surrogate": "Surrogate",
        "band": "Band (fraction of the rate limit)",
        "point": "Point",
        "worst_error": "Worst error / abs(g)",
        "steepest_descent_gradient": "Along steepest descent: gradient",
        "steepest_descent_difference": "Its central difference",
        "smooth_rate_term_s": "Smooth rate term (s)",
        "exact_time_on_rate_limit_s": "Exact time on the rate limit (s)",
    }
    print(write_table(rows, columns, out / "table.md", out / "table.csv"))


if __name__ == "__main__":
    main()
