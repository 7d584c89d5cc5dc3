"""Cost of jaxfc's simulator against the other ways a JAX user would integrate the loop.

All paths fly the same closed loop (the default study's base case: flexible launch
vehicle with slosh and bending, actuator, 100 Hz sampled noisy sensors, zero-lag adaptive
PID, shears and gust; 100 s at the study's step, Heun), for a batch of cases:

* ``jaxfc``: :func:`jaxfc.sim.simulate` on a :class:`~jaxfc.sim.BatchedSystem`
  (one fixed-step ``diffrax.diffeqsolve`` per autopilot frame over the batched state, the
  per-case vector field vmapped inside, case-last layout, running maxima at every step and
  divergence checks at every frame);
* ``vmap_around_simulate``: ``jax.vmap`` of the single-case simulator over the cases
  (solver bookkeeping batched too);
* ``hand_scan``: a bare ``lax.scan`` of Heun steps with the same sample-and-hold, no
  running maxima and no status checks: the floor for any JAX implementation.

Prints JSON: compile and run times, cases/s, and each alternative's time over jaxfc's
(above 1 = jaxfc is faster).

    python benchmarks/bench_simulate.py [--batch 256] [--t-final 100]
"""

import argparse
import json
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxfc.sim import BatchedSystem, frame_counts, simulate
from jaxfc.studies import ChunkRunner, load_study, with_controller
from jaxfc.studies import _dispersion as D
from jaxfc.vehicles import PROJECT_CONFIGS


def hand_scan(system, key, t_final, dt):
    """Heun with the measurement held per frame: the same numerics, none of the extras
    (no diffrax, no running maxima, no status checks). ``system`` is one closed loop or a
    :class:`~jaxfc.sim.BatchedSystem` (then ``key`` holds one key per case), laid out
    case-last as jaxfc's simulator lays it out. Returns the IAE metric."""
    if isinstance(system, BatchedSystem):
        system = system.case_last()
    frames, steps = frame_counts(t_final, dt, system.sample_period)
    noise = system.sample_noise(key, frames)

    def frame(y, inputs):
        k, n = inputs
        t0 = k * system.sample_period
        meas = system.measure(t0, y, n)

        def step(y, i):
            t = t0 + i * dt
            k1 = system.vector_field(t, y, meas)
            y1 = jax.tree_util.tree_map(lambda a, b: a + dt * b, y, k1)
            k2 = system.vector_field(t + dt, y1, meas)
            return jax.tree_util.tree_map(lambda a, b, c: a + 0.5 * dt * (b + c), y, k1, k2), None

        return jax.lax.scan(step, y, jnp.arange(steps, dtype=float))[0], None

    y, _ = jax.lax.scan(frame, system.init(), (jnp.arange(frames, dtype=float), noise))
    return y["metrics"][0]


def timed(fn, *args):
    """(first call s, best of two further calls s, output)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(2):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return first - best, best, np.asarray(out)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--t-final", type=float, default=100.0)
    a = p.parse_args()
    study, base, controllers = load_study(PROJECT_CONFIGS / "studies" / "default.toml")
    cfg = with_controller(
        base, controllers["Adaptive PID, quadratic"], save_history=False, t_final_s=a.t_final
    )
    spec = D.DispersionSpec(("thrust",), (D.Uniform(-0.1, 0.1),), None)
    n, dt, tf = a.batch, cfg.run.dt_s, cfg.run.t_final_s
    runner = ChunkRunner(cfg, spec, n, 0, devices=jax.local_devices()[:1])
    cases = jnp.arange(n)
    values = runner.values(cases)
    keys = jax.vmap(lambda i: D.case_key(0, i, D.NOISE_STREAM))(cases)

    def batched(loop, v):
        return BatchedSystem(loop, v, spec.apply, n)

    paths = {
        "jaxfc": lambda lp, v, k: simulate(batched(lp, v), k, tf, dt).metrics["iae"],
        "vmap_around_simulate": lambda lp, v, k: jax.vmap(
            lambda vi, ki: simulate(spec.apply(lp, vi), ki, tf, dt).metrics["iae"]
        )(v, k),
        "hand_scan": lambda lp, v, k: hand_scan(batched(lp, v), k, tf, dt),
    }
    out = {
        "closed_loop": "flexible SLV, sensor blend, actuator, adaptive PID, wind",
        "batch": n,
        "t_final_s": tf,
        "dt_s": dt,
        "devices": [str(d) for d in jax.local_devices()[:1]],
    }
    iae = {}
    for name, fn in paths.items():
        c, r, iae[name] = timed(eqx.filter_jit(fn), runner.loop, values, keys)
        out[name] = {"compile_s": round(c, 2), "run_s": round(r, 3), "cases_per_s": round(n / r, 1)}
    ok = np.isfinite(iae["hand_scan"])  # diverging cases go non-finite without the checks
    for name in paths:
        if name != "jaxfc":
            out[name]["time_over_jaxfc"] = round(
                out["jaxfc"]["cases_per_s"] / out[name]["cases_per_s"], 2
            )
            out[name]["max_rel_iae_difference"] = float(
                np.max(np.abs(iae[name][ok] - iae["jaxfc"][ok]) / np.abs(iae["jaxfc"][ok]))
            )
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
