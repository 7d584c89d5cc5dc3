# ruff: noqa: F722  (jaxtyping shape strings such as " 12" are not forward annotations)
"""Approach and landing of the re-entry vehicle under MIMO MRAC, thesis section 4.4.

The vehicle (HL-20, :mod:`jaxfc.vehicles.hl20`) is dropped from a carrier at low dynamic
pressure, pushes over to gain speed, pulls up, glides and flares, following open-loop
guidance programs of angle of attack ``alpha_c(t)`` and bank angle ``phi_c(t)``
(section 4.4.1); wind gusts may act in the alpha and beta channels (section 4.4.3). The
autopilot (:class:`~jaxfc.controllers.rlv_mrac.RLVAdaptiveAutopilot`) is designed on the
short-period and lateral-directional models of a trim (4.11, 4.23; ``jax.jacfwd``) and
flies the nonlinear 6-DoF model (4.1-4.7, :class:`~jaxfc.plants.rlv.RLVPlant`).

Signal flow::

    alpha_c, phi_c --> autopilot --(d_ail, d_e, d_rud)--> mixer --> 3 actuators
        ^                                                 (left/right elevon, rudder)
        |                                                       |
        +-- held full state + air data (alpha, beta) <-- 6-DoF plant <-- gusts

State ``y = {"plant" (12,), "actuator" (3, 2), "controller", "metrics" (4,)}``. Every
surface the autopilot moves has a nonlinear second-order actuator with position, rate
and acceleration limits (:class:`~jaxfc.actuators.SecondOrderActuator`, one per
surface); the body flaps are held at the mixer's offset. :class:`LandingLoop` is an
:class:`~jaxfc.system.AbstractSystem`, so a case runs with the same frame scan as every
other study, and a batch with :class:`~jaxfc.simulate.BatchedSystem`.

**Metrics** (:data:`LANDING_METRICS`, the loop's own declaration), each over every
integration step: ``tracking_iae`` = integral of
``|alpha_c - alpha| + |phi_c - phi| + |beta|`` (rad s), ``control_effort`` = integral of
the sum of the three actuated surfaces' magnitudes (rad s), ``time_on_position_limit`` /
``time_on_rate_limit`` = time with any of them on its limit (s),
``peak_surface_deflection`` = max over the three of ``|delta_i|`` (rad),
``peak_alpha`` = max ``|alpha|`` (rad), ``peak_surface_rate`` = max over the three of
``|delta_dot_i|`` (rad/s), ``peak_alpha_error`` = max ``|alpha_c - alpha|`` (rad).
:func:`table_metrics` adds the Table 4.2 quantities read off the per-frame history
(steady-state bank error, max sideslip, signed max elevon and rudder deflections) and
the pass/fail verdict.

**Divergence is a result** (:data:`LANDING_STATUS_CHECKS`). A case whose state stops
being finite, or whose alpha leaves the aerodynamic model's envelope, or whose alpha
error, bank error or sideslip exceeds its limit, is flagged (``Status``, in that order
of priority) and frozen; the rest of the batch flies on.
"""

from __future__ import annotations

import functools
import tomllib
from pathlib import Path
from typing import Annotated, Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree
from pydantic import Field, model_validator

from .actuators import SecondOrderActuator
from .adaptation import AbstractUpdateLaw, BarrierLaw, QuadraticLaw, RectangularProjectionLaw
from .commands import TabulatedCommand
from .config import (
    MAX_ACTUATOR_OMEGA_DT,
    ConfigError,
    FiniteFloat,
    NonNegFloat,
    PositiveFloat,
    _Strict,
    apply_overrides,
    resolve_vehicle_path,
    validate,
)
from .controllers.rlv_mrac import RLVAdaptiveAutopilot, channel_poles
from .linalg import solve_lyapunov
from .plants.rlv import RLVPlant, Wind
from .schedule import Schedule
from .simulate import BatchedSystem, frame_counts, simulate
from .system import (
    LIMIT_TOLERANCE,
    NON_FINITE,
    AbstractSystem,
    Metric,
    Status,
    StatusCheck,
    first_failure,
    integral_metrics,
)
from .trim import lateral_directional_model, short_period_model, trim
from .vehicles.hl20 import (
    ControlMixer,
    ReentryVehicle,
    load_reentry_vehicle,
    surfaces_to_effectors,
)

