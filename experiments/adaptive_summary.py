"""AAC beside the adaptive PID's update laws and their frozen-gain twins, from stored results.

Reads, without flying anything:

* ``ch3_tables/table_3_1`` and ``table_3_2`` (``table.csv``): the IAE on the nominal
  flexible vehicle and on each autopilot's worst corner of section 3.5.2, ramp and typical
  guidance command (Tables 3.1, 3.2);
* ``ch3_wind/table.csv``: the IAE of the wind case (the destabilising corner, shears and
  the slosh-tuned gust) and its status;
* ``ch3_adaptive_margins/margins.json``: the time-delay, adaptation-rate and gust margins
  on the flexible vehicle (the rigid vehicle's in the JSON output);
* ``default_study/summary.json``: the default Monte Carlo study's p99 of every metric.

Rows: the gain-scheduled PID, each update law of the adaptive PID, the frozen-gain twin
(one row when the laws' twins are one autopilot, i.e. have the same margins; a row per
law otherwise), AAC and AAC's twin. A controller a source does not hold is n/a. Writes
``summary.md`` and ``summary.json`` to ``experiments/results/adaptive_summary/``.

    python experiments/adaptive_summary.py [--results DIR] [--out DIR]
"""

import argparse
import csv
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "experiments" / "results"
LAWS = ("quadratic", "projection", "dead zone + projection", "BLF")
TWIN = "Adaptive PID, frozen gains"  # the chapter-3 set's twin of every law
AAC = "AAC (SLS)"  # its label in the chapter-3 set; "AAC" in the margins experiment
# Default-study metrics, with units, in the order of its report.
P99 = {
    "iae": "IAE (deg s)",
    "control_effort": "effort (deg s)",
    "peak_deflection": "max defl. (deg)",
    "peak_deflection_rate": "max defl. rate (deg/s)",
    "peak_alpha": "max alpha (deg)",
    "peak_attitude_error": "max error (deg)",
    "time_on_position_limit": "on position limit (s)",
    "time_on_rate_limit": "on rate limit (s)",
}
IAE = {
    "nominal_ramp": ("table_3_1", "nominal_iae"),
    "perturbed_ramp": ("table_3_1", "perturbed_iae"),
    "nominal_guidance": ("table_3_2", "nominal_iae"),
    "perturbed_guidance": ("table_3_2", "perturbed_iae"),
}
NAN = float("nan")


def _csv(path: Path) -> dict[str, dict]:
    with path.open(newline="") as f:
        return {r["controller"]: r for r in csv.DictReader(f)}


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return NAN


def controllers(margins: dict) -> list[dict]:
    """``{"label", "ch3", "margins", "study"}``: each row's name in every source (None:
    not in it)."""
    rows = [{"label": "Gain-scheduled PID"}]
    rows += [{"label": f"Adaptive PID, {law}"} for law in LAWS]
    for r in rows:
        r.update(ch3=r["label"], margins=r["label"], study=r["label"])
    twins = [f"Adaptive PID, {law} (frozen gains)" for law in LAWS]
    flexible = margins.get("flexible", {}).get("controllers", {})
    delays = margins.get("delay_flexible", {}).get("controllers", {})
    held = [t for t in twins if t in flexible]

    def same(a, b):
        return flexible.get(a) == flexible.get(b) and delays.get(a) == delays.get(b)

    if held and all(same(held[0], t) for t in held):
        rows.append({"label": f"{TWIN} (twin of each law)", "ch3": TWIN, "margins": held[0]})
    else:
        rows += [{"label": t, "ch3": TWIN, "margins": t} for t in twins]
    rows[-1]["study"] = TWIN
    rows.append({"label": AAC, "ch3": AAC, "margins": "AAC", "study": AAC})
    rows.append({"label": f"{AAC} (frozen gains)", "margins": "AAC (frozen gains)"})
    return rows


def _margin(entry: dict | None, key: str) -> tuple[float, bool]:
    """``(margin, open)``: ``open`` when everything searched was tolerated."""
    if not entry or key not in entry:
        return NAN, False
    s = entry[key]
    return float(s["margin"]), not np.isfinite(float(s["bracket"][1]))


def collect(results: Path) -> list[dict]:
    margins = json.loads((results / "ch3_adaptive_margins" / "margins.json").read_text())
    tables = {t: _csv(results / "ch3_tables" / t / "table.csv") for t in ("table_3_1", "table_3_2")}
    wind = _csv(results / "ch3_wind" / "table.csv")
    study = json.loads((results / "default_study" / "summary.json").read_text())
    p99 = {(label, m): p for label, m, _mean, p in study["metrics"]}
    out = []
    for names in controllers(margins):
        row = {"controller": names["label"]}
        ch3 = names.get("ch3")
        for key, (table, column) in IAE.items():
            row[f"iae_{key}"] = _num(tables[table].get(ch3, {}).get(column))
        w = wind.get(ch3, {})
        row["iae_wind"] = _num(w.get("iae"))
        row["wind_status"] = w.get("status", "n/a")
        for plant in ("flexible", "rigid"):
            m = names.get("margins")
            flown = margins.get(plant, {}).get("controllers", {}).get(m, {})
            delay = margins.get(f"delay_{plant}", {}).get("controllers", {}).get(m, {})
            d, _ = _margin(delay, "delay")
            row[f"delay_ms_{plant}"] = 1e3 * d
            for crit in ("divergence", "saturation"):
                v, top = _margin(flown.get("rate"), crit)
                row[f"rate_{crit}_{plant}"] = v
                row[f"rate_{crit}_{plant}_open"] = top
            row[f"gust_m_s_{plant}"], _ = _margin(flown, "gust")
        for metric in P99:
            row[f"p99_{metric}"] = float(p99.get((names.get("study"), metric), NAN))
        out.append(row)
    return out


