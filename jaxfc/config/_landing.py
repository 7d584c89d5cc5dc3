"""The approach-and-landing study config (``configs/landing/*.toml``) and the loop it
builds: sections, rules, loader, and :func:`build_landing`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from pydantic import Field, model_validator

from ..adaptation._barrier import BarrierLaw
from ..adaptation._base import AbstractUpdateLaw
from ..adaptation._frozen import FrozenGains
from ..adaptation._quadratic import QuadraticLaw
from ..adaptation._rectangular import RectangularProjectionLaw
from ..analysis._trim import lateral_directional_model, short_period_model, trim
from ..components._commands import TabulatedCommand
from ..controllers._rlv_mrac import ReferencePoles, RLVAdaptiveAutopilot, channel_poles
from ..loops._landing import ACTUATED, GustTrain, LandingLoop
from ..plants._rlv import RLVPlant
from ..sim._linalg import solve_lyapunov
from ..sim._schedule import Schedule
from ..vehicles._hl20 import (
    PERTURBATION_COEFFICIENTS,
    PERTURBATION_EFFECTORS,
    ControlMixer,
    ReentryVehicle,
    load_reentry_vehicle,
    perturbation_target,
    perturbed_vehicle,
)
from ._base import (
    ConfigError,
    FiniteFloat,
    NonNegFloat,
    PositiveFloat,
    StrictModel,
    check_frames,
    check_increasing,
    load_file,
    resolve_vehicle_path,
    validate,
)
from ._build import load_vehicle_cached
from ._sections import SecondOrderActuatorSection

DEG = np.pi / 180.0

# --------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------


class _Table(StrictModel):
    time_s: list[FiniteFloat]
    value_deg: list[FiniteFloat]


class ScenarioSection(StrictModel):
    vehicle: str = "hl20"
    t_final_s: PositiveFloat = 60.0
    dt_s: PositiveFloat = 0.005
    sample_period_s: PositiveFloat = 0.01
    drop_altitude_m: PositiveFloat = 4500.0
    drop_airspeed_m_s: PositiveFloat = 100.0
    drop_flight_path_angle_deg: Annotated[float, Field(ge=-60, le=30)] = 0.0
    drop_alpha_deg: Annotated[float, Field(ge=-10, le=30)] = 10.0


class CommandsSection(StrictModel):
    alpha: _Table
    bank: _Table


class GustSection(StrictModel):
    onset_s: list[FiniteFloat] = []
    duration_s: PositiveFloat = 2.0
    alpha_deg: list[FiniteFloat] = []
    beta_deg: list[FiniteFloat] = []


class LandingActuatorSection(SecondOrderActuatorSection):
    """The three surface actuators (elevons and rudder), one set of numbers for all three;
    their position limits are the vehicle file's surface limits."""

    natural_frequency_rad_s: PositiveFloat = 30.0
    damping: PositiveFloat = 0.7
    rate_limit_deg_s: PositiveFloat = 60.0
    acceleration_limit_deg_s2: PositiveFloat = 1500.0


class DesignSection(StrictModel):
    altitude_m: PositiveFloat = 3000.0
    airspeed_m_s: PositiveFloat = 150.0
    max_dynamic_pressure_scale: Annotated[float, Field(ge=1, allow_inf_nan=False)] = 4.0


class ChannelPoles(StrictModel):
    omega_rad_s: PositiveFloat
    zeta: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)]
    integral_pole_rad_s: PositiveFloat


class ReferenceSection(StrictModel):
    alpha: ChannelPoles
    bank: ChannelPoles
    beta: ChannelPoles
    q_weight: PositiveFloat = 1.0


