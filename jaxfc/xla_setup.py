"""The XLA option jaxfc sets for the CPU backend, before JAX starts it.

``import jaxfc`` adds ``xla_cpu_small_while_loop_byte_threshold`` to
``--xla_backend_extra_options`` in ``XLA_FLAGS``. XLA's CPU backend then compiles a
``while`` loop (a ``lax.scan``, a ``diffeqsolve``) whose buffers are under the threshold
into one function, instead of running its body kernel by kernel with a dispatch per
kernel; its default, 1 kB, leaves the loops of a batch of cases to kernel-by-kernel
execution, where at the step sizes of a flight simulation the dispatches cost more than
the arithmetic (``benchmarks/bench_montecarlo.py`` measures the difference; docs/benchmarks.md
gives the figures).
Only loops free of library and host calls qualify, which is why jaxfc keeps those out of
its loops (:func:`jaxfc.sim.solve_small`, the frame-local time of
:func:`jaxfc.sim.simulate`).

The option changes how XLA compiles, so results change in the last bits, as between XLA
versions; they stay bit for bit the same across chunk sizes and device counts.

XLA reads ``XLA_FLAGS`` once, when JAX first starts its backend (the first array or device
query), so ``import jaxfc`` must come before that. A value already in ``XLA_FLAGS`` wins;
``JAXFC_XLA_DEFAULTS=0`` leaves ``XLA_FLAGS`` alone.

Why at import. This is the one change of global state that importing jaxfc makes: it
rewrites ``os.environ["XLA_FLAGS"]`` of the process, and so applies to every JAX program
in it, jaxfc's or not. It is done at import because no later moment works: a user's
program starts JAX's backend as soon as it creates an array, which is usually before any
jaxfc function runs (building a loop creates arrays), and XLA never reads the variable
again. Setting it inside the CLI alone would leave Python users with the slower,
kernel-by-kernel loops (``benchmarks/bench_montecarlo.py`` times the study both ways). To
opt out, set ``JAXFC_XLA_DEFAULTS=0`` (or put your own value of the option in
``XLA_FLAGS``); importing jaxfc after JAX has started warns instead of changing anything.
"""

from __future__ import annotations

import os
import warnings

__all__ = ["OPTION", "BYTES", "configure", "with_option", "without_option"]

OPTION = "xla_cpu_small_while_loop_byte_threshold"
BYTES = 1_000_000_000
_EXTRA = "--xla_backend_extra_options="


def with_option(flags: str) -> str:
    """``flags`` (an ``XLA_FLAGS`` value) with :data:`OPTION` set, unless it is set."""
    if OPTION in flags:
        return flags
    entry = f"{OPTION}={BYTES}"
    tokens = flags.split()
    for i, token in enumerate(tokens):
        if token.startswith(_EXTRA):
            value = token[len(_EXTRA) :]
            tokens[i] = _EXTRA + (f"{value},{entry}" if value else entry)
            break
    else:
        tokens.append(_EXTRA + entry)
    return " ".join(tokens)


def without_option(flags: str) -> str:
    """``flags`` with :data:`OPTION` taken out (the other backend options kept)."""
    tokens = []
    for token in flags.split():
        if token.startswith(_EXTRA):
            kept = [e for e in token[len(_EXTRA) :].split(",") if e and OPTION not in e]
            if not kept:
                continue
            token = _EXTRA + ",".join(kept)
        tokens.append(token)
    return " ".join(tokens)


def configure(environ=os.environ) -> None:
    """Set :data:`OPTION` in ``environ["XLA_FLAGS"]`` (see the module notes)."""
    if environ.get("JAXFC_XLA_DEFAULTS", "1") == "0":
        return
    flags = environ.get("XLA_FLAGS", "")
    if OPTION in flags:
        return
    if _backend_started():
        warnings.warn(
            "jaxfc was imported after JAX started its backend, so XLA runs without "
            f"{OPTION} and simulations take about twice as long: import jaxfc first, or "
            f'set XLA_FLAGS="{with_option(flags)}" before starting Python',
            stacklevel=3,
        )
        return
    environ["XLA_FLAGS"] = with_option(flags)


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - JAX moved it; XLA_FLAGS is then still set
        return False
    return bool(xla_bridge.backends_are_initialized())


configure()
