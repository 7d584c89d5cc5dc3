"""Tune the adaptive PID of the rigid launch vehicle (wind and guidance, rigid
dispersions) from the thesis's hand-picked numbers, against Nelder-Mead.

    python experiments/tune_rigid.py [--out DIR] [--t-final S] [key=value ...]

Runs ``configs/tuning/rigid_adaptive_pid.toml`` as ``experiments/tune_flexible.py`` runs
the flexible one and writes ``experiments/results/tune_rigid/``.
"""

from tune_flexible import main

if __name__ == "__main__":
    main("rigid_adaptive_pid.toml")