__all__ = [
    "ACTUATED_SURFACES",
    "CONTROLLERS",
    "GustTrain",
    "LANDING_METRICS",
    "LANDING_STATUS_CHECKS",
    "LandingConfig",
    "LandingLoop",
    "PERTURBATION_KEYS",
    "build_landing",
    "load_landing_config",
    "parse_landing_config",
    "perturbation_target",
    "perturbed_vehicle",
    "run_cases",
    "table_metrics",
]

Scalar = Float[Array, ""]
DEG = np.pi / 180.0

ACTUATED_SURFACES = ("left_wing_flap", "right_wing_flap", "rudder")
"""The surfaces the autopilot moves (``jaxfc.vehicles.hl20.SURFACES`` indices 0, 1, 2)."""
_ACTUATED = np.array([0, 1, 2])
CONTROLLERS = ("quadratic", "projection", "barrier")
"""The update laws compared in chapter 4: quadratic (3.26), rectangular projection
(4.40) and barrier Lyapunov (3.58)."""
_EFFECTOR_SYMBOLS = ("de", "da", "dr", "dfp", "dfn", "ddf")  # EFFECTORS order
_COEFFICIENT_KEYS = ("Cx", "Cy", "Cz", "Cl", "Cm", "Cn")  # COEFFICIENTS order
PERTURBATION_KEYS = (
    *_COEFFICIENT_KEYS,
    *(f"{c}_{e}" for c in _COEFFICIENT_KEYS for e in _EFFECTOR_SYMBOLS),
)
"""Every aerodynamic factor a perturbation can scale: ``Cx .. Cn`` (the datum) and
``<coefficient>_<effector>`` (an effector's increment), as in ``cases.perturbation``."""


# --------------------------------------------------------------------------------------
# Gusts
# --------------------------------------------------------------------------------------


class GustTrain(eqx.Module):
    """Discrete ``(1 - cos)`` gusts in the alpha and beta channels (section 4.4.3).

    Gust ``k`` adds ``A_k (1 - cos(2 pi (t - t_k) / T)) / 2`` on ``t_k <= t <= t_k + T``
    to the air-data alpha (and ``B_k ...`` to beta).

    Attributes:
        onset: ``(k,)`` start times, s. duration: ``T``, s.
        alpha: ``(k,)`` peak alpha gusts ``A_k``, rad. beta: ``(k,)`` peak beta gusts, rad.
    """

    onset: Float[Array, " k"]
    duration: Scalar
    alpha: Float[Array, " k"]
    beta: Float[Array, " k"]

    def shape(self, t: Scalar) -> Float[Array, " k"]:
        s = (t - self.onset) / self.duration
        inside = (s >= 0.0) & (s <= 1.0)
        return jnp.where(inside, 0.5 * (1.0 - jnp.cos(2.0 * jnp.pi * s)), 0.0)

    def __call__(self, t: Scalar) -> Wind:
        w = self.shape(t)
        return Wind(jnp.zeros(3), w @ self.alpha, w @ self.beta)


# --------------------------------------------------------------------------------------
# Closed loop
# --------------------------------------------------------------------------------------

# ``alpha_c, phi_c`` the guidance commands, ``alpha, beta`` the air-data angles, ``phi``
# the bank angle; ``delta_i`` the three actuated surfaces (ACTUATED_SURFACES), ``L_i``
# and ``R_i`` their position and rate limits (less LIMIT_TOLERANCE of them).
LANDING_METRICS = (
    Metric(
        "tracking_iae",
        "integral",
        "rad s",
        "deg s",
        True,
        "integral of |alpha_c - alpha| + |phi_c - phi| + |beta|",
    ),
    Metric("control_effort", "integral", "rad s", "deg s", True, "integral of sum_i |delta_i|"),
    Metric("time_on_position_limit", "integral", "s", "s", False, "time with any |delta_i| >= L_i"),
    Metric("time_on_rate_limit", "integral", "s", "s", False, "time with any |delta_dot_i| >= R_i"),
    Metric("peak_surface_deflection", "peak", "rad", "deg", True, "max of max_i |delta_i|"),
    Metric("peak_alpha", "peak", "rad", "deg", True, "max |alpha|"),
    Metric("peak_surface_rate", "peak", "rad/s", "deg/s", True, "max of max_i |delta_dot_i|"),
    Metric("peak_alpha_error", "peak", "rad", "deg", True, "max |alpha_c - alpha|"),
)
"""The landing loop's metrics: the integrands of its ``"metrics"`` state and its peak
signals, in this order."""

