"""Regenerate ``tests/data/pinned_default_study.json``, the reference of
``tests/test_pinned_results.py`` (what it pins: ``tests/pinned.py``).

Run it only to accept a deliberate change of results (a new XLA version, a change to the
dynamics), and commit the new file with the reason; the test never writes it::

    python tests/data/make_pinned.py            # fly, compare with the file, rewrite it
    python tests/data/make_pinned.py --check    # fly and compare only (exit 1 if different)

The chapter tables are compared with the committed tables under ``experiments/results/``,
which their experiments write; this script does not touch them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jaxfc  # noqa: E402, F401, I001  (first: it sets the XLA option before JAX starts)
from jaxfc import xla_setup  # noqa: E402

import pinned as P  # noqa: E402


def reference() -> dict:
    """Fly the pinned cases of every autopilot of the default study (tests/pinned.py)."""
    runners = P.study_runners()
    first = next(iter(runners.values()))
    return {
        "study": P.DEFAULT_STUDY.relative_to(P.ROOT).as_posix(),
        "study_hash": P.study_hash(),
        "xla_option": xla_setup.OPTION in os.environ.get("XLA_FLAGS", ""),
        "chunk": P.CHUNK,
        "devices": 1,
        "cases": list(P.CASES),
        "t_final_s": first.cfg.run.t_final_s,
        "controllers": {label: P.fly_cases(r) for label, r in runners.items()},
    }


def differences(old: dict, new: dict) -> list[str]:
    out = [
        f"{k}: {old.get(k)!r} -> {new[k]!r}"
        for k in new
        if k != "controllers" and old.get(k) != new[k]
    ]
    for label, flown in new["controllers"].items():
        was = old.get("controllers", {}).get(label)
        if was != flown:
            out.append(f"{label}: differs")
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="compare only; do not write")
    a = p.parse_args()
    new = reference()
    old = json.loads(P.REFERENCE.read_text()) if P.REFERENCE.is_file() else {}
    diff = differences(old, new)
    print("\n".join(diff) if diff else f"{P.REFERENCE.name}: unchanged")
    if a.check:
        return 1 if diff else 0
    P.REFERENCE.write_text(json.dumps(new, indent=1) + "\n")
    print(f"wrote {P.REFERENCE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
