"""What the chapter-3 experiments share: the controller set, the perturbation corners of
section 3.5.2, splitting a batched history into cases, and the flexible-vehicle figures
(attitude error, deflection, rate, slosh, bending, adapted gains; thesis figs. 3.5-3.31).
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _cli import ROOT  # noqa: E402

from jaxfc.studies import SECTION_3_5_2_RANGES  # noqa: E402

CONTROLLERS = ROOT / "configs" / "controllers" / "chapter3.toml"

RANGES = SECTION_3_5_2_RANGES  # the 128 corners of section 3.5.2

# Signal name -> (axis label, SI history -> plotted values).
PANELS = {
    "attitude": ("Attitude theta (deg)", lambda h: np.degrees(h["theta"])),
    "error": ("Tracking error u_c - theta (deg)", lambda h: np.degrees(h["command"] - h["theta"])),
    "deflection": ("Engine deflection (deg)", lambda h: np.degrees(h["deflection"])),
    "rate": ("Measured pitch rate (deg/s)", lambda h: np.degrees(h["rate_meas"])),
    "alpha": ("Angle of attack (deg)", lambda h: np.degrees(h["alpha"])),
    "slosh": ("Slosh pendulum angle tau (deg)", lambda h: np.degrees(h["slosh"])),
    "bending": ("Bending coordinate q (m)", lambda h: h["bending"]),
    "gains": ("Adapted gain norm |Theta|", lambda h: _gain_norm(h)),
}


def _gain_norm(h):
    keys = sorted(k for k in h if k.startswith("gain_"))
    if not keys:
        return None  # a gain-scheduled autopilot adapts nothing
    return np.linalg.norm(np.stack([h[k] for k in keys]), axis=0)


def split_cases(history: dict, n: int) -> list[dict]:
    """A batched history (per-case signals ``(n, frames)``, shared ``t``) as ``n`` dicts."""
    h = {k: np.asarray(v) for k, v in history.items()}
    return [{k: (v if k == "t" else v[i]) for k, v in h.items()} for i in range(n)]


def corner_label(corner: dict) -> str:
    """``thrust +0.1, aero +0.3, ...`` for the non-zero entries."""
    return ", ".join(f"{k} {v:+g}" for k, v in corner.items() if v != 0.0) or "nominal"


def overlay_figures(
    histories: dict[str, dict], out_dir, prefix: str, title: str, panels=PANELS, window=None
) -> list:
    """One PNG per signal, every controller overlaid; ``window = (t0, t1)`` adds a zoomed
    copy (``<prefix>_<signal>_zoom.png``). Returns the paths written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for key, (label, fn) in panels.items():
        for zoom in (False, True) if window else (False,):
            fig, ax = plt.subplots(figsize=(8, 3.6))
            lows, highs = [], []
            for name, h in histories.items():
                y = fn(h)
                if y is None:
                    continue
                ax.plot(h["t"], y, lw=0.8, label=name)
                if zoom:
                    m = (h["t"] >= window[0]) & (h["t"] <= window[1]) & np.isfinite(y)
                    if m.any():
                        lows.append(y[m].min())
                        highs.append(y[m].max())
            if zoom:
                ax.set_xlim(*window)
                if lows:
                    pad = 0.05 * (max(highs) - min(lows)) or 1e-9
                    ax.set_ylim(min(lows) - pad, max(highs) + pad)
            ax.set_xlabel("Flight time (s)")
            ax.set_ylabel(label, fontsize=9)
            ax.set_title(f"{title}: {label}", fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
            fig.tight_layout()
            path = out_dir / f"{prefix}_{key}{'_zoom' if zoom else ''}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            paths.append(path)
    return paths