LANDING_STATUS_CHECKS = (
    NON_FINITE,
    StatusCheck(
        Status.ANGLE_OF_ATTACK_EXCEEDED, "alpha left the aerodynamic envelope alpha_limits"
    ),
    StatusCheck(
        Status.ATTITUDE_ERROR_EXCEEDED,
        "|alpha_c - alpha| > max_alpha_error, |phi_c - phi| > max_bank_error or |beta| > max_beta",
    ),
)
"""The landing loop's frame-end checks, in priority order."""


class LandingLoop(AbstractSystem):
    """6-DoF plant + mixer + surface actuators + MIMO MRAC + guidance + gusts.

    Attributes:
        plant: the nonlinear 6-DoF model (4.1-4.7).
        mixer: demands ``(d_ail, d_e, d_rud)`` -> surfaces (elevons, rudder).
        actuators: one :class:`SecondOrderActuator` whose leaves have shape ``(3,)``, the
            three actuated surfaces (``ACTUATED_SURFACES``).
        autopilot: the MIMO MRAC.
        alpha_command, bank_command: guidance programs (rad).
        gusts: alpha/beta gusts.
        initial_state: ``(12,)`` plant state at the drop.
        alpha_limits: ``(2,)`` rad; leaving this envelope is a divergence.
        max_alpha_error, max_bank_error, max_beta: rad; exceeding one is a divergence.
        sample_period: static, s: the autopilot's frame.

    It is an :class:`~jaxfc.system.AbstractSystem` with the metrics
    :data:`LANDING_METRICS` and the status checks :data:`LANDING_STATUS_CHECKS`.
    """

    metrics: ClassVar[tuple[Metric, ...]] = LANDING_METRICS
    status_checks: ClassVar[tuple[StatusCheck, ...]] = LANDING_STATUS_CHECKS

    plant: RLVPlant
    mixer: ControlMixer
    actuators: SecondOrderActuator
    autopilot: RLVAdaptiveAutopilot
    alpha_command: TabulatedCommand
    bank_command: TabulatedCommand
    gusts: GustTrain
    initial_state: Float[Array, " 12"]
    alpha_limits: Float[Array, " 2"]
    max_alpha_error: Scalar
    max_bank_error: Scalar
    max_beta: Scalar
    sample_period: float = eqx.field(static=True)

    # -- jaxfc.system.AbstractSystem ---------------------------------------------------

    def init(self) -> PyTree[Array]:
        x0 = self.initial_state
        _, alpha, beta = self.plant.air_data(x0, self.gusts(jnp.zeros(())))
        x_lon, x_lat = self.autopilot.channel_states(x0, alpha, beta, jnp.zeros(3))
        return {
            "plant": x0,
            "actuator": jnp.zeros((3, 2)),
            "controller": self.autopilot.init(x_lon, x_lat),
            "metrics": jnp.zeros(len(integral_metrics(self.metrics))),
        }

    def sample_noise(self, key, num_frames: int):
        del key  # full-state feedback without sensor noise (section 4.4)
        return jnp.zeros((num_frames, 0))

    def measure(self, t: Scalar, y, noise) -> Float[Array, " 15"]:
        """The held measurement: the plant state, its air-data alpha and beta (4.9) and
        the dynamic pressure (Pa)."""
        x = y["plant"]
        airspeed, alpha, beta = self.plant.air_data(x, self.gusts(t))
        qbar = 0.5 * self.plant.atmosphere.density(x[11]) * airspeed**2
        return jnp.concatenate([x, jnp.stack([alpha, beta, qbar])])

    def commands(self, t: Scalar) -> Float[Array, " 2"]:
        """``(alpha_c, phi_c)``, rad."""
        return jnp.stack([self.alpha_command(t), self.bank_command(t)])

    def _channels(self, y, meas):
        return self.autopilot.channel_states(
            meas[:12], meas[12], meas[13], y["controller"]["integral"]
        )

    def surfaces(self, y) -> Float[Array, " 7"]:
        """All seven surface deflections: actuated ones from the actuators, rad."""
        act = jax.vmap(SecondOrderActuator.deflection)(self.actuators, y["actuator"])
        return self.mixer.surface_offset.at[_ACTUATED].set(act)

    def surface_rates(self, y) -> Float[Array, " 3"]:
        return jax.vmap(SecondOrderActuator.rate)(self.actuators, y["actuator"])

    def demand(self, t: Scalar, y, meas) -> Float[Array, " 3"]:
        x_lon, x_lat = self._channels(y, meas)
        return self.autopilot.demand(t, y["controller"], x_lon, x_lat, self.commands(t), meas[14])

    def vector_field(self, t: Scalar, y, meas):
        x = y["plant"]
        cmd = self.commands(t)
        x_lon, x_lat = self._channels(y, meas)
        demand = self.autopilot.demand(t, y["controller"], x_lon, x_lat, cmd, meas[14])
        surface_cmd = self.mixer.surfaces(demand)[_ACTUATED]
        act_dot = jax.vmap(SecondOrderActuator.derivative)(
            self.actuators, y["actuator"], surface_cmd
        )
        surfaces = self.surfaces(y)
        x_dot = self.plant.derivative(t, x, surfaces_to_effectors(surfaces), self.gusts(t))
        _, alpha, beta = self.plant.air_data(x, self.gusts(t))
        act = surfaces[_ACTUATED]
        on_position = jnp.any(jnp.abs(act) >= self.actuators.position_limit * (1 - LIMIT_TOLERANCE))
        on_rate = jnp.any(
            jnp.abs(self.surface_rates(y)) >= self.actuators.rate_limit * (1 - LIMIT_TOLERANCE)
        )
        metrics_dot = jnp.stack(  # the integrands of LANDING_METRICS, in order
            [
                jnp.abs(cmd[0] - alpha) + jnp.abs(cmd[1] - x[6]) + jnp.abs(beta),
                jnp.sum(jnp.abs(act)),
                on_position.astype(x.dtype),
                on_rate.astype(x.dtype),
            ]
        )
        return {
            "plant": x_dot,
            "actuator": act_dot,
            "controller": self.autopilot.derivative(t, y["controller"], x_lon, x_lat, cmd),
            "metrics": metrics_dot,
        }

    def errors(self, t: Scalar, y) -> Float[Array, " 4"]:
        """``(alpha, alpha_c - alpha, phi_c - phi, beta)``, rad (air-data angles)."""
        x = y["plant"]
        _, alpha, beta = self.plant.air_data(x, self.gusts(t))
        cmd = self.commands(t)
        return jnp.stack([alpha, cmd[0] - alpha, cmd[1] - x[6], beta])

    def peak_signals(self, t: Scalar, y) -> Float[Array, " 4"]:
        """``[max_i |delta_i|, |alpha|, max_i |delta_dot_i|, |alpha_c - alpha|]`` (rad,
        rad/s), the peak metrics of :data:`LANDING_METRICS` in order."""
        err = self.errors(t, y)
        return jnp.stack(
            [
                jnp.max(jnp.abs(self.surfaces(y)[_ACTUATED])),
                jnp.abs(err[0]),
                jnp.max(jnp.abs(self.surface_rates(y))),
                jnp.abs(err[1]),
            ]
        )

    def status(self, t: Scalar, y) -> Array:
        """The :class:`~jaxfc.system.Status` code of ``y`` (int32), by
        :data:`LANDING_STATUS_CHECKS`: non-finite, then the alpha envelope, then the error
        limits."""
        alpha, e_alpha, e_phi, beta = self.errors(t, y)
        exceeded = {
            Status.ANGLE_OF_ATTACK_EXCEEDED: (alpha < self.alpha_limits[0])
            | (alpha > self.alpha_limits[1]),
            Status.ATTITUDE_ERROR_EXCEEDED: (jnp.abs(e_alpha) > self.max_alpha_error)
            | (jnp.abs(e_phi) > self.max_bank_error)
            | (jnp.abs(beta) > self.max_beta),
        }
        return first_failure(y, self.status_checks, exceeded)

    def record(self, t: Scalar, y, meas) -> dict[str, Array]:
        """Signals for time histories (SI)."""
        x = y["plant"]
        airspeed, alpha, beta = self.plant.air_data(x, self.gusts(t))
        cmd = self.commands(t)
        wind = self.gusts(t)
        out = {
            "alpha": alpha,
            "alpha_command": cmd[0],
            "beta": beta,
            "phi": x[6],
            "phi_command": cmd[1],
            "theta": x[7],
            "p": x[3],
            "q": x[4],
            "r": x[5],
            "airspeed": airspeed,
            "altitude": x[11],
            "dynamic_pressure": 0.5 * self.plant.atmosphere.density(x[11]) * airspeed**2,
            "surfaces": self.surfaces(y)[_ACTUATED],
            "demand": self.demand(t, y, meas),
            "gust_alpha": wind.gust_alpha,
            "gust_beta": wind.gust_beta,
        }
        out.update(self.autopilot.signals(y["controller"]))
        return out


