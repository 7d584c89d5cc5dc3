"""Monte Carlo throughput of jaxfc against the alternatives a user would otherwise pick.

Two closed loops, both the base case of a project study flown by its zero-lag adaptive PID
(second-order limited actuator, 100 Hz sampled noisy sensors, shears and gust; the study's
default step, Heun), thrust dispersed:

* ``flexible``: the default study (``configs/studies/default.toml``): flexible vehicle
  with LOX slosh and the first bending mode, the sensors seeing the mode slopes; also
  flown with the EKF between sensors and autopilot (jaxfc only);
* ``rigid``: the rigid dispersion study (rigid plant with drift).

For each, in the same run (every figure the best of a few passes: other work on the
machine only ever adds time):

* jaxfc: the study's chunk function (one trace; batched, inside-vmapped diffrax solve,
  case-last layout; each chunk sharded over the local devices, every device running the
  same single-device program on its shard) at N = 256 and N = 4096 cases x 100 s (chunks
  of 1024 cases per device);
* the same chunk function as ONE SPMD-partitioned program over the sharded chunk (what
  ``jax.jit`` does with a sharded input; bit for bit different from one device, see
  ``jaxfc/studies/_montecarlo.py``), at N = 256;
* a hand-written ``lax.scan`` Heun integrator of the same JAX vector field, batched the
  same way and sharded over the same devices (the floor for any JAX implementation), at
  N = 256 and N = 4096 (chunks of the same size as jaxfc's);
* a hand-batched NumPy fixed-step Heun integrator (``numpy_reference.py``);
* a per-case SciPy ``solve_ivp`` loop (RK45, max_step = dt, one call per frame).

The NumPy and SciPy paths are timed on shorter horizons and scaled to 100 s (their cost is
linear in the horizon; the JSON says so), and checked to fly the same dynamics as jaxfc.
Prints JSON with cases/s, ratios, compile time and peak memory. Run with
``XLA_FLAGS=--xla_force_host_platform_device_count=2`` to shard over both cores.

Everything in the run, the hand scan included, is compiled with the XLA option jaxfc sets
on import (``jaxfc/xla_setup.py``: loops compiled whole rather than kernel by kernel). A
second, fresh process (``JAXFC_XLA_DEFAULTS=0``) then times jaxfc and the hand scan at
N = 256 on the flexible loop without it, for the option's share.

    python benchmarks/bench_montecarlo.py [--quick] [--loops flexible,rigid]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_simulate import hand_scan  # noqa: E402
from numpy_reference import FlexibleModel, Model, numpy_batched, scipy_per_case  # noqa: E402

from jaxfc import xla_setup  # noqa: E402
from jaxfc.config import parse_config  # noqa: E402
from jaxfc.sim import BatchedSystem, frame_counts  # noqa: E402
from jaxfc.studies import (
    ChunkRunner,  # noqa: E402
    load_study,  # noqa: E402
    with_controller,  # noqa: E402
)
from jaxfc.studies import _dispersion as D  # noqa: E402
from jaxfc.vehicles import PROJECT_CONFIGS  # noqa: E402

STUDIES = {  # study file, the adaptive PID of its controller set
    "flexible": ("default.toml", "Adaptive PID, quadratic"),
    "rigid": ("slv_rigid_dispersion.toml", "Adaptive PID"),
}
CHUNK_PER_DEVICE = 1024  # cases per device per compiled chunk for the N = 4096 figure
REPEATS = 3  # every timing is the best of this many passes (the machine's noise is one-sided)
REPEATS_N256 = 7  # rounds of the interleaved N = 256 comparison


def hand_scan_batch(loop, values, keys, apply, t_final, dt):
    """The hand-written Heun scan of ``bench_simulate.py`` over the batched system."""
    return hand_scan(BatchedSystem(loop, values, apply, values.shape[0]), keys, t_final, dt)


def case_keys(cases):
    """The study's per-case noise keys (seed 0) of ``cases``."""
    return jax.vmap(lambda i: D.case_key(0, i, D.NOISE_STREAM))(cases)


