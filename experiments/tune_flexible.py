"""Tune the adaptive PD of the flexible launch vehicle from the thesis's hand-picked
numbers (omega_m = 3.5 rad/s, zeta_m = 0.7, Gamma = 1e4 per gain) by gradients through
the closed loop, and compare with Nelder-Mead on the same objective and case budget.

    python experiments/tune_flexible.py [CONFIG] [--out DIR] [--t-final S] [key=value ...]

Runs ``configs/tuning/flexible_adaptive_pd.toml`` (32 training cases, 64 validation
cases, 100 s each, over the default study's dispersions; CONFIG picks another tuning
file, e.g. ``configs/tuning/flexible_adaptive_pid.toml``) exactly as ``jaxfc tune`` does,
writes the tuning folder (tuned config, report, figures) to
``experiments/results/tune_flexible/`` with ``table.md`` / ``table.csv``: objective, IAE
and saturation on the validation cases before and after, for the gradient method and
the baseline, and prints what it measured with the wall time.
"""

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

from jaxfc.studies import write_table  # noqa: E402
from jaxfc.tuning import (  # noqa: E402
    evaluations_to_reach,
    run_tuning,
)

COLUMNS = {
    "method": "Method",
    "split": "Cases",
    "objective": "Objective",
    "iae": "IAE (deg s)",
    "time_on_rate_limit": "Time on rate limit (s)",
    "time_on_position_limit": "Time on position limit (s)",
    "position_limit_excess": "Command beyond limit (deg s)",
    "peak_alpha": "Peak alpha (deg)",
    "diverged": "Diverged (fraction)",
}


def _row(method, split, s):
    t = s["terms"]
    return {
        "method": method,
        "split": split,
        "objective": s["objective"],
        **{k: t[k] for k in COLUMNS if k in t},
        "diverged": s["diverged_fraction"],
    }


def main(config: str) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config", nargs="?", default=None, help="tuning file")
    p.add_argument("--out", default=str(ROOT / "experiments" / "results"))
    p.add_argument("--t-final", type=float, default=None, help="shorter horizon (s)")
    p.add_argument("overrides", nargs="*", help="tuning-config overrides, key=value")
    a = p.parse_args()
    if a.config and "=" in a.config:
        a.overrides, a.config = [a.config, *a.overrides], None
    path = Path(a.config) if a.config else ROOT / "configs" / "tuning" / config
    overrides = list(a.overrides)
    if a.t_final is not None:
        overrides.append(f"tuning.t_final_s={a.t_final}")
    t0 = time.perf_counter()
    folder = run_tuning(path, a.out, overrides)
    wall = time.perf_counter() - t0
    info = json.loads((folder / "tuning.json").read_text())
    rows = []
    for split in ("train", "validation"):
        rows.append(_row("hand-picked (thesis)", split, info["before"][split]))
        rows.append(_row("gradient (adam)", split, info["after"][split]))
        if info["baseline"] is not None:
            rows.append(
                _row(info["baseline"]["method"].replace("_", "-"), split, info["baseline"][split])
            )
    write_table(rows, COLUMNS, folder / "table.md", folder / "table.csv")
    g, b = info["gradient"], info["baseline"]
    n = info["train_cases"]
    measured = {
        "tuned": info["tuned"],
        "baseline_tuned": None if b is None else b["config_values"],
        "gradient_case_evaluations": g["case_evaluations"],
        "gradient_steps": g["steps"],
        "rejected_steps": g["rejected_steps"],
        "gradient_best_smooth": min(x for x in g["trace"] if x is not None),
        "timings_s": info["timings"],
        "wall_time_s": wall,
    }
    if b is not None:
        reach = evaluations_to_reach(g["trace"], b["best_smooth"])
        measured.update(
            baseline_case_evaluations=b["case_evaluations"],
            baseline_best_smooth=b["best_smooth"],
            gradient_cases_to_reach_baseline_best=None if reach is None else reach * n,
        )
    (folder / "measured.json").write_text(json.dumps(measured, indent=2))
    print((folder / "table.md").read_text())
    print(json.dumps(measured, indent=2))
    print(f"wrote {folder}")


if __name__ == "__main__":
    main("flexible_adaptive_pd.toml")