# --------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------


class _Table(_Strict):
    time_s: list[FiniteFloat]
    value_deg: list[FiniteFloat]


class ScenarioSection(_Strict):
    vehicle: str = "hl20"
    t_final_s: PositiveFloat = 60.0
    dt_s: PositiveFloat = 0.005
    sample_period_s: PositiveFloat = 0.01
    drop_altitude_m: PositiveFloat = 4500.0
    drop_airspeed_m_s: PositiveFloat = 100.0
    drop_flight_path_angle_deg: Annotated[float, Field(ge=-60, le=30)] = 0.0
    drop_alpha_deg: Annotated[float, Field(ge=-10, le=30)] = 10.0


class CommandsSection(_Strict):
    alpha: _Table
    bank: _Table


class GustSection(_Strict):
    onset_s: list[FiniteFloat] = []
    duration_s: PositiveFloat = 2.0
    alpha_deg: list[FiniteFloat] = []
    beta_deg: list[FiniteFloat] = []


class ActuatorSection(_Strict):
    natural_frequency_rad_s: PositiveFloat = 30.0
    damping: PositiveFloat = 0.7
    rate_limit_deg_s: PositiveFloat = 60.0
    acceleration_limit_deg_s2: PositiveFloat = 1500.0


class DesignSection(_Strict):
    altitude_m: PositiveFloat = 3000.0
    airspeed_m_s: PositiveFloat = 150.0
    max_dynamic_pressure_scale: Annotated[float, Field(ge=1, allow_inf_nan=False)] = 4.0


