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

Portable bits. ``JAXFC_PORTABLE_BITS=1`` (or ``jaxfc mc --portable-bits``) adds
``--xla_cpu_max_isa=SSE4_2`` to ``XLA_FLAGS``: XLA's CPU backend then emits no AVX and no
fused multiply-add, and a Monte Carlo case's float32 bits no longer depend on the batch
width it is flown in (with AVX2/FMA code, a narrow and a wide batch round differently),
at about 1.7x the flight time. It is independent of ``JAXFC_XLA_DEFAULTS``; a
``--xla_cpu_max_isa`` already in ``XLA_FLAGS`` wins. :func:`max_isa` reads back the
setting in effect, which a study records and ``--resume`` checks.
"""

from __future__ import annotations

import os
import warnings

__all__ = [
    "OPTION",
    "BYTES",
    "PORTABLE_ENV",
    "PORTABLE_ISA",
    "configure",
    "max_isa",
    "portable_requested",
    "use_portable_bits",
    "with_option",
    "with_portable_bits",
    "without_option",
]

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


PORTABLE_ENV = "JAXFC_PORTABLE_BITS"
PORTABLE_ISA = "SSE4_2"
_MAX_ISA = "--xla_cpu_max_isa="


def with_portable_bits(flags: str) -> str:
    """``flags`` with ``--xla_cpu_max_isa=SSE4_2``, unless it sets ``xla_cpu_max_isa``."""
    if max_isa(flags) is not None:
        return flags
    return f"{flags} {_MAX_ISA}{PORTABLE_ISA}".strip()


def max_isa(flags: str | None = None) -> str | None:
    """The ``--xla_cpu_max_isa`` value in ``flags`` (default: ``XLA_FLAGS``), or ``None``
    when it is not set (XLA then compiles for the widest instructions of the CPU)."""
    flags = os.environ.get("XLA_FLAGS", "") if flags is None else flags
    values = [t[len(_MAX_ISA) :] for t in flags.split() if t.startswith(_MAX_ISA)]
    return values[-1] if values else None  # XLA takes the last one


def portable_requested(environ=os.environ) -> bool:
    """Whether ``JAXFC_PORTABLE_BITS`` asks for portable bits: ``"1"`` yes, ``"0"`` or
    unset no; any other value raises ``ValueError`` naming it."""
    value = environ.get(PORTABLE_ENV, "")
    if value not in ("", "0", "1"):
        raise ValueError(f"{PORTABLE_ENV} = {value!r}: must be 1 (portable bits) or 0")
    return value == "1"


def use_portable_bits(environ=os.environ) -> None:
    """Set ``JAXFC_PORTABLE_BITS=1`` and ``--xla_cpu_max_isa=SSE4_2`` in ``environ``
    (see the module notes). Raises ``RuntimeError`` when JAX has already started its
    backend without that setting: XLA would not read it any more."""
    flags = environ.get("XLA_FLAGS", "")
    if max_isa(flags) is None and _backend_started():
        raise RuntimeError(
            f"portable bits ({PORTABLE_ENV}=1) must be chosen before JAX starts its "
            f"backend: set {PORTABLE_ENV}=1 before starting Python, or import jaxfc first"
        )
    environ[PORTABLE_ENV] = "1"
    environ["XLA_FLAGS"] = with_portable_bits(flags)


def configure(environ=os.environ) -> None:
    """Set :data:`OPTION` in ``environ["XLA_FLAGS"]``, and ``--xla_cpu_max_isa=SSE4_2``
    when ``JAXFC_PORTABLE_BITS=1`` (see the module notes)."""
    try:
        portable = portable_requested(environ)
    except ValueError as err:
        warnings.warn(f"{err}; ignored", stacklevel=3)
        portable = False
    if portable and max_isa(environ.get("XLA_FLAGS", "")) is None:
        if _backend_started():
            warnings.warn(
                f"jaxfc was imported after JAX started its backend, so {PORTABLE_ENV}=1 "
                f"cannot take effect: import jaxfc first",
                stacklevel=3,
            )
        else:
            environ["XLA_FLAGS"] = with_portable_bits(environ.get("XLA_FLAGS", ""))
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