class _LawCommon(StrictModel):
    """An update law of the landing autopilot: its rates, and :meth:`law`, which builds it
    for one channel of the design (:meth:`RLVAdaptiveAutopilot.design`)."""

    gamma_longitudinal: list[PositiveFloat]
    gamma_lateral: list[PositiveFloat]

    @model_validator(mode="after")
    def _sizes(self):
        for name, n in (("gamma_longitudinal", 5), ("gamma_lateral", 8)):
            if len(getattr(self, name)) not in (1, n):
                raise ValueError(
                    f"{name} has {len(getattr(self, name))} rates: give 1 (for every gain) "
                    f"or {n} (one per regressor entry)"
                )
        return self

    def rates(self, channel: str, p: int) -> jnp.ndarray:
        """``Gamma`` of a channel (``"longitudinal"`` or ``"lateral"``), ``p`` entries."""
        return _rates(getattr(self, f"gamma_{channel}"), p)

    def law(self, channel: str, design: dict) -> AbstractUpdateLaw:
        raise NotImplementedError

    def redesigned(self, channel: str, law: AbstractUpdateLaw, design: dict) -> AbstractUpdateLaw:
        """``law`` (built by :meth:`law`, its rates possibly tuned since) with the numbers
        :meth:`law` derives from the design set for a new ``design`` (a channel re-placed
        at new reference poles, :func:`jaxfc.controllers.replace_poles`; traceable). The
        quadratic law derives none."""
        return law


class QuadraticSection(_LawCommon):
    def law(self, channel: str, design: dict) -> AbstractUpdateLaw:
        return QuadraticLaw(self.rates(channel, design["theta"].shape[0]))


class RectangularProjectionSection(_LawCommon):
    """The rectangular projection (4.40): each gain within ``bound_fraction |Theta_0| +
    bound_floor`` of its design value."""

    bound_fraction: PositiveFloat = 1.0
    bound_floor: PositiveFloat = 0.2
    delta_fraction: Annotated[float, Field(gt=0, lt=0.5, allow_inf_nan=False)] = 0.1

    def box(self, theta0):
        """``(lower, upper, delta)`` about the design gains ``theta0`` (NumPy or JAX)."""
        half = self.bound_fraction * abs(theta0) + self.bound_floor
        return theta0 - half, theta0 + half, self.delta_fraction * half

    def law(self, channel: str, design: dict) -> AbstractUpdateLaw:
        theta0 = design["theta"]
        try:
            law = RectangularProjectionLaw(
                QuadraticLaw(self.rates(channel, theta0.shape[0])), *self.box(theta0)
            )
            law.check_inside(theta0, "initial gains")
        except ValueError as err:
            raise ConfigError(
                f"controllers.rectangular_projection (bound_fraction = {self.bound_fraction}, "
                f"bound_floor = {self.bound_floor}), {channel} channel: {err}"
            ) from None
        return law

    def redesigned(self, channel, law, design):
        return eqx.tree_at(lambda w: (w.lower, w.upper, w.delta), law, self.box(design["theta"]))


class BarrierSection(_LawCommon):
    f_max: PositiveFloat
    error_weight_longitudinal: list[NonNegFloat]
    error_weight_lateral: list[NonNegFloat]

    def lyapunov_weight(self, channel: str, a_m):
        """``M`` of ``A_m^T M + M A_m = -diag(error_weight_<channel>)`` (A.4)."""
        weights = getattr(self, f"error_weight_{channel}")
        return solve_lyapunov(jnp.asarray(a_m), jnp.diag(jnp.asarray(weights)))

    def law(self, channel: str, design: dict) -> AbstractUpdateLaw:
        return BarrierLaw(
            self.rates(channel, design["theta"].shape[0]),
            self.lyapunov_weight(channel, design["a_m"]),
            jnp.asarray(self.f_max),
        )

    def redesigned(self, channel, law, design):
        m = self.lyapunov_weight(channel, design["a_m"])
        return eqx.tree_at(lambda w: w.error_weight, law, m.astype(law.error_weight.dtype))


class ControllersSection(StrictModel):
    """The update laws of the landing autopilot, one section each (a law section builds
    its law, :meth:`_LawCommon.law`): a new law is its section class and one field here."""

    quadratic: QuadraticSection
    rectangular_projection: RectangularProjectionSection
    barrier: BarrierSection


