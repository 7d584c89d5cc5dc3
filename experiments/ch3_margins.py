"""Frozen-time classical margins and closed-loop stability over the flight: the rigid design
model, the flexible vehicle (slosh + first bending mode, sensors seeing the mode slopes)
as sensed directly, and the flexible vehicle with the chapter-3 slope-blending filter
(configs/runs/ch3_design.toml), for the chapter-2 gain-scheduled PID and zero-lag adaptive
PID (adapted gains frozen at their design point). The loops are linearised with
``jax.jacfwd`` and broken at the actuator command.

Writes ``margins.md/.csv`` and ``margins.png`` (margins over flight time),
``corners.md/.csv`` and ``stability.png`` (the largest closed-loop real part over the 128
perturbation corners of section 3.5.2, with and without the blend), and
``blend_ratio.md/.csv`` (how large an error in the sensor-slope ratio the blend tolerates).

    python experiments/ch3_margins.py [--out DIR]
"""

import time

import matplotlib

matplotlib.use("Agg")
import equinox as eqx  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _cli import ROOT, parse  # noqa: E402

from jaxfc.analysis import closed_loop_poles, loop_margins, perturbed_loop_matrices  # noqa: E402
from jaxfc.components import slope_blending_filter  # noqa: E402
from jaxfc.config import (
    build_closed_loop,  # noqa: E402
    load_config,  # noqa: E402
)
from jaxfc.studies import (
    SECTION_3_5_2_RANGES,
    corner_values,
    load_controllers,
    with_controller,
    write_table,
)
from jaxfc.vehicles import perturb  # noqa: E402

TIMES = np.arange(5.0, 100.1, 5.0)
FREQS = np.logspace(-2, 2.5, 6000)
CONTROLLERS = ("gain_scheduled_pid", "adaptive_pid")
# Plant model and sensing -> overrides of the chapter-3 design config.
SENSING = {
    "rigid design model": ["vehicle.plant=simplified", "filter.kind=none"],
    "flexible, direct": ["filter.kind=none"],
    "flexible, slope blending": [],
}
RANGES = SECTION_3_5_2_RANGES  # the sensed slopes doubled or sign-reversed
RATIO_ERRORS = (-0.2, -0.1, -0.05, -0.02, 0.0, 0.02, 0.05, 0.1, 0.2)


def margin_rows(table):
    rows = []
    for sensing, over in SENSING.items():
        base = load_config(ROOT / "configs/runs/ch3_design.toml", over)
        for key in CONTROLLERS:
            label, section = table[key]
            loop = build_closed_loop(with_controller(base, section))
            for t in TIMES:
                m = loop_margins(loop, float(t), FREQS)
                rows.append(
                    {
                        "sensing": sensing,
                        "controller": label,
                        "t_s": float(t),
                        "lower_gm_db": m.lower_gain_margin_db,
                        "upper_gm_db": m.upper_gain_margin_db,
                        "upper_gm_rad_s": m.upper_gain_frequency,
                        "phase_margin_deg": m.phase_margin_deg,
                        "crossover_rad_s": m.crossover_frequency,
                    }
                )
    return rows


def corner_rows(table):
    corners = corner_values(RANGES)
    rows = []
    for key in CONTROLLERS:
        label, section = table[key]
        for sensing in ("flexible, direct", "flexible, slope blending"):
            base = load_config(ROOT / "configs/runs/ch3_design.toml", SENSING[sensing])
            loop = build_closed_loop(with_controller(base, section))
            nominal = loop.plant.vehicle
            vehicles = [perturb(nominal, **c) for c in corners]
            for t, mats in zip(TIMES, perturbed_loop_matrices(loop, vehicles, TIMES), strict=True):
                worst = np.max(np.real(closed_loop_poles(*mats)), axis=-1)
                i = int(np.argmax(worst))
                rows.append(
                    {
                        "controller": label,
                        "sensing": sensing,
                        "t_s": float(t),
                        "worst_real": float(worst[i]),
                        "unstable": int(np.sum(worst >= 0.0)),
                        "worst_corner": ", ".join(f"{k} {v:+g}" for k, v in corners[i].items()),
                    }
                )
    return rows


def ratio_rows(table):
    """Blend designed for a wrong rate-sensor slope: the largest closed-loop real part over
    the flight and the sensed-slope corners (+100 %, reversed, nominal)."""
    label, section = table["adaptive_pid"]
    cfg = with_controller(load_config(ROOT / "configs/runs/ch3_design.toml"), section)
    loop = build_closed_loop(cfg)
    nominal = loop.plant.vehicle
    vehicles = [perturb(nominal, sensor_slope=s) for s in (-2.0, 0.0, 1.0)]
    knots = np.asarray(loop.sensor_filter.blend.knots)
    f = cfg.filter
    rows = []
    for err in RATIO_ERRORS:
        filt = slope_blending_filter(nominal, knots, f.rate_lag_s, f.crossover_rad_s, err)
        wrong = eqx.tree_at(lambda lp: lp.sensor_filter, loop, filt)
        worst = max(
            float(np.max(np.real(closed_loop_poles(*m))))
            for m in perturbed_loop_matrices(wrong, vehicles, TIMES)
        )
        rows.append({"controller": label, "ratio_error": err, "worst_real": worst})
    return rows


