"""Approach-and-landing runs: a batch of landing loops flown as one solve, and the
Table 4.2 quantities of a case."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import numpy as np

from ..config._landing import LandingConfig
from ..loops._landing import LandingLoop
from ..sim._simulate import BatchedSystem, simulate
from ..sim._system import Status

DEG = np.pi / 180.0

# --------------------------------------------------------------------------------------
# Runs and metrics
# --------------------------------------------------------------------------------------


def run_cases(cfg: LandingConfig, loops: list[LandingLoop], t_final: float | None = None):
    """Fly ``loops`` (same structure: same controller kind) as ONE batched solve.

    Returns the :class:`~jaxfc.sim.SimulationResult` with a leading case axis and
    per-frame histories.
    """
    t_final = cfg.scenario.t_final_s if t_final is None else t_final
    batch = BatchedSystem.stacked(loops)
    keys = jax.random.split(jax.random.PRNGKey(0), len(loops))
    return _fly(batch, keys, float(t_final), float(cfg.scenario.dt_s))


@eqx.filter_jit
def _fly(batch, keys, t_final: float, dt: float):
    # One compilation per batch structure (controller kind, batch size, horizon, step).
    return simulate(batch, keys, t_final, dt, "heun", save_history=True)


def _steady_windows(times: np.ndarray, command: np.ndarray, settle: float) -> np.ndarray:
    """Frames where the command has been constant for at least ``settle`` seconds."""
    changing = np.abs(np.gradient(command, times)) > 1e-9
    last_change = np.maximum.accumulate(np.where(changing, times, -np.inf))
    return (~changing) & (times - last_change >= settle) & (times - times[0] >= settle)


def table_metrics(cfg: LandingConfig, result, index: int | None = None) -> dict[str, Any]:
    """Table 4.2 quantities of one case (degrees, seconds) and its verdict.

    The maximum alpha error, the times on the limits and the peak surface rate are the
    loop's metrics (:data:`LANDING_METRICS`); the rest is read off the per-frame history.

    Args:
        cfg: the config (settling time, surface limits are read from the loop's run).
        result: a :class:`~jaxfc.sim.SimulationResult` (batched: give ``index``).
        index: the case in a batched result.
    """

    def pick(a):
        a = np.asarray(a)
        return a if index is None else a[index]

    h = {k: pick(v) if k != "t" else np.asarray(v) for k, v in result.history.items()}
    status = Status(int(pick(result.status)))
    fail_time = float(pick(result.fail_time))
    ok = status == Status.OK
    t = h["t"]
    flown = t <= (fail_time if not ok else np.inf)
    steady = _steady_windows(t, h["phi_command"], cfg.limits.steady_bank_settle_s) & flown
    e_phi = np.abs(h["phi_command"] - h["phi"])
    elevons = h["surfaces"][:, :2]
    rudder = h["surfaces"][:, 2]

    def signed_peak(x):
        x = x[flown].reshape(-1)
        return float(np.degrees(x[np.argmax(np.abs(x))])) if x.size else float("nan")

    metrics = {name: float(pick(v)) for name, v in result.metrics.items()}
    out = {
        "passed": bool(ok),
        "status": status.reason,
        "fail_time_s": fail_time,
        "max_alpha_error_deg": float(np.degrees(metrics["peak_alpha_error"])),
        "steady_bank_error_deg": (
            float(np.degrees(e_phi[steady].max())) if steady.any() else float("nan")
        ),
        "max_beta_deg": float(np.degrees(np.abs(h["beta"][flown]).max())),
        "max_elevon_deg": signed_peak(elevons),
        "max_rudder_deg": signed_peak(rudder),
        "time_on_position_limit_s": metrics["time_on_position_limit"],
        "time_on_rate_limit_s": metrics["time_on_rate_limit"],
        "peak_surface_rate_deg_s": float(np.degrees(metrics["peak_surface_rate"])),
        "final_altitude_m": float(h["altitude"][flown][-1]),
        "final_airspeed_m_s": float(h["airspeed"][flown][-1]),
    }
    out["remark"] = _remark(out, ok, status, fail_time, h, flown, cfg)
    return out


def _remark(out, ok, status, fail_time, h, flown, cfg) -> str:
    if not ok:
        last = np.flatnonzero(flown)[-1]
        what = {
            "alpha error": abs(h["alpha_command"][last] - h["alpha"][last])
            / (cfg.limits.max_alpha_error_deg * DEG),
            "bank error": abs(h["phi_command"][last] - h["phi"][last])
            / (cfg.limits.max_bank_error_deg * DEG),
            "sideslip": abs(h["beta"][last]) / (cfg.limits.max_beta_deg * DEG),
        }
        worst = max(what, key=what.get)
        detail = worst if status == Status.ATTITUDE_ERROR_EXCEEDED else status.reason
        return f"failed at {fail_time:.2f} s: {detail} (loss of control)"
    if out["final_altitude_m"] < 0.0:
        return "flew below ground level (the open-loop guidance does not re-plan)"
    if out["time_on_position_limit_s"] > 0.0:
        return f"control saturated ({out['time_on_position_limit_s']:.2f} s on position limits)"
    if out["time_on_rate_limit_s"] > 0.0:
        return f"rate limited ({out['time_on_rate_limit_s']:.2f} s on rate limits)"
    return "normal"