CONTROLLERS: tuple[str, ...] = tuple(ControllersSection.model_fields)
"""The update laws compared in chapter 4, the fields of :class:`ControllersSection`:
quadratic (3.26), rectangular projection (4.40) and barrier Lyapunov (3.58)."""


class TwinSection(StrictModel):
    """A frozen-gain twin (``[twins.<name>]``): the autopilot of the update law
    ``twin_of`` (one of :data:`CONTROLLERS`), the same design, reference models and initial
    (design-point) gains, with its law wrapped in :class:`~jaxfc.adaptation.FrozenGains`
    (``Theta' = 0``): adaptation switched off exactly."""

    twin_of: str


class LandingLimitsSection(StrictModel):
    alpha_deg: list[FiniteFloat] = [-10.0, 30.0]
    max_alpha_error_deg: PositiveFloat = 10.0
    max_bank_error_deg: PositiveFloat = 45.0
    max_beta_deg: PositiveFloat = 10.0
    steady_bank_settle_s: NonNegFloat = 2.0


class CaseSection(StrictModel):
    name: str
    remark: str = ""
    perturbation: dict[str, Annotated[float, Field(gt=-1, allow_inf_nan=False)]] = {}


class LandingConfig(StrictModel):
    """A validated approach-and-landing study (see ``configs/landing/approach.toml``)."""

    scenario: ScenarioSection = ScenarioSection()
    commands: CommandsSection
    gusts: GustSection = GustSection()
    actuator: LandingActuatorSection = LandingActuatorSection()
    design: DesignSection = DesignSection()
    reference: ReferenceSection
    controllers: ControllersSection
    limits: LandingLimitsSection = LandingLimitsSection()
    cases: list[CaseSection] = [CaseSection(name="nominal")]
    twins: dict[str, TwinSection] = {}

    def controller_names(self) -> tuple[str, ...]:
        """The autopilots :func:`build_landing` builds: the update laws
        (:data:`CONTROLLERS`), then the frozen-gain twins (``twins``) in file order."""
        return (*CONTROLLERS, *self.twins)

    def case(self, name: str) -> CaseSection:
        for c in self.cases:
            if c.name == name:
                return c
        raise ConfigError(f"no case named {name!r}; cases: {[c.name for c in self.cases]}")


def _check_rules(cfg: LandingConfig, source: str) -> None:
    s = cfg.scenario
    check_frames(
        source,
        s.t_final_s,
        s.dt_s,
        s.sample_period_s,
        ("scenario.t_final_s", "scenario.dt_s", "scenario.sample_period_s"),
    )
    cfg.actuator.check_step(source, s.dt_s, "scenario.dt_s")
    for name in ("alpha", "bank"):
        table = getattr(cfg.commands, name)
        check_increasing(source, f"commands.{name}", table.time_s, table.value_deg)
    g = cfg.gusts
    for name in ("alpha_deg", "beta_deg"):
        if len(getattr(g, name)) != len(g.onset_s):
            raise ConfigError(
                f"{source}: gusts.{name} = {getattr(g, name)}: needs one value per gust "
                f"onset (gusts.onset_s has {len(g.onset_s)})"
            )
    lo, hi = (cfg.limits.alpha_deg + [None, None])[:2]
    if len(cfg.limits.alpha_deg) != 2 or not lo < hi:
        raise ConfigError(
            f"{source}: limits.alpha_deg = {cfg.limits.alpha_deg}: needs [min, max] with min < max"
        )
    barrier = cfg.controllers.barrier
    for name, n in (("error_weight_longitudinal", 3), ("error_weight_lateral", 6)):
        w = getattr(barrier, name)
        if len(w) != n or not any(v > 0 for v in w):
            raise ConfigError(
                f"{source}: controllers.barrier.{name} = {w}: needs {n} weights >= 0, "
                "at least one > 0 (the diagonal of Q_M in A_m^T M + M A_m = -Q_M)"
            )
    names = [c.name for c in cfg.cases]
    if len(set(names)) != len(names):
        raise ConfigError(f"{source}: cases: names must be unique, got {names}")
    for i, c in enumerate(cfg.cases):
        for key in c.perturbation:
            try:
                perturbation_target(key)
            except KeyError:
                raise ConfigError(
                    f"{source}: cases[{i}].perturbation.{key}: unknown coefficient; use "
                    f"one of {list(PERTURBATION_COEFFICIENTS)} (the datum) or "
                    "<coefficient>_<effector> "
                    f"with an effector of {list(PERTURBATION_EFFECTORS)}, e.g. Cm_de"
                ) from None
    for name, twin in cfg.twins.items():
        if name in CONTROLLERS:
            raise ConfigError(
                f"{source}: twins.{name}: the name of an update law; a twin needs a name of "
                f"its own (not one of {list(CONTROLLERS)})"
            )
        if twin.twin_of not in CONTROLLERS:
            raise ConfigError(
                f"{source}: twins.{name}.twin_of = {twin.twin_of!r}: must name an update law "
                f"of [controllers], one of {list(CONTROLLERS)}"
            )
    bank, beta = cfg.reference.bank, cfg.reference.beta
    if np.isclose(bank.integral_pole_rad_s, beta.integral_pole_rad_s):
        raise ConfigError(
            f"{source}: reference.bank.integral_pole_rad_s = reference.beta."
            f"integral_pole_rad_s = {bank.integral_pole_rad_s}: the lateral poles must be "
            "distinct for the two-input pole placement"
        )