def plot_margins(rows, table, path):
    fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    styles = {"rigid design model": ":", "flexible, direct": "--", "flexible, slope blending": "-"}
    for sensing, style in styles.items():
        for key, color in zip(CONTROLLERS, ("tab:blue", "tab:red"), strict=True):
            label = table[key][0]
            r = [x for x in rows if x["sensing"] == sensing and x["controller"] == label]
            for ax, k in zip(axes, ("lower_gm_db", "upper_gm_db", "phase_margin_deg"), strict=True):
                ax.plot(
                    [x["t_s"] for x in r],
                    [x[k] for x in r],
                    style,
                    color=color,
                    label=f"{label}, {sensing}",
                )
    for ax, lab, req in zip(
        axes,
        ("Lower (gain-reduction) margin (dB)", "Upper gain margin (dB)", "Phase margin (deg)"),
        (-6.0, 6.0, 30.0),
        strict=True,
    ):
        ax.axhline(req, color="k", lw=0.8, alpha=0.6)
        ax.set_ylabel(lab, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6, ncol=2)
    axes[-1].set_xlabel("Flight time (s)")
    axes[0].set_title("Frozen-time margins (black: requirement -6 dB / +6 dB / 30 deg)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot_stability(rows, path):
    fig, ax = plt.subplots(figsize=(8, 4))
    for (label, sensing), style in zip(
        sorted({(r["controller"], r["sensing"]) for r in rows}), ("--", "-", "--", "-"), strict=True
    ):
        r = [x for x in rows if x["controller"] == label and x["sensing"] == sensing]
        ax.plot(
            [x["t_s"] for x in r], [x["worst_real"] for x in r], style, label=f"{label}, {sensing}"
        )
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_yscale("symlog", linthresh=0.05)
    ax.set_xlabel("Flight time (s)")
    ax.set_ylabel("max Re(closed-loop pole) over 128 corners (1/s)", fontsize=8)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    out, _ = parse(__doc__, "ch3_margins")
    out.mkdir(parents=True, exist_ok=True)
    table = load_controllers(ROOT / "configs/controllers/chapter2.toml", keyed=True)
    t0 = time.time()
    rows = margin_rows(table)
    cols = {
        "sensing": "Plant, sensing",
        "controller": "Scheme",
        "t_s": "t (s)",
        "lower_gm_db": "Lower GM (dB)",
        "upper_gm_db": "Upper GM (dB)",
        "upper_gm_rad_s": "at (rad/s)",
        "phase_margin_deg": "PM (deg)",
        "crossover_rad_s": "Crossover (rad/s)",
    }
    write_table(rows, cols, out / "margins.md", out / "margins.csv")
    plot_margins(rows, table, out / "margins.png")
    crows = corner_rows(table)
    ccols = {
        "controller": "Scheme",
        "sensing": "Sensing",
        "t_s": "t (s)",
        "worst_real": "max Re pole (1/s)",
        "unstable": "unstable corners (of 128)",
        "worst_corner": "worst corner",
    }
    write_table(crows, ccols, out / "corners.md", out / "corners.csv")
    plot_stability(crows, out / "stability.png")
    rrows = ratio_rows(table)
    rcols = {
        "controller": "Scheme",
        "ratio_error": "error in sigma_r",
        "worst_real": "max Re pole (1/s)",
    }
    write_table(rrows, rcols, out / "blend_ratio.md", out / "blend_ratio.csv")
    print(f"wall time {time.time() - t0:.0f} s")
    for sensing in SENSING:
        for key in CONTROLLERS:
            label = table[key][0]
            r = [x for x in rows if x["sensing"] == sensing and x["controller"] == label]
            print(
                f"{sensing:26s} {label:20s} worst over the flight: lower GM "
                f"{max(x['lower_gm_db'] for x in r):6.2f} dB, upper GM "
                f"{min(x['upper_gm_db'] for x in r):6.2f} dB, PM "
                f"{min(x['phase_margin_deg'] for x in r):6.2f} deg"
            )
    for key in CONTROLLERS:
        label = table[key][0]
        for sensing in ("flexible, direct", "flexible, slope blending"):
            r = [x for x in crows if x["controller"] == label and x["sensing"] == sensing]
            print(
                f"corners {label:20s} {sensing:26s} max Re pole over flight and corners "
                f"{max(x['worst_real'] for x in r):+.4f} 1/s, unstable (corner, time) pairs "
                f"{sum(x['unstable'] for x in r)}"
            )
    print((out / "blend_ratio.md").read_text())