def best_time(fn, repeats=REPEATS):
    """Shortest wall time of ``repeats`` calls of ``fn()``: other work on the machine only
    ever adds time, so the minimum is the estimate of the cost."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def best_times(fns: dict, repeats: int) -> dict:
    """Shortest wall time of each of ``fns`` over ``repeats`` rounds that call them in turn:
    interleaved, every program sees the same spells of a busy machine."""
    times = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: min(t) for name, t in times.items()}


def compiled_runner(cfg, spec, chunk):
    """(jaxfc's chunk runner, compile s): compile = first call minus the best call."""
    runner = ChunkRunner(cfg, spec, chunk, seed=0)
    t0 = time.perf_counter()
    runner.run(np.arange(chunk))
    first = time.perf_counter() - t0
    return runner, first - best_time(lambda: runner.run(np.arange(chunk, 2 * chunk)), 2)


def new_cases_pass(runner, n_total):
    """One pass of the runner over ``n_total`` cases in its chunks, new cases every call."""
    start = iter(range(2, 10**6))

    def one_pass():
        k = next(start) * n_total
        for j in range(0, n_total, runner.chunk_size):
            runner.run(np.arange(k + j, k + j + runner.chunk_size))

    return one_pass


def ekf_config(cfg):
    """``cfg`` with the EKF instead of the sensor blend (as ``tests/test_ekf_loop.py``)."""
    ekf = cfg.to_dict()
    ekf["estimator"] = {
        "kind": "ekf",
        "process_noise_si": [0.0, 0.002, 0.0, 0.002, 0.0, 0.02],
        "initial_std_si": [0.001] * 6,
    }
    ekf["filter"] = {"kind": "none"}
    return parse_config(ekf, source="flexible+ekf")


def measure(name: str, quick: bool) -> dict:
    study_file, label = STUDIES[name]
    study, base, controllers = load_study(PROJECT_CONFIGS / "studies" / study_file)
    cfg = with_controller(base, controllers[label], save_history=False)
    spec = D.DispersionSpec(("thrust",), (D.Uniform(-0.1, 0.1),), None)
    dt, tf = cfg.run.dt_s, cfg.run.t_final_s
    out = {
        "study": study_file,
        "controller": label,
        "plant": cfg.vehicle.plant,
        "t_final_s": tf,
        "dt_s": dt,
    }

    # N = 256: jaxfc, the same chunk function as one SPMD program, the hand scan.
    runner, compile_s = compiled_runner(cfg, spec, 256)
    traces = runner.traces  # the SPMD program below traces the chunk function once more
    cases = jnp.arange(256)
    spmd = jax.jit(runner._chunk)
    on_devices = jax.device_put(np.arange(256, dtype=np.int32), runner.sharding)
    jax.block_until_ready(spmd(runner.loop, on_devices))
    values = jax.device_put(runner.values(cases), runner.sharding)
    keys = jax.device_put(case_keys(cases), runner.sharding)
    scan_fn = eqx.filter_jit(lambda loop, v, k: hand_scan_batch(loop, v, k, spec.apply, tf, dt))
    iae_scan = jax.block_until_ready(scan_fn(runner.loop, values, keys))
    t = best_times(
        {
            "jaxfc": new_cases_pass(runner, 256),
            "spmd": lambda: jax.block_until_ready(spmd(runner.loop, on_devices)),
            "scan": lambda: jax.block_until_ready(scan_fn(runner.loop, values, keys)),
        },
        REPEATS_N256,
    )
    out["jaxfc"] = {
        "compile_s": round(compile_s, 2),
        "cases_per_s_N256": round(256 / t["jaxfc"], 1),
    }
    out["jaxfc_one_spmd_program"] = {"cases_per_s_N256": round(256 / t["spmd"], 1)}
    out["hand_lax_scan"] = {"cases_per_s_N256": round(256 / t["scan"], 1)}

    if not quick:  # N = 4 096, jaxfc and the hand scan on the same cases in the same chunks
        big_chunk = CHUNK_PER_DEVICE * jax.local_device_count()
        big, _ = compiled_runner(cfg, spec, big_chunk)
        big_cases = [jnp.arange(k, k + big_chunk) for k in range(0, 4096, big_chunk)]
        big_in = [jax.device_put((big.values(c), case_keys(c)), big.sharding) for c in big_cases]
        jax.block_until_ready(scan_fn(runner.loop, *big_in[0]))
        t = best_times(
            {
                "jaxfc": new_cases_pass(big, 4096),
                "scan": lambda: [jax.block_until_ready(scan_fn(runner.loop, *vk)) for vk in big_in],
            },
            2,
        )
        out["jaxfc"].update(
            {
                "chunk_size_N4096": big_chunk,
                "N4096_seconds": round(t["jaxfc"], 2),
                "cases_per_s_N4096": round(4096 / t["jaxfc"], 1),
            }
        )
        out["hand_lax_scan"]["cases_per_s_N4096"] = round(4096 / t["scan"], 1)
        if name == "flexible":
            ekf, c_ekf = compiled_runner(ekf_config(cfg), spec, big_chunk)
            total_ekf = best_time(new_cases_pass(ekf, 4096), 1)
            out["jaxfc_with_ekf"] = {
                "compile_s": round(c_ekf, 2),
                "N4096_seconds": round(total_ekf, 2),
                "cases_per_s_N4096": round(4096 / total_ekf, 1),
            }
    out["jaxfc"]["compiles_per_runner"] = traces

    model = (FlexibleModel if cfg.vehicle.plant == "flexible" else Model)(runner.loop)
    frames = frame_counts(tf, dt, model.period)[0]
    noise = np.asarray(jax.vmap(lambda k: jax.random.normal(k, (frames, 2)))(keys))
    thrust = 1.0 + np.asarray(values)[:, 0]
    h_np = 2.0 if quick else 10.0
    iae_np = numpy_batched(model, thrust, noise, h_np, dt)
    t_np = best_time(lambda: numpy_batched(model, thrust, noise, h_np, dt), 2) * tf / h_np
    out["numpy_batched"] = {"horizon_timed_s": h_np, "cases_per_s_N256": round(256 / t_np, 2)}

    h_sp = 0.5 if quick else 2.0
    t_sp = best_time(lambda: scipy_per_case(model, float(thrust[0]), noise[0], h_sp, dt))
    t_sp *= tf / h_sp
    out["scipy_solve_ivp_per_case"] = {"horizon_timed_s": h_sp, "cases_per_s": round(1.0 / t_sp, 4)}

    # Same dynamics: jaxfc's IAE over the NumPy horizon equals the NumPy integrator's.
    short = ChunkRunner(
        with_controller(cfg, controllers[label], t_final_s=h_np, save_history=False),
        spec,
        8,
        0,
        devices=jax.local_devices()[:1],
    )
    iae_short = short.run(np.arange(8))[0]["iae"]
    out["check_same_dynamics_max_rel_iae_difference_numpy"] = float(
        np.max(np.abs(iae_short - iae_np[:8]) / np.abs(iae_np[:8]))
    )
    metrics, status, _ = runner.run(np.arange(256))[:3]
    flown = status == 0  # the hand scan has no divergence check: compare the cases that flew
    ref = metrics["iae"][flown]
    out["check_same_dynamics_max_rel_iae_difference_hand_scan"] = float(
        np.max(np.abs(np.asarray(iae_scan)[flown] - ref) / np.abs(ref))
    )
    out["cases_flagged_diverged_of_256"] = int(np.sum(~flown))

    j = out["jaxfc"]["cases_per_s_N256"]
    out["ratios"] = {
        "jaxfc_over_numpy_batched": round(j / out["numpy_batched"]["cases_per_s_N256"], 1),
        "jaxfc_over_scipy_per_case": round(j / out["scipy_solve_ivp_per_case"]["cases_per_s"], 0),
        "jaxfc_time_over_hand_scan_time": round(out["hand_lax_scan"]["cases_per_s_N256"] / j, 2),
        **(
            {}
            if quick
            else {
                "jaxfc_time_over_hand_scan_time_N4096": round(
                    out["hand_lax_scan"]["cases_per_s_N4096"] / out["jaxfc"]["cases_per_s_N4096"],
                    2,
                )
            }
        ),
        "jaxfc_over_one_spmd_program": round(
            j / out["jaxfc_one_spmd_program"]["cases_per_s_N256"], 2
        ),
    }
    return out


def without_xla_option() -> dict:
    """jaxfc and the hand scan at N = 256 on the flexible loop in a fresh process without
    jaxfc's XLA option (``JAXFC_XLA_DEFAULTS=0``, see ``jaxfc/xla_setup.py``)."""
    flags = xla_setup.without_option(os.environ.get("XLA_FLAGS", ""))
    env = dict(os.environ, JAXFC_XLA_DEFAULTS="0", XLA_FLAGS=flags)
    cmd = [sys.executable, __file__, "--quick", "--loops", "flexible", "--no-compare"]
    run = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    flex = json.loads(run.stdout)["flexible"]
    return {
        "xla_flags": flex["xla_flags"],
        "jaxfc_cases_per_s_N256": flex["jaxfc"]["cases_per_s_N256"],
        "hand_lax_scan_cases_per_s_N256": flex["hand_lax_scan"]["cases_per_s_N256"],
        "jaxfc_time_over_hand_scan_time": flex["ratios"]["jaxfc_time_over_hand_scan_time"],
    }


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true", help="N = 256 only, short alternatives")
    p.add_argument("--loops", default="flexible,rigid", help="comma list of flexible, rigid")
    p.add_argument(
        "--no-compare", action="store_true", help="skip the run without jaxfc's XLA option"
    )
    a = p.parse_args()
    out = {"devices": [str(d) for d in jax.local_devices()]}
    out["xla_flags"] = os.environ.get("XLA_FLAGS", "")
    for name in a.loops.split(","):
        if name not in STUDIES:
            p.error(f"--loops: unknown closed loop {name!r}; choose from {sorted(STUDIES)}")
        out[name] = measure(name, a.quick)
        out[name]["xla_flags"] = out["xla_flags"]
    out["peak_rss_GB"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 2)
    if not a.no_compare:
        out["flexible_without_jaxfc_xla_option"] = without_xla_option()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