def parse_landing_config(data: dict[str, Any], source: str = "landing config") -> LandingConfig:
    """Validate a landing-study mapping; :class:`~jaxfc.config.ConfigError` on any rule."""
    return validate(LandingConfig, data, source, _check_rules)


def load_landing_config(path: str | Path, overrides: list[str] | None = None) -> LandingConfig:
    """Read, override (``section.key=value``) and validate a landing-study TOML file."""
    path, data = load_file(path, overrides, "landing config")
    cfg = parse_landing_config(data, source=path.name)
    vehicle = str(resolve_vehicle_path(cfg.scenario.vehicle, path.parent))
    return cfg.model_copy(update={"scenario": cfg.scenario.model_copy(update={"vehicle": vehicle})})


# --------------------------------------------------------------------------------------
# Build
# --------------------------------------------------------------------------------------


def _rates(values: list[float], n: int) -> jnp.ndarray:
    return jnp.full(n, values[0]) if len(values) == 1 else jnp.asarray(values, dtype=float)


def _law_factory(cfg: LandingConfig, controller: str):
    """``(channel, design) -> update law`` for :meth:`RLVAdaptiveAutopilot.design`: the
    controller's section builds it; a twin's law is its original's in
    :class:`~jaxfc.adaptation.FrozenGains`."""
    if controller in cfg.twins:
        law = getattr(cfg.controllers, cfg.twins[controller].twin_of).law
        return lambda channel, design: FrozenGains(law(channel, design))
    return getattr(cfg.controllers, controller).law


