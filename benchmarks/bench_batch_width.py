"""How a Monte Carlo case's float32 metrics depend on the batch width per device.

One case of the default study (flexible vehicle, 100 s; case 16 by default, the adaptive
PID with the quadratic law) is flown through the study's own chunk program
(:class:`jaxfc.studies.ChunkRunner`, one device) alone and as the first case of chunks of
each width. XLA generates different vector code for different batch widths, and the two
kinds of code round differently; the metrics show where.

Prints JSON: per width, the metrics (report units) and their relative difference from the
widest chunk, and the groups of widths whose metrics are the same bit for bit.

    python benchmarks/bench_batch_width.py [--case 16] [--widths 1 8 16 24 32 48 100 512]

With ``XLA_FLAGS=--xla_cpu_max_isa=SSE4_2`` (no AVX, no FMA; ``JAXFC_PORTABLE_BITS=1``
sets it) every width gives the same bits.
"""

import argparse
import json

import jax
import numpy as np

from jaxfc.loops import to_report_units
from jaxfc.studies import ChunkRunner, build_spec, load_study, with_controller
from jaxfc.vehicles import PROJECT_CONFIGS

METRICS = ("iae", "peak_alpha", "control_effort", "peak_deflection")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", type=int, default=16)
    ap.add_argument("--controller", default="Adaptive PID, quadratic")
    ap.add_argument("--widths", type=int, nargs="+", default=[1, 8, 16, 24, 32, 48, 100, 512])
    args = ap.parse_args()

    study, base, controllers = load_study(PROJECT_CONFIGS / "studies" / "default.toml")
    cfg = with_controller(base, controllers[args.controller], save_history=False)
    spec = build_spec(study)
    device = jax.local_devices()[:1]
    flown = {}
    for w in sorted(args.widths):
        runner = ChunkRunner(cfg, spec, w, study.study.seed, None, devices=device)
        metrics = to_report_units(runner.run(np.arange(args.case, args.case + w))[0])
        flown[w] = {k: np.float32(np.asarray(metrics[k])[0]) for k in METRICS}
    widest = flown[max(flown)]
    groups: list[list[int]] = []
    for w, m in flown.items():
        for g in groups:
            if all(flown[g[0]][k].tobytes() == m[k].tobytes() for k in METRICS):
                g.append(w)
                break
        else:
            groups.append([w])
    print(
        json.dumps(
            {
                "case": args.case,
                "controller": args.controller,
                "cpu_isa": __import__("jaxfc").studies.cpu_isa(),
                "xla_flags": __import__("os").environ.get("XLA_FLAGS", ""),
                "metrics": {w: {k: float(v) for k, v in m.items()} for w, m in flown.items()},
                "relative_to_widest": {
                    w: {k: float((m[k] - widest[k]) / widest[k]) for k in METRICS}
                    for w, m in flown.items()
                },
                "same_bits": groups,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
