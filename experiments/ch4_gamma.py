"""Thesis section 4.3.1's claim that the rectangular projection tolerates "a higher
adaptation rate": every update law flies the nominal vehicle and Table 4.1 cases 2, 3 with
both channels' adaptation rates multiplied by 1, 2.5, 5 and 10 (one batched solve per
law: the rates are array leaves, so the 12 cases share one compilation).

Writes ``gamma.md`` / ``gamma.csv`` under ``experiments/results/ch4_landing/`` and prints
the table.

    python experiments/ch4_gamma.py [--t-final 30]
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from jaxfc.config import CONTROLLERS, build_landing, load_landing_config
from jaxfc.studies import run_cases, table_metrics

ROOT = Path(__file__).resolve().parent.parent
MULTIPLIERS = (1.0, 2.5, 5.0, 10.0)
CASES = ("nominal", "case2", "case3")


def _scaled(cfg, controller, k):
    section = getattr(cfg.controllers, controller)
    scaled = section.model_copy(
        update={
            "gamma_longitudinal": [k * g for g in section.gamma_longitudinal],
            "gamma_lateral": [k * g for g in section.gamma_lateral],
        }
    )
    return cfg.model_copy(
        update={"controllers": cfg.controllers.model_copy(update={controller: scaled})}
    )


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default=str(ROOT / "configs" / "landing" / "approach.toml"))
    p.add_argument("--out", default=str(ROOT / "experiments" / "results" / "ch4_landing"))
    p.add_argument("--t-final", type=float, default=None)
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_landing_config(a.config)
    rows = []
    for controller in CONTROLLERS:
        labels, loops = [], []
        for case in CASES:
            for k in MULTIPLIERS:
                loops.append(
                    build_landing(_scaled(cfg, controller, k), controller, case, gusts=False)
                )
                labels.append((case, k))
        result = run_cases(cfg, loops, a.t_final)
        for i, (case, k) in enumerate(labels):
            m = table_metrics(cfg, result, i)
            rows.append({"controller": controller, "case": case, "gamma_multiplier": k, **m})
    with open(out / "gamma.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    head = "| law | case | " + " | ".join(f"Gamma x {k:g}" for k in MULTIPLIERS) + " |"
    lines = [head, "|" + "---|" * (2 + len(MULTIPLIERS))]
    for controller in CONTROLLERS:
        for case in CASES:
            cells = []
            for k in MULTIPLIERS:
                key = (controller, case, k)
                r = next(
                    r for r in rows if (r["controller"], r["case"], r["gamma_multiplier"]) == key
                )
                cells.append(
                    f"pass, {r['max_alpha_error_deg']:.2f} deg"
                    if r["passed"]
                    else f"fail {r['fail_time_s']:.1f} s"
                )
            lines.append(f"| {controller} | {case} | " + " | ".join(cells) + " |")
    text = (
        "\n".join(lines)
        + "\n\nEach cell: pass/fail and the max alpha error, or the time of loss of control.\n"
    )
    (out / "gamma.md").write_text(text)
    print(text)