class ChannelPoles(_Strict):
    omega_rad_s: PositiveFloat
    zeta: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)]
    integral_pole_rad_s: PositiveFloat


class ReferenceSection(_Strict):
    alpha: ChannelPoles
    bank: ChannelPoles
    beta: ChannelPoles
    q_weight: PositiveFloat = 1.0


class _LawCommon(_Strict):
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


class QuadraticSection(_LawCommon):
    pass


class ProjectionSection(_LawCommon):
    bound_fraction: PositiveFloat = 1.0
    bound_floor: PositiveFloat = 0.2
    delta_fraction: Annotated[float, Field(gt=0, lt=0.5, allow_inf_nan=False)] = 0.1


class BarrierSection(_LawCommon):
    f_max: PositiveFloat
    error_weight_longitudinal: list[NonNegFloat]
    error_weight_lateral: list[NonNegFloat]


class ControllersSection(_Strict):
    quadratic: QuadraticSection
    projection: ProjectionSection
    barrier: BarrierSection


class LimitsSection(_Strict):
    alpha_deg: list[FiniteFloat] = [-10.0, 30.0]
    max_alpha_error_deg: PositiveFloat = 10.0
    max_bank_error_deg: PositiveFloat = 45.0
    max_beta_deg: PositiveFloat = 10.0
    steady_bank_settle_s: NonNegFloat = 2.0


class CaseSection(_Strict):
    name: str
    remark: str = ""
    perturbation: dict[str, Annotated[float, Field(gt=-1, allow_inf_nan=False)]] = {}


class LandingConfig(_Strict):
    """A validated approach-and-landing study (see ``configs/landing/approach.toml``)."""

    scenario: ScenarioSection = ScenarioSection()
    commands: CommandsSection
    gusts: GustSection = GustSection()
    actuator: ActuatorSection = ActuatorSection()
    design: DesignSection = DesignSection()
    reference: ReferenceSection
    controllers: ControllersSection
    limits: LimitsSection = LimitsSection()
    cases: list[CaseSection] = [CaseSection(name="nominal")]

    def case(self, name: str) -> CaseSection:
        for c in self.cases:
            if c.name == name:
                return c
        raise ConfigError(f"no case named {name!r}; cases: {[c.name for c in self.cases]}")


