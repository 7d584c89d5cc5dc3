"""Monte Carlo study configs: base run, controllers, dispersions, requirements.

A study file (TOML) names a base run config (one file = one run), the controllers to
compare on the same cases, how many cases, and the dispersion of every dispersed
quantity. It is validated completely — unknown quantities, negative sigmas, reversed
bounds, correlation matrices that are not positive definite — before anything is
traced, with :class:`~jaxfc.config.ConfigError` naming the field, the value and the rule.

The base config's kind is the study's loop kind (:mod:`jaxfc.studies`): a run config
makes a launch-vehicle study (the controllers from ``controller_set``), a landing config
(``configs/landing/*.toml``) an HL-20 approach-and-landing study (the update laws named in
``controllers``). The quantities a study may disperse and the metrics its requirements
may name are that loop's (:data:`jaxfc.studies.REGISTRIES`, ``type(loop).metrics``).

Example::

    [study]
    name = "slv_dispersion"
    base = "../runs/ch2_guidance.toml"
    controller_set = "../controllers/chapter2.toml"
    controllers = ["adaptive_pid", "gain_scheduled_pid"]
    cases = 4096
    chunk_size = 256
    seed = 0
    sampling = "random"          # or "sobol", "lhs", "saltelli" (Sobol' indices)

    [dispersions.thrust]
    dist = "uniform"
    low = -0.1
    high = 0.1

    [[correlations]]
    names = ["thrust", "mass"]
    matrix = [[1.0, 0.5], [0.5, 1.0]]

    [requirements.iae]
    max = 2.0                    # metric <= 2.0 deg s ...
    probability = 0.9973         # ... for 99.73 % of cases ...
    confidence = 0.9             # ... with 90 % confidence
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal

import jax.numpy as jnp
import numpy as np
from pydantic import Field, model_validator

from ..config._base import (
    ConfigError,
    FiniteFloat,
    StrictModel,
    apply_overrides,
    read_toml,
    validate,
)
from . import _dispersion as D
from ._frozen_margins import margin_units
from ._loop_kinds import PITCH, LoopKind, kind_of_base, kind_of_config
from ._sensitivity import SENSITIVITY_DEFAULTS, saltelli_group_size


class SensitivitySection(StrictModel):
    """Sobol' indices of a ``sampling = "saltelli"`` study (``jaxfc.studies``): whether
    the table also holds the second-order rows (``N (2 d + 2)`` cases instead of ``N (d +
    2)``), and the bootstrap of the confidence intervals. Only with saltelli sampling."""

    calc_second_order: bool = SENSITIVITY_DEFAULTS["calc_second_order"]
    num_resamples: Annotated[int, Field(ge=2)] = SENSITIVITY_DEFAULTS["num_resamples"]
    confidence_level: Annotated[float, Field(gt=0, lt=1)] = SENSITIVITY_DEFAULTS["confidence_level"]
    # {metric: rule}: the indices of the metric censored (jaxfc.studies, "Censored
    # metrics"): each diverged case's value (a margin's nan) set to the rule's value.
    censor: dict[str, Literal["max", "min", "requirement"] | FiniteFloat] | None = None


class MarginsSection(StrictModel):
    """``[study.margins]``: frozen-time stability margins stored as metrics of every case
    (:mod:`jaxfc.studies`), at the flight times ``times_s`` (s; finite, increasing, each
    inside the flight and a whole number of autopilot frames). Launch-vehicle studies only."""

    times_s: Annotated[list[FiniteFloat], Field(min_length=1)]


class StudySection(StrictModel):
    name: str = "study"
    base: str
    controller_set: str | None = None
    controllers: list[str] = []
    cases: Annotated[int, Field(ge=1)] = 256
    chunk_size: Annotated[int, Field(ge=1)] = 256
    seed: Annotated[int, Field(ge=0)] = 0
    sampling: Literal["random", "sobol", "lhs", "saltelli"] = "random"
    envelope_cases: Annotated[int, Field(ge=0)] = 32
    envelope_rate_hz: Annotated[float, Field(gt=0)] = 10.0
    sensitivity: SensitivitySection | None = None
    margins: MarginsSection | None = None

    @property
    def second_order(self) -> bool:
        """Whether a saltelli table holds the second-order rows."""
        return self.sensitivity is not None and self.sensitivity.calc_second_order


class UniformSpec(StrictModel):
    dist: Literal["uniform"]
    low: FiniteFloat
    high: FiniteFloat


class NormalSpec(StrictModel):
    dist: Literal["normal"]
    mean: FiniteFloat = 0.0
    std: FiniteFloat


class TruncNormalSpec(StrictModel):
    dist: Literal["truncnormal"]
    mean: FiniteFloat = 0.0
    std: FiniteFloat
    low: FiniteFloat | None = None
    high: FiniteFloat | None = None
    sigmas: FiniteFloat | None = None  # alternatively truncate at mean +- sigmas * std


class ChoiceSpec(StrictModel):
    dist: Literal["choice"]
    values: list[FiniteFloat]
    weights: list[FiniteFloat] | None = None


class FixedSpec(StrictModel):
    dist: Literal["fixed"]
    value: FiniteFloat


DistSpec = Annotated[
    UniformSpec | NormalSpec | TruncNormalSpec | ChoiceSpec | FixedSpec, Field(discriminator="dist")
]


class CorrelationSpec(StrictModel):
    names: list[str]
    matrix: list[list[FiniteFloat]]


class RequirementSpec(StrictModel):
    max: FiniteFloat | None = None
    min: FiniteFloat | None = None
    probability: Annotated[float, Field(gt=0, lt=1)] = 0.9973
    confidence: Annotated[float, Field(gt=0, lt=1)] = 0.9

    @model_validator(mode="after")
    def _one_bound(self):
        if (self.max is None) == (self.min is None):
            raise ValueError("give exactly one of max or min")
        return self


class StudyConfig(StrictModel):
    study: StudySection
    dispersions: dict[str, DistSpec] = {}
    correlations: list[CorrelationSpec] = []
    requirements: dict[str, RequirementSpec] = {}

    def to_dict(self) -> dict:
        return self.model_dump(mode="json", exclude_none=True)


def support(d: DistSpec) -> tuple[float, float]:
    """``(low, high)``: the interval a validated distribution's values lie in (infinite
    for an untruncated normal)."""
    if isinstance(d, UniformSpec):
        return d.low, d.high
    if isinstance(d, NormalSpec):
        return -np.inf, np.inf
    if isinstance(d, TruncNormalSpec):
        if d.sigmas is not None:
            return d.mean - d.sigmas * d.std, d.mean + d.sigmas * d.std
        return d.low, d.high
    if isinstance(d, ChoiceSpec):
        return min(d.values), max(d.values)
    return d.value, d.value


def _check_saltelli(cfg: StudyConfig, source: str) -> None:
    """Saltelli's scheme: independent quantities, ``cases = N (d + 2)`` (``N (2 d + 2)``
    with the second-order indices), ``N`` a power of two."""
    s = cfg.study
    if s.sampling != "saltelli":
        if s.sensitivity is not None:
            raise ConfigError(
                f"{source}: study.sensitivity is given with study.sampling = {s.sampling!r}: "
                "Sobol' indices need sampling = 'saltelli'"
            )
        return
    d = len(cfg.dispersions)
    if d == 0:
        raise ConfigError(
            f"{source}: study.sampling = 'saltelli' with no [dispersions]: the indices "
            "apportion the metrics' variance among dispersed quantities"
        )
    if cfg.correlations:
        raise ConfigError(
            f"{source}: correlations[0] = {cfg.correlations[0].names} with study.sampling = "
            "'saltelli': Sobol' indices apportion variance among independent quantities; "
            "remove the [[correlations]] or use sampling 'random', 'sobol' or 'lhs'"
        )
    group = saltelli_group_size(d, s.second_order)
    n, rest = divmod(s.cases, group)
    if rest or n < 1 or n & (n - 1):
        rule = "2 d + 2" if s.second_order else "d + 2"
        lo = 1 << (max(n, 1).bit_length() - 1)  # the powers of two around N
        near = " or ".join(f"{group * m} (N = {m})" for m in (lo, 2 * lo))
        raise ConfigError(
            f"{source}: study.cases = {s.cases} with {d} dispersed quantities: saltelli "
            f"sampling flies N ({rule}) = {group} N cases, N base samples a power of two "
            f"(the balance of the Sobol' points); e.g. cases = {near}"
        )


def _check(cfg: StudyConfig, source: str, kind: LoopKind = PITCH) -> None:
    quantities = kind.quantities
    for name, d in cfg.dispersions.items():
        where = f"{source}: dispersions.{name}"
        if name not in quantities:
            raise ConfigError(
                f"{where}: unknown quantity {name!r} for the {kind.name} loop; known "
                f"quantities: {', '.join(sorted(quantities))}"
            )
        if isinstance(d, (NormalSpec, TruncNormalSpec)) and not d.std > 0:
            raise ConfigError(f"{where}.std = {d.std}: a standard deviation must be > 0")
        if isinstance(d, UniformSpec) and not d.high > d.low:
            raise ConfigError(f"{where}: high ({d.high}) must exceed low ({d.low})")
        if isinstance(d, TruncNormalSpec):
            if d.sigmas is None and (d.low is None or d.high is None):
                raise ConfigError(f"{where}: give low and high, or sigmas, to truncate")
            if d.sigmas is not None and not d.sigmas > 0:
                raise ConfigError(f"{where}.sigmas = {d.sigmas}: must be > 0")
            if d.sigmas is None and not d.high > d.low:
                raise ConfigError(f"{where}: high ({d.high}) must exceed low ({d.low})")
        if isinstance(d, ChoiceSpec):
            if not d.values:
                raise ConfigError(f"{where}.values: needs at least one value")
            if d.weights is not None and (
                len(d.weights) != len(d.values)
                or any(w < 0 for w in d.weights)
                or sum(d.weights) <= 0
            ):
                raise ConfigError(
                    f"{where}.weights = {d.weights}: one non-negative weight per value, not "
                    "all zero"
                )
    names = list(cfg.dispersions)
    seen: set[str] = set()
    for k, c in enumerate(cfg.correlations):
        where = f"{source}: correlations[{k}]"
        for n in c.names:
            if n not in cfg.dispersions:
                raise ConfigError(
                    f"{where}.names: {n!r} is not a dispersed quantity (dispersed: {names})"
                )
            if n in seen:
                raise ConfigError(f"{where}.names: {n!r} is already in another correlated group")
            seen.add(n)
        m = np.asarray(c.matrix, dtype=float)
        if m.shape != (len(c.names), len(c.names)):
            raise ConfigError(
                f"{where}.matrix: shape {m.shape}; must be {len(c.names)} x {len(c.names)}"
            )
        if not np.allclose(m, m.T) or not np.allclose(np.diag(m), 1.0):
            raise ConfigError(f"{where}.matrix: must be symmetric with a unit diagonal")
        eig = np.linalg.eigvalsh(m)
        if eig.min() <= 1e-9:
            raise ConfigError(
                f"{where}.matrix = {c.matrix}: not positive definite (smallest eigenvalue "
                f"{eig.min():.3g}); "
                "a correlation matrix must be"
            )
    units = kind.units
    margins = cfg.study.margins
    if margins is not None:
        if kind.name != "pitch":
            raise ConfigError(
                f"{source}: study.margins: frozen-time margins are of the launch vehicle's "
                f"pitch loop; this study flies the {kind.name} loop"
            )
        times = margins.times_s
        for i in range(1, len(times)):
            if not times[i] > times[i - 1]:
                raise ConfigError(
                    f"{source}: study.margins.times_s = {times}: must increase "
                    f"(times_s[{i}] = {times[i]:g} after {times[i - 1]:g})"
                )
        units = {**units, **margin_units(times)}
    for name in cfg.requirements:
        if name not in units:
            raise ConfigError(
                f"{source}: requirements.{name}: unknown metric of the {kind.name} loop; "
                f"metrics: {', '.join(units)}"
            )
    sens = cfg.study.sensitivity
    for name, rule in ((sens.censor or {}) if sens is not None else {}).items():
        where = f"{source}: study.sensitivity.censor.{name} = {rule!r}"
        if name not in units:
            raise ConfigError(
                f"{where}: unknown metric of the {kind.name} loop; a censored metric must be "
                f"one of: {', '.join(units)}"
            )
        if rule == "requirement" and name not in cfg.requirements:
            raise ConfigError(
                f"{where}: the rule 'requirement' censors at the limit of "
                f"[requirements.{name}], which the study does not have; give it, or the rule "
                "'max', 'min' or a number"
            )
    _check_saltelli(cfg, source)


def parse_study(data: dict, source: str = "study", kind: LoopKind = PITCH) -> StudyConfig:
    """Validate a study mapping for a loop of ``kind`` (default: the launch vehicle's
    pitch loop); raise :class:`ConfigError` on any violated rule."""
    return validate(StudyConfig, data, source, lambda cfg, src: _check(cfg, src, kind))


def load_study(
    path: str | Path, overrides: list[str] | None = None
) -> tuple[StudyConfig, Any, dict]:
    """``(study, base config, controllers {label: section})``, all validated.

    The base config is a run config (launch vehicle) or a landing config (HL-20), by its
    sections (:func:`jaxfc.studies.kind_of_base`). Overrides ``study.*``,
    ``dispersions.*`` and ``requirements.*`` apply to the study; any other section
    (``run.*``, ``vehicle.*``, ``scenario.*``, ...) to the base config.
    """
    path, data = read_toml(path, "study")
    own = [
        o for o in overrides or [] if o.split(".", 1)[0] in ("study", "dispersions", "requirements")
    ]
    rest = [o for o in overrides or [] if o not in own]
    data = apply_overrides(data, own)
    # The structure first (the base's path), then the rules of the base's loop kind.
    study = validate(StudyConfig, data, path.name, lambda cfg, src: None)
    base_path = (path.parent / study.study.base).resolve()
    kind = kind_of_base(base_path)
    _check(study, path.name, kind)
    base = kind.load_base(base_path, rest)
    controllers = kind.controllers(study, base, path)
    kind.check_base(study, base, path.name)
    return study, base, controllers


def build_spec(study: StudyConfig, loop_kind: str = "pitch") -> D.DispersionSpec:
    """The :class:`~jaxfc.studies.DispersionSpec` of a validated study of a loop of
    kind ``loop_kind`` (a key of :data:`jaxfc.studies.REGISTRIES`)."""
    names = tuple(study.dispersions)
    dists = []
    for d in study.dispersions.values():
        if isinstance(d, UniformSpec):
            dists.append(D.Uniform(d.low, d.high))
        elif isinstance(d, NormalSpec):
            dists.append(D.Normal(d.mean, d.std))
        elif isinstance(d, TruncNormalSpec):
            lo = d.mean - d.sigmas * d.std if d.sigmas is not None else d.low
            hi = d.mean + d.sigmas * d.std if d.sigmas is not None else d.high
            dists.append(D.TruncatedNormal(d.mean, d.std, lo, hi))
        elif isinstance(d, ChoiceSpec):
            w = d.weights or [1.0] * len(d.values)
            dists.append(D.Choice(tuple(d.values), tuple(w)))
        else:
            dists.append(D.Fixed(d.value))
    chol = None
    if study.correlations:
        full = np.eye(len(names))
        for c in study.correlations:
            idx = [names.index(n) for n in c.names]
            full[np.ix_(idx, idx)] = np.asarray(c.matrix)
        chol = jnp.asarray(np.linalg.cholesky(full))
    s = study.study
    return D.DispersionSpec(names, tuple(dists), chol, s.sampling, loop_kind, s.second_order)


def study_hash(study: StudyConfig, base, controllers: dict) -> str:
    """SHA-256 (hex, 16 chars) of the resolved study, the base config's hash (its resolved
    config and the vehicle file's contents) and the controllers' sections."""
    import hashlib

    base_hash = kind_of_config(base).base_hash(base)
    blob = json.dumps(
        {"study": study.to_dict(), "base": base_hash, "controllers": controllers},
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