def build_landing(
    cfg: LandingConfig,
    controller: str,
    case: str = "nominal",
    *,
    gusts: bool = True,
    design_vehicle: ReentryVehicle | None = None,
) -> LandingLoop:
    """One closed loop: ``controller`` (one of :data:`CONTROLLERS`, or a frozen-gain twin
    of ``cfg.twins``) on the vehicle of ``case`` (its Table 4.1 perturbation), designed on
    the nominal vehicle's trim.

    Args:
        cfg: the validated config.
        controller: ``"quadratic"``, ``"rectangular_projection"``, ``"barrier"`` or the
            name of a twin (:meth:`LandingConfig.controller_names`).
        case: a case name of ``cfg.cases``.
        gusts: False drops the configured gusts.
        design_vehicle: the vehicle the autopilot is designed on (default: the nominal
            one from ``cfg.scenario.vehicle``).
    """
    if controller not in cfg.controller_names():
        raise ConfigError(
            f"controller = {controller!r}: must be one of {list(cfg.controller_names())}"
        )
    nominal = design_vehicle or _vehicle(str(resolve_vehicle_path(cfg.scenario.vehicle)))
    design_plant = RLVPlant.icao(nominal)
    point = trim(design_plant, cfg.design.altitude_m, cfg.design.airspeed_m_s)
    sp = short_period_model(design_plant, point)
    ld = lateral_directional_model(design_plant, point)
    ref = cfg.reference
    lon_poles = channel_poles(ref.alpha.omega_rad_s, ref.alpha.zeta, ref.alpha.integral_pole_rad_s)
    lat_poles = np.concatenate(
        [
            channel_poles(ref.bank.omega_rad_s, ref.bank.zeta, ref.bank.integral_pole_rad_s),
            channel_poles(ref.beta.omega_rad_s, ref.beta.zeta, ref.beta.integral_pole_rad_s),
        ]
    )
    autopilot = RLVAdaptiveAutopilot.design(
        (sp.a, sp.b),
        (ld.a, ld.b),
        float(point.elevon),
        lon_poles,
        lat_poles,
        _law_factory(cfg, controller),
        ref.q_weight * np.eye(3),
        ref.q_weight * np.eye(6),
        0.5 * float(design_plant.atmosphere.density(point.altitude)) * float(point.airspeed) ** 2,
        cfg.design.max_dynamic_pressure_scale,
    )

    # Each channel's pole numbers, recorded for a redesign (jaxfc tune).
    def poles(channel):
        return ReferencePoles(
            *(
                jnp.asarray(v, dtype=float)
                for v in (channel.omega_rad_s, channel.zeta, channel.integral_pole_rad_s)
            )
        )

    autopilot = eqx.tree_at(
        lambda a: (a.longitudinal.reference.poles, a.lateral.reference.poles),
        autopilot,
        (poles(ref.alpha), (poles(ref.bank), poles(ref.beta))),
        is_leaf=lambda x: x is None,
    )
    vehicle = perturbed_vehicle(nominal, cfg.case(case).perturbation)
    limits = np.abs(np.asarray(nominal.surface_limits)[ACTUATED]).min(axis=1)
    actuators = cfg.actuator.build(limits, limits.shape)
    s, c, g = cfg.scenario, cfg.commands, cfg.gusts
    theta0 = (s.drop_alpha_deg + s.drop_flight_path_angle_deg) * DEG
    x0 = RLVPlant.state(
        s.drop_airspeed_m_s,
        s.drop_alpha_deg * DEG,
        euler=(0.0, theta0, 0.0),
        position=(0.0, 0.0, s.drop_altitude_m),
    )
    scale = 1.0 if gusts else 0.0
    return LandingLoop(
        plant=RLVPlant.icao(vehicle),
        mixer=ControlMixer.elevon_rudder(),
        actuators=actuators,
        autopilot=autopilot,
        alpha_command=_command(c.alpha),
        bank_command=_command(c.bank),
        gusts=GustTrain(
            jnp.asarray(g.onset_s + [-1e3], dtype=float),
            jnp.asarray(g.duration_s),
            scale * jnp.asarray(g.alpha_deg + [0.0]) * DEG,
            scale * jnp.asarray(g.beta_deg + [0.0]) * DEG,
        ),
        initial_state=x0,
        alpha_limits=jnp.asarray(cfg.limits.alpha_deg) * DEG,
        max_alpha_error=jnp.asarray(cfg.limits.max_alpha_error_deg * DEG),
        max_bank_error=jnp.asarray(cfg.limits.max_bank_error_deg * DEG),
        max_beta=jnp.asarray(cfg.limits.max_beta_deg * DEG),
        sample_period=s.sample_period_s,
    )


def _vehicle(path: str) -> ReentryVehicle:
    return load_vehicle_cached(path, load_reentry_vehicle)


def _command(table: _Table) -> TabulatedCommand:
    return TabulatedCommand(Schedule(jnp.asarray(table.time_s), jnp.asarray(table.value_deg) * DEG))