def perturbation_target(key: str) -> tuple[str, tuple[int, ...]]:
    """``"Cm"`` -> datum factor of Cm; ``"Cl_da"`` -> control factor (aileron, Cl): the
    factor array and the index a key of :data:`PERTURBATION_KEYS` scales (``KeyError``
    for any other key)."""
    coef, _, effector = key.partition("_")
    if coef not in _COEFFICIENT_KEYS or (effector and effector not in _EFFECTOR_SYMBOLS):
        raise KeyError(key)
    j = _COEFFICIENT_KEYS.index(coef)
    if not effector:
        return "datum", (j,)
    return "control", (_EFFECTOR_SYMBOLS.index(effector), j)


def _check_rules(cfg: LandingConfig, source: str) -> None:
    s = cfg.scenario
    try:
        frame_counts(s.t_final_s, s.dt_s, s.sample_period_s)
    except ValueError as err:
        raise ConfigError(f"{source}: scenario: {err}") from None
    omega_dt = cfg.actuator.natural_frequency_rad_s * s.dt_s
    if omega_dt > MAX_ACTUATOR_OMEGA_DT:
        raise ConfigError(
            f"{source}: scenario.dt_s = {s.dt_s}: too large for the actuator bandwidth "
            f"actuator.natural_frequency_rad_s = {cfg.actuator.natural_frequency_rad_s} "
            f"(omega dt = {omega_dt:.3g}; the rule is omega dt <= {MAX_ACTUATOR_OMEGA_DT})"
        )
    for name in ("alpha", "bank"):
        table = getattr(cfg.commands, name)
        _check_table(source, f"commands.{name}", table.time_s, table.value_deg)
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
                    f"one of {list(_COEFFICIENT_KEYS)} (the datum) or <coefficient>_<effector> "
                    f"with an effector of {list(_EFFECTOR_SYMBOLS)}, e.g. Cm_de"
                ) from None
    bank, beta = cfg.reference.bank, cfg.reference.beta
    if np.isclose(bank.integral_pole_rad_s, beta.integral_pole_rad_s):
        raise ConfigError(
            f"{source}: reference.bank.integral_pole_rad_s = reference.beta."
            f"integral_pole_rad_s = {bank.integral_pole_rad_s}: the lateral poles must be "
            "distinct for the two-input pole placement"
        )


def _check_table(source, name, knots, values):
    from .schedule import check_table

    try:
        check_table(name, knots, values)
    except ValueError as err:
        raise ConfigError(f"{source}: {err}") from None


def parse_landing_config(data: dict[str, Any], source: str = "landing config") -> LandingConfig:
    """Validate a landing-study mapping; :class:`~jaxfc.config.ConfigError` on any rule."""
    return validate(LandingConfig, data, source, _check_rules)


