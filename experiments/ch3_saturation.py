"""Saturation avoidance by the positive mu-modification (thesis section 3.5.6, eq.
3.59-3.73, figs. 3.32-3.36): the perturbed flexible vehicle on a ramp command through
max-Q (configs/runs/ch3_saturation.toml), flown without the modification and with the
controller's actuator model held inside several safe limits (one batched solve for the
safe limits). Deflection command and deflection against the limits, tracking error,
attitude rate, slosh, bending and adapted gains.

Writes ``table.md``/``table.csv`` and the figures under
``experiments/results/ch3_saturation/``.

    python experiments/ch3_saturation.py [--out DIR] [--t-final S]
"""

import time

import matplotlib

matplotlib.use("Agg")
import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _cli import ROOT, parse  # noqa: E402

from jaxfc.config import (  # noqa: E402
    build_closed_loop,
    case_key,
    load_config,  # noqa: E402
)
from jaxfc.sim import (  # noqa: E402
    BatchedSystem,
    Status,  # noqa: E402
    simulate,
)
from jaxfc.studies import (  # noqa: E402
    simulate_config,  # noqa: E402
    with_controller,
    write_table,
)

# Safe (position deg, rate deg/s) limits of the actuator model (the physical ones are 8 deg,
# 10 deg/s), mu, and the rate-gyro noise (deg/s, 1 sigma): the config's mu = 10 and noise
# 0.05 deg/s, and two variants of the 6 deg case that tell why it fails.
SAFE = (
    (7.0, 9.0, 10.0, 0.05),
    (6.0, 8.0, 10.0, 0.05),
    (5.0, 7.0, 10.0, 0.05),
    (6.0, 8.0, 1.0, 0.05),
    (6.0, 8.0, 10.0, 0.0),
)
ZOOM = (45.0, 70.0)


def _label(safe):
    if safe is None:
        return "no modification"
    label = f"safe {safe[0]:g} deg, {safe[1]:g} deg/s"
    if safe[2] != 10.0:
        label += f", mu = {safe[2]:g}"
    if safe[3] != 0.05:
        label += ", no rate noise"
    return label


def fly(base):
    """``{label: (history, metrics, status, safe)}``: the run without the modification and
    the batch of safe limits (same noise: case 0 of the run's seed)."""
    section = base.controller.model_dump(exclude={"saturation_avoidance"})
    plain = with_controller(base, section)
    _, r = simulate_config(plain, save_history=True)
    out = {_label(None): (r.history, r.metrics, int(r.status), float(r.fail_time), None)}
    cfgs = [
        load_config(
            ROOT / "configs/runs/ch3_saturation.toml",
            OVERRIDES
            + [
                f"controller.saturation_avoidance.position_limit_deg={p}",
                f"controller.saturation_avoidance.rate_limit_deg_s={r}",
                f"controller.saturation_avoidance.mu={mu}",
                f"sensors.rate_noise_deg_s={noise}",
            ],
        )
        for p, r, mu, noise in SAFE
    ]
    loops = [build_closed_loop(c) for c in cfgs]
    keys = jax.vmap(lambda i: case_key(base.run.seed, i))(jnp.zeros(len(loops), int))
    run = base.run
    res = eqx.filter_jit(simulate)(
        BatchedSystem.stacked(loops), keys, run.t_final_s, run.dt_s, run.solver, True
    )
    for i, safe in enumerate(SAFE):
        h = {k: (v if k == "t" else v[i]) for k, v in res.history.items()}
        m = {k: v[i] for k, v in res.metrics.items()}
        out[_label(safe)] = (h, m, int(res.status[i]), float(res.fail_time[i]), safe)
    return out


def row(label, h, m, status, fail_time, safe):
    h = {k: np.asarray(v) for k, v in h.items()}
    dt = float(h["t"][1] - h["t"][0])
    flying = h["t"] < fail_time if np.isfinite(fail_time) else np.ones_like(h["t"], bool)
    r = {
        "case": label,
        "status": Status(status).name,
        "peak_deflection_deg": float(np.degrees(m["peak_deflection"])),
        "peak_rate_deg_s": float(np.degrees(m["peak_deflection_rate"])),
        "time_on_position_limit_s": float(m["time_on_position_limit"]),
        "time_on_rate_limit_s": float(m["time_on_rate_limit"]),
        "fail_time_s": fail_time,
        "iae_deg_s": float(np.degrees(m["iae"])),
        "effort_deg_s": float(np.degrees(m["control_effort"])),
    }
    if safe is None:
        r.update(model_ellipse_max=np.nan, time_beyond_safe_s=np.nan)
    else:
        p, q = np.radians(safe[0]), np.radians(safe[1])
        e = (h["safe_deflection"] / p) ** 2 + (h["safe_deflection_rate"] / q) ** 2
        beyond = (np.abs(h["deflection"]) > p) & flying  # a lost case is frozen after
        r.update(model_ellipse_max=float(e.max()), time_beyond_safe_s=float(beyond.sum() * dt))
    return r


