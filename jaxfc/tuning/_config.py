"""Tuning configs: what to tune, against what, on which cases, with which optimiser.

A tuning file (TOML) names a base run config (and optionally a controller from a
controller set), the tunables with their bounds (config units), the objective terms and
weights, the robust aggregation, the training and validation dispersions (seed, number
of cases, and the dispersed quantities inline or from a study file), the optimiser and
the derivative-free baseline. It is validated completely before anything is compiled;
every error is a :class:`~jaxfc.config.ConfigError` naming the field, the value and the
rule. Example (``configs/tuning/`` has annotated ones)::

    [tuning]
    name = "adaptive_pid_flexible"
    base = "../runs/flexible_wind_guidance.toml"
    controller_set = "../controllers/chapter2.toml"
    controller = "adaptive_pid"
    dispersions_from = "../studies/default.toml"

    [tunables.omega]            # reference-model bandwidth, rad/s
    lower = 1.5
    upper = 8.0

    [objective]
    aggregation = "cvar"        # "mean", "worst_k" (with k), "cvar" (with alpha)
    alpha = 0.9
    surrogate = "crossing"      # time on a limit while tuning: "band" (a logistic band
                                # of smoothing_band below the limit) or "crossing"
    [objective.weights]
    iae = 1.0
    time_on_rate_limit = 1.0

    [train]
    seed = 100
    cases = 32

    [validation]
    seed = 200
    cases = 64

    [selection]                 # optional: choose the tuned point among the run's
    seed = 300                  # improvements by its objective on held-out cases
    cases = 64                  # (0: the best training point is the tuned one)

    [optimizer]
    name = "adam"               # any optax optimiser taking a learning rate, or "lbfgs"
    learning_rate = 0.05
    steps = 30
    starts = 1                  # multi-start: starts flown as one batch
    [optimizer.accept]          # backtracking: refuse a step that raises the exact
    max_increase = 0.05         # objective by more than 5 %, retry it shorter
    shrink = 0.5
    max_tries = 4

    [baseline]
    method = "cmaes"            # "cmaes", "nelder_mead", "random_search" or "none"
    population = 8              # cmaes: candidates per generation, flown as one batch
    sigma = 0.3                 # cmaes: initial step size in the unconstrained parameters
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import optax
from pydantic import Field

from ..config._base import (
    ConfigError,
    CountInt,
    PositiveFloat,
    StrictModel,
    apply_overrides,
    read_toml,
    validate,
)
from ..studies import _study_config as S
from ..studies._loop_kinds import PITCH, kind_of_base

# Sections of a tuning file; overrides of any other section go to the base run config.
TUNING_SECTIONS = (
    "tuning",
    "tunables",
    "objective",
    "train",
    "validation",
    "optimizer",
    "baseline",
    "selection",
    "dispersions",
    "correlations",
)


class TuningSection(StrictModel):
    name: str = "tuning"
    base: str
    controller_set: str | None = None
    controller: str | None = None
    dispersions_from: str | None = None
    t_final_s: PositiveFloat | None = None


class BoundsSpec(StrictModel):
    """Open interval of a tunable, in its config unit (``None``: unbounded); for
    ``theta_max`` also ``floor_load``: the bound is floored smoothly at the matched gains'
    need, so their projection load stays at most ``floor_load``
    (:func:`~jaxfc.tuning.floor_projection_bound`)."""

    lower: PositiveFloat | None = None
    upper: PositiveFloat | None = None
    floor_load: PositiveFloat | None = None


class MarginSpec(StrictModel):
    times_s: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]]
    min_upper_gain_margin_db: PositiveFloat | None = None
    min_lower_gain_margin_db: PositiveFloat | None = None
    min_phase_margin_deg: PositiveFloat | None = None
    weight: PositiveFloat = 1.0


class StabilityGuardSpec(StrictModel):
    """A barrier on the least-damped frozen-time closed-loop pole over ``times_s``."""

    times_s: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]]
    min_decay_rate_per_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    width_per_s: PositiveFloat = 0.5
    weight: PositiveFloat = 1.0


class ObjectiveSection(StrictModel):
    weights: dict[str, Annotated[float, Field(ge=0, allow_inf_nan=False)]] = {"iae": 1.0}
    aggregation: Literal["mean", "worst_k", "cvar"] = "mean"
    k: CountInt = 1
    alpha: Annotated[float, Field(ge=0, lt=1)] = 0.9
    divergence_penalty: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 100.0
    smoothing_band: Annotated[float, Field(gt=0, lt=1)] = 0.05
    surrogate: Literal["band", "crossing"] = "band"
    cvar_width: PositiveFloat | None = None
    margins: MarginSpec | None = None
    stability_guard: StabilityGuardSpec | None = None


class CasesSection(StrictModel):
    seed: Annotated[int, Field(ge=0)] = 0
    cases: CountInt = 32


class SelectionSection(StrictModel):
    """Model selection on held-out cases (:func:`~jaxfc.tuning.select_on_held_out`): the
    gradient run's improvement points, at most ``candidates`` of them spread over the run,
    are scored exactly on ``cases`` cases drawn with ``seed`` (neither training nor
    validation cases), and the best is the tuned point. ``cases = 0``: off."""

    seed: Annotated[int, Field(ge=0)] = 300
    cases: Annotated[int, Field(ge=0)] = 0
    candidates: Annotated[int, Field(ge=2)] = 12


class AcceptSpec(StrictModel):
    """Backtracking step acceptance (:class:`~jaxfc.tuning.Acceptance`)."""

    max_increase: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    shrink: Annotated[float, Field(gt=0, lt=1)] = 0.5
    max_tries: CountInt = 4


class OptimizerSection(StrictModel):
    name: str = "adam"
    learning_rate: PositiveFloat = 0.05
    steps: Annotated[int, Field(ge=0)] = 30
    lr_decay: Annotated[float, Field(gt=0, lt=1)] = 0.5
    patience: CountInt | None = None
    min_improvement: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    accept: AcceptSpec | None = None
    starts: CountInt = 1
    start_spread: PositiveFloat = 0.3  # multi-start: scale of N(0, I) around the start, in z
    seed: Annotated[int, Field(ge=0)] = 0
    memory_size: CountInt = 10  # lbfgs
    max_linesearch_steps: CountInt = 20  # lbfgs
    # How the gradient is taken (jaxfc.tuning.TuningProblem): "auto" picks forward mode
    # for few tunables and reverse mode (each frame rematerialised) for many.
    gradient: Literal["auto", "reverse", "reverse_block", "reverse_store", "forward"] = "auto"
    block_frames: CountInt | None = None  # frames per block of "reverse_block"
    # Before the run: the gradient against the objective's central differences along
    # the steepest-descent and two random directions (jaxfc.tuning.gradient_check).
    gradient_check: bool = True


class BaselineSection(StrictModel):
    method: Literal["cmaes", "nelder_mead", "random_search", "none"] = "nelder_mead"
    evaluations: Annotated[int, Field(ge=0)] = 0  # 0: the gradient run's case budget
    initial_step: PositiveFloat = 0.3  # simplex size / search scale in the unconstrained z
    seed: Annotated[int, Field(ge=0)] = 0
    population: int | None = None  # cmaes: candidates per generation (None: pycma's)
    sigma: PositiveFloat | None = None  # cmaes: initial step size in z (None: initial_step)


class TuneConfig(StrictModel):
    """One tuning run (module docstring)."""

    tuning: TuningSection
    tunables: dict[str, BoundsSpec]
    objective: ObjectiveSection = ObjectiveSection()
    train: CasesSection = CasesSection(seed=0, cases=32)
    validation: CasesSection = CasesSection(seed=1, cases=64)
    selection: SelectionSection = SelectionSection()
    optimizer: OptimizerSection = OptimizerSection()
    baseline: BaselineSection = BaselineSection()
    dispersions: dict[str, S.DistSpec] = {}
    correlations: list[S.CorrelationSpec] = []

    def to_dict(self) -> dict:
        return self.model_dump(mode="json", exclude_none=True)


def _check_floor(name: str, load: float, source: str) -> None:
    from ._problem import PROJECTION_LOAD

    if name != "theta_max":
        raise ConfigError(
            f"{source}: tunables.{name}.floor_load = {load}: only theta_max has a floor "
            "(the projection bound floored at the matched gains' need)"
        )
    if not load < PROJECTION_LOAD:
        raise ConfigError(
            f"{source}: tunables.theta_max.floor_load = {load}: must be below "
            f"{PROJECTION_LOAD}, where the objective's projection-load penalty starts"
        )


def _check(cfg: TuneConfig, source: str, kind: str = "pitch") -> None:
    from ._kinds import TUNING_KINDS

    TUNING_KINDS[kind].check_names(cfg, source)
    for name, b in cfg.tunables.items():
        if b.lower is not None and b.upper is not None and not b.upper > b.lower:
            raise ConfigError(
                f"{source}: tunables.{name}: upper ({b.upper}) must exceed lower ({b.lower})"
            )
        if b.floor_load is not None:
            _check_floor(name, b.floor_load, source)
    o = cfg.objective
    if (
        not any(w > 0 for w in o.weights.values())
        and o.margins is None
        and (o.stability_guard is None)
    ):
        raise ConfigError(
            f"{source}: objective.weights = {o.weights}: give at least one positive weight"
        )
    if o.surrogate != "band" and "smoothing_band" in o.model_fields_set:
        raise ConfigError(
            f"{source}: objective.smoothing_band = {o.smoothing_band}: only for "
            f"objective.surrogate = 'band' (surrogate is {o.surrogate!r}, which has no band)"
        )
    if o.cvar_width is not None and o.aggregation != "cvar":
        raise ConfigError(
            f"{source}: objective.cvar_width = {o.cvar_width}: only for objective.aggregation"
            f" = 'cvar' (aggregation is {o.aggregation!r})"
        )
    if o.aggregation == "worst_k" and o.k > cfg.train.cases:
        raise ConfigError(
            f"{source}: objective.k = {o.k}: worst-k needs k <= train.cases = {cfg.train.cases}"
        )
    if o.aggregation == "cvar" and (1 - o.alpha) * cfg.train.cases < 1:
        raise ConfigError(
            f"{source}: objective.alpha = {o.alpha}: the CVaR tail (1 - alpha) x train.cases = "
            f"{(1 - o.alpha) * cfg.train.cases:.3g} must hold at least one case"
        )
    m = o.margins
    if m is not None:
        if not m.times_s:
            raise ConfigError(f"{source}: objective.margins.times_s: give at least one time")
        needs = (m.min_upper_gain_margin_db, m.min_lower_gain_margin_db, m.min_phase_margin_deg)
        if all(n is None for n in needs):
            raise ConfigError(
                f"{source}: objective.margins: give at least one of min_upper_gain_margin_db, "
                "min_lower_gain_margin_db, min_phase_margin_deg"
            )
    g = o.stability_guard
    if g is not None and not g.times_s:
        raise ConfigError(f"{source}: objective.stability_guard.times_s: give at least one time")
    _check_optimizer(cfg, source)
    _check_baseline(cfg, source)
    _check_selection(cfg, source)
    name = cfg.optimizer.name
    factory = getattr(optax, name, None)
    if factory is None or not callable(factory) or name.startswith("_"):
        raise ConfigError(
            f"{source}: optimizer.name = {name!r}: not an optax optimiser (e.g. 'adam', 'sgd', "
            "'adamw', 'lion', 'rmsprop')"
        )
    if cfg.dispersions and cfg.tuning.dispersions_from:
        raise ConfigError(
            f"{source}: tuning.dispersions_from and [dispersions] are both given; use one"
        )


def _check_selection(cfg: TuneConfig, source: str) -> None:
    sel = cfg.selection
    if not sel.cases:
        return
    for name in ("train", "validation"):
        if sel.seed == getattr(cfg, name).seed:
            raise ConfigError(
                f"{source}: selection.seed = {sel.seed}: must differ from {name}.seed "
                f"({getattr(cfg, name).seed}); the same seed draws the same cases, and the "
                "selection cases must be held out"
            )
    if cfg.optimizer.steps == 0:
        raise ConfigError(
            f"{source}: selection.cases = {sel.cases}: selection chooses among the gradient "
            "run's improvement points, and optimizer.steps = 0 takes none; set selection.cases "
            "= 0 or optimizer.steps > 0"
        )


def _check_optimizer(cfg: TuneConfig, source: str) -> None:
    opt = cfg.optimizer
    if opt.name == "lbfgs":
        if opt.accept is not None:
            raise ConfigError(
                f"{source}: optimizer.accept = {opt.accept.model_dump()}: with optimizer.name = "
                "'lbfgs' the line search accepts the steps (sufficient decrease and curvature); "
                "step acceptance is for the first-order optimisers (adam, sgd, ...)"
            )
        if opt.starts > 1:
            raise ConfigError(
                f"{source}: optimizer.starts = {opt.starts}: multi-start flies its starts in "
                "lockstep as one batch, which the per-start line searches of 'lbfgs' cannot "
                "share; use starts = 1 with lbfgs, or a first-order optimiser"
            )


def _check_baseline(cfg: TuneConfig, source: str) -> None:
    b = cfg.baseline
    if b.method != "cmaes":
        for key in ("population", "sigma"):
            if getattr(b, key) is not None:
                raise ConfigError(
                    f"{source}: baseline.{key} = {getattr(b, key)}: only for "
                    f"baseline.method = 'cmaes' (method is {b.method!r})"
                )
        return
    if b.population is not None and b.population < 2:
        raise ConfigError(
            f"{source}: baseline.population = {b.population}: CMA-ES needs at least 2 "
            "candidates per generation"
        )
    if b.population is not None and 0 < b.evaluations < b.population:
        raise ConfigError(
            f"{source}: baseline.evaluations = {b.evaluations}: fewer than one generation "
            f"(baseline.population = {b.population}); give at least {b.population}"
        )


def parse_tuning(data: dict, source: str = "tuning", kind: str = "pitch") -> TuneConfig:
    """Validate a tuning mapping (structure and rules that need no base config) for a
    base of loop kind ``kind`` (``"pitch"`` or ``"landing"``: whose tunables and terms)."""
    return validate(TuneConfig, data, source, lambda cfg, src: _check(cfg, src, kind))


def _dispersion_study(cfg: TuneConfig, folder: Path, source: str, kind=PITCH) -> S.StudyConfig:
    """The dispersions as a validated study (inline, or those of ``dispersions_from``)."""
    data = {
        "dispersions": cfg.to_dict()["dispersions"],
        "correlations": cfg.to_dict()["correlations"],
    }
    where = source
    if cfg.tuning.dispersions_from:
        path = folder / cfg.tuning.dispersions_from
        if not path.is_file():
            raise ConfigError(
                f"{source}: tuning.dispersions_from = {cfg.tuning.dispersions_from!r}: no such file"
            )
        _, study = read_toml(path, "study")
        data = {k: study.get(k, {} if k == "dispersions" else []) for k in data}
        where = path.name
    data["study"] = {"name": cfg.tuning.name, "base": cfg.tuning.base}
    return S.parse_study(data, where, kind)


def load_tuning(path: str | Path, overrides: list[str] | None = None, edit=None):
    """``(tuning config, base config, dispersion study)``, all validated.

    The base config is a run config (:class:`~jaxfc.config.RunConfig`, the pitch loop) or
    a landing config (:class:`~jaxfc.config.LandingConfig`), by the base file's sections
    (:func:`jaxfc.studies.kind_of_base`); :class:`~jaxfc.tuning.TuningKind` says what
    differs. Overrides of the tuning file's sections (:data:`TUNING_SECTIONS`) apply to
    it; any other (``run.*``, ``vehicle.*``, ``controller.*``, ``controllers.*``, ...) to
    the base config, after the controller is taken from the controller set. ``edit``: a
    function of the tuning file's mapping (after the overrides, before validation) that
    returns the mapping to validate, for changes an override cannot say (removing a key).
    """
    from ._kinds import TUNING_KINDS

    path, data = read_toml(path, "tuning")
    own = [o for o in overrides or [] if o.split(".", 1)[0] in TUNING_SECTIONS]
    rest = [o for o in overrides or [] if o not in own]
    data = apply_overrides(data, own)
    if edit is not None:
        data = edit(data)
    # The base's loop kind (read from its sections, as a study reads it) says which
    # tunables and terms the file may name.
    base_name = data.get("tuning", {}).get("base") if isinstance(data.get("tuning"), dict) else None
    kind = kind_of_base(path.parent / base_name) if isinstance(base_name, str) else PITCH
    tk = TUNING_KINDS[kind.name]
    cfg = parse_tuning(data, path.name, kind.name)
    base_path = path.parent / cfg.tuning.base
    base = tk.load_base(cfg, base_path, rest, path)
    study = _dispersion_study(cfg, path.parent, path.name, kind)
    kind.check_base(study, base, path.name)
    tk.check(cfg, base, path.name)
    return cfg, base, study