def load_landing_config(path: str | Path, overrides: list[str] | None = None) -> LandingConfig:
    """Read, override (``section.key=value``) and validate a landing-study TOML file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"landing config file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path.name}: not valid TOML: {err}") from None
    data = apply_overrides(data, overrides or [])
    cfg = parse_landing_config(data, source=path.name)
    vehicle = str(resolve_vehicle_path(cfg.scenario.vehicle, path.parent))
    return cfg.model_copy(update={"scenario": cfg.scenario.model_copy(update={"vehicle": vehicle})})


# --------------------------------------------------------------------------------------
# Build
# --------------------------------------------------------------------------------------


def perturbed_vehicle(vehicle: ReentryVehicle, perturbation: dict[str, float]) -> ReentryVehicle:
    """The vehicle with aerodynamic factors ``1 + fraction`` (Table 4.1).

    Keys: ``Cx, Cy, Cz, Cl, Cm, Cn`` scale the datum coefficient (the bare airframe);
    ``<coefficient>_<effector>`` (effector ``de, da, dr, dfp, dfn, ddf`` of
    ``jaxfc.vehicles.hl20.EFFECTORS``) scales that effector's increment of that
    coefficient, e.g. ``Cm_de`` the elevator's pitching moment, ``Cl_da`` the elevons'
    differential rolling moment.
    """
    aero = vehicle.aero
    datum, control = np.asarray(aero.datum_factor).copy(), np.asarray(aero.control_factor).copy()
    for key, fraction in perturbation.items():
        kind, index = perturbation_target(key)
        (datum if kind == "datum" else control)[index] *= 1.0 + fraction
    aero = eqx.tree_at(
        lambda a: (a.datum_factor, a.control_factor),
        aero,
        (jnp.asarray(datum), jnp.asarray(control)),
    )
    return eqx.tree_at(lambda v: v.aero, vehicle, aero)


def _rates(values: list[float], n: int) -> jnp.ndarray:
    return jnp.full(n, values[0]) if len(values) == 1 else jnp.asarray(values, dtype=float)


def _law_factory(cfg: LandingConfig, controller: str):
    """``(channel, design) -> update law`` for :meth:`RLVAdaptiveAutopilot.design`."""
    section = getattr(cfg.controllers, controller)

    def make(channel: str, design: dict) -> AbstractUpdateLaw:
        p = design["theta"].shape[0]
        gamma = _rates(getattr(section, f"gamma_{channel}"), p)
        if controller == "quadratic":
            return QuadraticLaw(gamma)
        if controller == "projection":
            theta0 = design["theta"]
            half = section.bound_fraction * np.abs(theta0) + section.bound_floor
            try:
                law = RectangularProjectionLaw(
                    QuadraticLaw(gamma),
                    theta0 - half,
                    theta0 + half,
                    section.delta_fraction * half,
                )
                law.check_inside(theta0, "initial gains")
            except ValueError as err:
                raise ConfigError(
                    f"controllers.projection (bound_fraction = {section.bound_fraction}, "
                    f"bound_floor = {section.bound_floor}), {channel} channel: {err}"
                ) from None
            return law
        weights = getattr(section, f"error_weight_{channel}")
        m_weight = solve_lyapunov(jnp.asarray(design["a_m"]), jnp.diag(jnp.asarray(weights)))
        return BarrierLaw(gamma, m_weight, jnp.asarray(section.f_max))

    return make


def build_landing(
    cfg: LandingConfig,
    controller: str,
    case: str = "nominal",
    *,
    gusts: bool = True,
    design_vehicle: ReentryVehicle | None = None,
) -> LandingLoop:
    """One closed loop: ``controller`` (one of :data:`CONTROLLERS`) on the vehicle of
    ``case`` (its Table 4.1 perturbation), designed on the nominal vehicle's trim.

    Args:
        cfg: the validated config.
        controller: ``"quadratic"``, ``"projection"`` or ``"barrier"``.
        case: a case name of ``cfg.cases``.
        gusts: False drops the configured gusts.
        design_vehicle: the vehicle the autopilot is designed on (default: the nominal
            one from ``cfg.scenario.vehicle``).
    """
    if controller not in CONTROLLERS:
        raise ConfigError(f"controller = {controller!r}: must be one of {list(CONTROLLERS)}")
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
    vehicle = perturbed_vehicle(nominal, cfg.case(case).perturbation)
    a = cfg.actuator
    limits = np.abs(np.asarray(nominal.surface_limits)[_ACTUATED]).min(axis=1)
    actuators = SecondOrderActuator(
        natural_frequency=jnp.full(3, a.natural_frequency_rad_s),
        damping=jnp.full(3, a.damping),
        position_limit=jnp.asarray(limits),
        rate_limit=jnp.full(3, a.rate_limit_deg_s * DEG),
        acceleration_limit=jnp.full(3, a.acceleration_limit_deg_s2 * DEG),
    )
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


@functools.lru_cache(maxsize=4)
def _vehicle(path: str) -> ReentryVehicle:
    return load_reentry_vehicle(path)


def _command(table: _Table) -> TabulatedCommand:
    return TabulatedCommand(Schedule(jnp.asarray(table.time_s), jnp.asarray(table.value_deg) * DEG))


# --------------------------------------------------------------------------------------
# Runs and metrics
# --------------------------------------------------------------------------------------


def run_cases(cfg: LandingConfig, loops: list[LandingLoop], t_final: float | None = None):
    """Fly ``loops`` (same structure: same controller kind) as ONE batched solve.

    Returns the :class:`~jaxfc.simulate.SimulationResult` with a leading case axis and
    per-frame histories.
    """
    t_final = cfg.scenario.t_final_s if t_final is None else t_final
    batch = BatchedSystem.stacked(loops)
    keys = jax.random.split(jax.random.PRNGKey(0), len(loops))
    return _fly(batch, keys, float(t_final), float(cfg.scenario.dt_s))


@eqx.filter_jit
def _fly(batch, keys, t_final: float, dt: float):
    # One compilation per batch structure (controller kind, batch size, horizon, step).
    return simulate(batch, keys, t_final, dt, "heun", save_history=True)


def _steady_windows(times: np.ndarray, command: np.ndarray, settle: float) -> np.ndarray:
    """Frames where the command has been constant for at least ``settle`` seconds."""
    changing = np.abs(np.gradient(command, times)) > 1e-9
    last_change = np.maximum.accumulate(np.where(changing, times, -np.inf))
    return (~changing) & (times - last_change >= settle) & (times - times[0] >= settle)


def table_metrics(cfg: LandingConfig, result, index: int | None = None) -> dict[str, Any]:
    """Table 4.2 quantities of one case (degrees, seconds) and its verdict.

    The maximum alpha error, the times on the limits and the peak surface rate are the
    loop's metrics (:data:`LANDING_METRICS`); the rest is read off the per-frame history.

    Args:
        cfg: the config (settling time, surface limits are read from the loop's run).
        result: a :class:`~jaxfc.simulate.SimulationResult` (batched: give ``index``).
        index: the case in a batched result.
    """

    def pick(a):
        a = np.asarray(a)
        return a if index is None else a[index]

    h = {k: pick(v) if k != "t" else np.asarray(v) for k, v in result.history.items()}
    status = Status(int(pick(result.status)))
    fail_time = float(pick(result.fail_time))
    ok = status == Status.OK
    t = h["t"]
    flown = t <= (fail_time if not ok else np.inf)
    steady = _steady_windows(t, h["phi_command"], cfg.limits.steady_bank_settle_s) & flown
    e_phi = np.abs(h["phi_command"] - h["phi"])
    elevons = h["surfaces"][:, :2]
    rudder = h["surfaces"][:, 2]

    def signed_peak(x):
        x = x[flown].reshape(-1)
        return float(np.degrees(x[np.argmax(np.abs(x))])) if x.size else float("nan")

    metrics = {name: float(pick(v)) for name, v in result.metrics.items()}
    out = {
        "passed": bool(ok),
        "status": status.reason,
        "fail_time_s": fail_time,
        "max_alpha_error_deg": float(np.degrees(metrics["peak_alpha_error"])),
        "steady_bank_error_deg": (
            float(np.degrees(e_phi[steady].max())) if steady.any() else float("nan")
        ),
        "max_beta_deg": float(np.degrees(np.abs(h["beta"][flown]).max())),
        "max_elevon_deg": signed_peak(elevons),
        "max_rudder_deg": signed_peak(rudder),
        "time_on_position_limit_s": metrics["time_on_position_limit"],
        "time_on_rate_limit_s": metrics["time_on_rate_limit"],
        "peak_surface_rate_deg_s": float(np.degrees(metrics["peak_surface_rate"])),
        "final_altitude_m": float(h["altitude"][flown][-1]),
        "final_airspeed_m_s": float(h["airspeed"][flown][-1]),
    }
    out["remark"] = _remark(out, ok, status, fail_time, h, flown, cfg)
    return out


def _remark(out, ok, status, fail_time, h, flown, cfg) -> str:
    if not ok:
        last = np.flatnonzero(flown)[-1]
        what = {
            "alpha error": abs(h["alpha_command"][last] - h["alpha"][last])
            / (cfg.limits.max_alpha_error_deg * DEG),
            "bank error": abs(h["phi_command"][last] - h["phi"][last])
            / (cfg.limits.max_bank_error_deg * DEG),
            "sideslip": abs(h["beta"][last]) / (cfg.limits.max_beta_deg * DEG),
        }
        worst = max(what, key=what.get)
        detail = worst if status == Status.ATTITUDE_ERROR_EXCEEDED else status.reason
        return f"failed at {fail_time:.2f} s: {detail} (loss of control)"
    if out["final_altitude_m"] < 0.0:
        return "flew below ground level (the open-loop guidance does not re-plan)"
    if out["time_on_position_limit_s"] > 0.0:
        return f"control saturated ({out['time_on_position_limit_s']:.2f} s on position limits)"
    if out["time_on_rate_limit_s"] > 0.0:
        return f"rate limited ({out['time_on_rate_limit_s']:.2f} s on rate limits)"
    return "normal"