def figures(flown, out):
    panels = {
        "deflection": ("Deflection (deg): command dashed, actual solid", None),
        "error": ("Tracking error u_c - theta (deg)", None),
        "rate": ("Measured pitch rate (deg/s)", None),
        "slosh": ("Slosh pendulum angle (deg)", None),
        "bending": ("Bending coordinate q (m)", None),
        "gains": ("Adapted gain norm |Theta|", None),
    }
    colors = dict(
        zip(
            flown,
            ("k", "tab:blue", "tab:orange", "tab:red", "tab:green", "tab:purple"),
            strict=True,
        )
    )
    paths = []
    for window, suffix in ((None, ""), (ZOOM, "_zoom")):
        fig, axes = plt.subplots(len(panels), 1, figsize=(9, 13), sharex=True)
        for label, (h, _, _, fail_time, safe) in flown.items():
            h = {k: np.asarray(v) for k, v in h.items()}
            t, c = h["t"], colors[label]
            # A lost case is frozen from its fail time on: drawn up to there.
            sel = t < fail_time if np.isfinite(fail_time) else np.ones_like(t, bool)
            if window is not None:
                sel &= (t >= window[0]) & (t <= window[1])
            ax = axes[0]
            ax.plot(t[sel], np.degrees(h["deflection_command"][sel]), "--", color=c, lw=0.7)
            ax.plot(t[sel], np.degrees(h["deflection"][sel]), "-", color=c, lw=1.0, label=label)
            if safe is not None:
                for sign in (-1, 1):
                    ax.axhline(sign * safe[0], color=c, lw=0.6, ls=":")
            err = np.degrees(h["command"] - h["theta"])
            axes[1].plot(t[sel], err[sel], color=c, lw=0.8)
            axes[2].plot(t[sel], np.degrees(h["rate_meas"][sel]), color=c, lw=0.6)
            axes[3].plot(t[sel], np.degrees(h["slosh"][sel]), color=c, lw=0.8)
            axes[4].plot(t[sel], h["bending"][sel], color=c, lw=0.8)
            gains = np.stack([h[k] for k in sorted(h) if k.startswith("gain_")])
            axes[5].plot(t[sel], np.linalg.norm(gains, axis=0)[sel], color=c, lw=0.8)
        for sign in (-1, 1):
            axes[0].axhline(sign * 8.0, color="k", lw=0.8)
        for ax, (lab, _) in zip(axes, panels.values(), strict=True):
            ax.set_ylabel(lab, fontsize=7)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        axes[-1].set_xlabel("Flight time (s)")
        axes[0].set_title(
            "Saturation avoidance (positive mu-modification), perturbed flexible vehicle, ramp",
            fontsize=9,
        )
        fig.tight_layout()
        path = out / f"ch3_saturation{suffix}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


if __name__ == "__main__":
    out, OVERRIDES = parse(__doc__, "ch3_saturation")
    out.mkdir(parents=True, exist_ok=True)
    base = load_config(ROOT / "configs/runs/ch3_saturation.toml", OVERRIDES)
    t0 = time.time()
    flown = fly(base)
    rows = [row(label, *v) for label, v in flown.items()]
    cols = {
        "case": "Case",
        "status": "Status",
        "fail_time_s": "Lost at (s)",
        "peak_deflection_deg": "Peak deflection (deg)",
        "peak_rate_deg_s": "Peak rate (deg/s)",
        "time_on_position_limit_s": "On 8 deg limit (s)",
        "time_on_rate_limit_s": "On 10 deg/s limit (s)",
        "time_beyond_safe_s": "Beyond safe position (s)",
        "model_ellipse_max": "max f of model (<= 1)",
        "iae_deg_s": "IAE (deg s)",
        "effort_deg_s": "Effort (deg s)",
    }
    print(write_table(rows, cols, out / "table.md", out / "table.csv"))
    figures(flown, out)
    print(f"wall time {time.time() - t0:.0f} s")
