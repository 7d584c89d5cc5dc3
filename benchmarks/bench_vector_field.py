"""Where the time of a batched step goes: the batched closed-loop vector field alone, in
the two batch layouts, and the vehicle's shared frozen-time coefficients, with the table
lookup jaxfc uses against ``jnp.interp``.

* ``case_first`` / ``case_last``: ns per case per evaluation of the vmapped vector field
  with the case axis first (``jax.vmap``'s default, what a user gets by vmapping the
  per-case code) or last (what :func:`jaxfc.sim.simulate` integrates in);
* ``shared_coefficients``: one unbatched evaluation of the vehicle's coefficients at a
  time ``t`` (rigid ``coefficients`` or flexible ``flexible_coefficients``), with
  :class:`jaxfc.sim.Schedule`'s hat-weighted lookup of all time tables at once (what
  jaxfc does), with one such lookup per time table, and with ``jnp.interp`` (a
  binary-search while loop per table).

Closed loops: the default study's base case (flexible vehicle, slosh, bending, wind,
noise) and the rigid dispersion study's, each with the adaptive PID. Prints JSON.

    python benchmarks/bench_vector_field.py [--batch 512]
"""

import argparse
import json
import time

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxfc.config import build_closed_loop
from jaxfc.sim import BatchedSystem, Schedule
from jaxfc.studies import _dispersion as D
from jaxfc.studies import load_study, with_controller
from jaxfc.vehicles import PROJECT_CONFIGS, LaunchVehicle

STEPS = 2_000
REPEATS = 5


def best_time(fn, *args):
    """Minimum wall time over a few calls (after the compiling one)."""
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def euler(system, meas):
    """``STEPS`` tiny Euler steps of the batched vector field (the cost of the field)."""

    def step(y, t):
        d = system.vector_field(t, y, meas)
        return jax.tree_util.tree_map(lambda a, b: a + 1e-5 * b, y, d), None

    return jax.lax.scan(step, system.init(), 10.0 + jnp.arange(STEPS) * 1e-2)[0]


def coefficients(vehicle, flexible):
    def step(c, t):
        co = vehicle.flexible_coefficients(t) if flexible else vehicle.coefficients(t)
        return c + sum(jax.tree_util.tree_leaves(co)), None

    return jax.lax.scan(step, 0.0, 10.0 + jnp.arange(STEPS) * 1e-2)[0]


def _interp_lookup(self, x):
    if self.values.ndim == 1:
        return jnp.interp(x, self.knots, self.values)
    # one jnp.interp per column, as a user would write it
    return jax.vmap(lambda v: jnp.interp(x, self.knots, v), in_axes=-1, out_axes=-1)(self.values)


def _per_table_time_values(self, t):
    return {name: self.table(name)(t) for name in self.time_columns}


def measure(label, study_file, controller, n):
    _, base, controllers = load_study(PROJECT_CONFIGS / "studies" / study_file)
    loop = build_closed_loop(with_controller(base, controllers[controller]))
    spec = D.DispersionSpec(("thrust",), (D.Uniform(-0.1, 0.1),), None)
    first = BatchedSystem(loop, jnp.linspace(-0.1, 0.1, n)[:, None], spec.apply, n)
    last = first.case_last()
    t_first = best_time(eqx.filter_jit(euler), first, jnp.zeros((n, 2)))
    t_last = best_time(eqx.filter_jit(euler), last, jnp.zeros((2, n)))
    flexible = base.vehicle.plant == "flexible"
    vehicle = loop.plant.vehicle
    t_fused = best_time(eqx.filter_jit(lambda v: coefficients(v, flexible)), vehicle)
    fused_call = Schedule.__call__
    Schedule.__call__ = _interp_lookup  # the alternative: jnp.interp's binary search
    try:
        t_interp = best_time(eqx.filter_jit(lambda v: coefficients(v, flexible)), vehicle)
    finally:
        Schedule.__call__ = fused_call
    grouped = LaunchVehicle.time_values
    LaunchVehicle.time_values = _per_table_time_values  # one lookup per time table
    try:
        t_per_table = best_time(eqx.filter_jit(lambda v: coefficients(v, flexible)), vehicle)
    finally:
        LaunchVehicle.time_values = grouped
    per = lambda t: round(t / (n * STEPS) * 1e9, 1)  # noqa: E731
    return {
        "closed_loop": label,
        "ns_per_case_evaluation": {
            "case_first": per(t_first),
            "case_last": per(t_last),
            "ratio_first_over_last": round(t_first / t_last, 2),
        },
        "bound_cases_x_100s_per_s_heun_1ms_case_last": round(n * STEPS / t_last / 200_000, 1),
        "shared_coefficients_us_per_evaluation": {
            "schedule_lookup_all_time_tables_at_once": round(t_fused / STEPS * 1e6, 2),
            "schedule_lookup_per_time_table": round(t_per_table / STEPS * 1e6, 2),
            "jnp_interp": round(t_interp / STEPS * 1e6, 2),
            "ratio_interp_over_schedule": round(t_interp / t_fused, 2),
            "ratio_per_table_over_at_once": round(t_per_table / t_fused, 2),
        },
    }


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--batch", type=int, default=512)
    n = p.parse_args().batch
    out = {"batch": n, "devices": [str(d) for d in jax.local_devices()]}
    out["flexible"] = measure(
        "flexible SLV, sensor blend, actuator, adaptive PID, wind",
        "default.toml",
        "Adaptive PID, quadratic",
        n,
    )
    out["rigid"] = measure(
        "rigid SLV + actuator + sensors + adaptive PID + wind",
        "slv_rigid_dispersion.toml",
        "Adaptive PID",
        n,
    )
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