def _family(key: str) -> str:
    """A margin's two criteria and two vehicles are one measure; every other column is
    its own."""
    head = key.split("_")[0]
    return head if head in ("delay", "rate", "gust") else key


def separation(rows: list[dict]) -> dict:
    """The measure that separates the update laws most: for each numeric column held by
    all laws but one at most (the default study flies no dead zone), the spread
    ``(max - min) / min`` over the laws; the largest, and the largest of the other
    measures (:func:`_family`)."""
    laws = [r for r in rows if r["controller"] in {f"Adaptive PID, {law}" for law in LAWS}]
    spreads = {}
    for key, v in laws[0].items():
        if not isinstance(v, float) or key.endswith("_open"):
            continue
        vals = np.array([r[key] for r in laws])
        vals = vals[np.isfinite(vals)]
        if vals.size >= len(LAWS) - 1 and vals.min() > 0:
            spreads[key] = float((vals.max() - vals.min()) / vals.min())
    best = max(spreads, key=spreads.get)
    vals = {r["controller"]: r[best] for r in laws if np.isfinite(r[best])}
    others = {k: s for k, s in spreads.items() if _family(k) != _family(best)}
    return {
        "measure": best,
        "spread": spreads[best],
        "values": vals,
        "next": max(others, key=others.get),
        "next_spread": max(others.values()),
        "spreads": spreads,
    }


NAMES = {
    "iae_nominal_ramp": "nominal IAE, ramp",
    "iae_perturbed_ramp": "worst-corner IAE, ramp",
    "iae_nominal_guidance": "nominal IAE, guidance",
    "iae_perturbed_guidance": "worst-corner IAE, guidance",
    "iae_wind": "wind-case IAE",
    "delay_ms_flexible": "delay margin (flexible)",
    "rate_divergence_flexible": "adaptation-rate margin, no divergence (flexible)",
    "rate_saturation_flexible": "adaptation-rate margin, off the position limit (flexible)",
    "gust_m_s_flexible": "gust margin (flexible)",
    "delay_ms_rigid": "delay margin (rigid)",
    "rate_divergence_rigid": "adaptation-rate margin, no divergence (rigid)",
    "rate_saturation_rigid": "adaptation-rate margin, off the position limit (rigid)",
    "gust_m_s_rigid": "gust margin (rigid)",
    **{f"p99_{m}": f"default-study p99 {h.split(' (')[0]}" for m, h in P99.items()},
}


def _f(v, digits=4) -> str:
    return "n/a" if not np.isfinite(v) else f"{v:.{digits}g}"


def write(rows: list[dict], sep: dict, out: Path) -> str:
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(
        json.dumps({"rows": rows, "separation": sep}, indent=1, default=float) + "\n"
    )
    head = [
        "Autopilot",
        "IAE nominal, ramp / guidance (deg s)",
        "IAE worst corner, ramp / guidance (deg s)",
        "IAE wind case (deg s)",
        "Delay margin (ms)",
        "Adaptation-rate margin (factor on the rates), no divergence / off the position limit",
        "Gust margin (m/s)",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:

        def rate(crit, r=r):
            v = r[f"rate_{crit}_flexible"]
            return (">= " if r[f"rate_{crit}_flexible_open"] else "") + _f(v)

        wind = _f(r["iae_wind"])
        if r["wind_status"] not in ("OK", "n/a"):
            wind += f" ({r['wind_status']})"
        lines.append(
            "| "
            + " | ".join(
                [
                    r["controller"],
                    f"{_f(r['iae_nominal_ramp'])} / {_f(r['iae_nominal_guidance'])}",
                    f"{_f(r['iae_perturbed_ramp'])} / {_f(r['iae_perturbed_guidance'])}",
                    wind,
                    _f(r["delay_ms_flexible"]),
                    f"{rate('divergence')} / {rate('saturation')}",
                    _f(r["gust_m_s_flexible"]),
                ]
            )
            + " |"
        )
    p99 = ["| Autopilot | " + " | ".join(P99.values()) + " |", "|" + "---|" * (len(P99) + 1)]
    for r in rows:
        p99.append("| " + " | ".join([r["controller"], *(_f(r[f"p99_{m}"]) for m in P99)]) + " |")
    values = ", ".join(
        f"{k.removeprefix('Adaptive PID, ')} {_f(v)}" for k, v in sep["values"].items()
    )
    sentence = (
        f"Of these measures the {NAMES.get(sep['measure'], sep['measure'])} separates the "
        f"update laws most: {values} ({100 * sep['spread']:.1f} % apart); no other measure "
        f"separates them by more than {100 * sep['next_spread']:.2f} % (the "
        f"{NAMES.get(sep['next'], sep['next'])})."
    )
    text = (
        "Flexible vehicle. IAE: Tables 3.1 (ramp) and 3.2 (guidance), nominal and worst "
        "corner of section 3.5.2, and the wind case; margins: ch3_wind.toml, 60 s.\n\n"
        + "\n".join(lines)
        + "\n\nDefault Monte Carlo study (1024 dispersed cases), p99:\n\n"
        + "\n".join(p99)
        + "\n\n"
        + sentence
        + "\n"
    )
    (out / "summary.md").write_text(text)
    return text


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", default=str(RESULTS), help="the stored results' folder")
    p.add_argument("--out", default=str(RESULTS / "adaptive_summary"))
    a = p.parse_args()
    rows = collect(Path(a.results))
    print(write(rows, separation(rows), Path(a.out)))
