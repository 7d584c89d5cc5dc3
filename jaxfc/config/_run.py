"""Run configurations: files -> validated, frozen objects, before anything is traced.

A run config (TOML) describes one closed-loop run: vehicle, plant model, perturbation,
actuator, sensors, command, wind, controller, horizon, step and seed. It is parsed with
pydantic (unknown keys and wrong types are rejected with the field's path), then checked
against the physical rules pydantic cannot see (a Hurwitz reference model, a step small
enough for the actuator, tables that increase). Every error is a :class:`ConfigError`
naming the field, the value and the rule.

Units are in the key names (``_deg``, ``_s``, ``_rad_s``, ...); degrees are converted to
radians once, in :mod:`jaxfc.config`.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, create_model, model_validator

from ..components._actuators import SecondOrderActuator
from ..components._turbulence import EXCEEDANCE_PROBABILITIES, TURBULENCE_LEVELS
from ..sim._linalg import is_hurwitz
from ..vehicles._launch_vehicle import PERTURBATIONS, VehiclePerturbation
from ._base import (
    ConfigError,
    FiniteFloat,
    NonNegFloat,
    PositiveFloat,
    StrictModel,
    check_actuator_step,
    check_frames,
    check_increasing,
    load_file,
    resolve_vehicle_path,
    resolve_wind_path,
    validate,
)
from ._laws import UPDATE_LAWS
from ._sections import SecondOrderActuatorSection


class RunSection(StrictModel):
    name: str = "run"
    t_final_s: PositiveFloat = 100.0
    dt_s: PositiveFloat = 0.001
    solver: Literal["euler", "heun", "midpoint", "ralston", "bosh3", "tsit5"] = "heun"
    seed: Annotated[int, Field(ge=0)] = 0
    save_history: bool = True
    # Floating-point precision of the flight (jax.enable_x64 while building and flying):
    # "float64" for long horizons or for verification.
    precision: Literal["float32", "float64"] = "float32"


class VehicleSection(StrictModel):
    file: str = "slv_generic"
    plant: Literal["simplified", "rigid", "flexible"] = "rigid"


def _fraction(p: VehiclePerturbation):
    if p.minimum is None:
        return FiniteFloat, Field(0.0, description=p.description)
    bound = {"ge" if p.inclusive else "gt": p.minimum}
    return Annotated[float, Field(allow_inf_nan=False, **bound)], Field(
        0.0, description=p.description
    )


PerturbationSection = create_model(
    "PerturbationSection",
    __base__=StrictModel,
    __doc__="Fractional perturbations of the vehicle's physical quantities (0.1 = +10 %); "
    "one key per entry of jaxfc.vehicles.PERTURBATIONS (slosh and bending keys need a "
    "vehicle with those sections).",
    **{name: _fraction(p) for name, p in PERTURBATIONS.items()},
)


class ActuatorSection(SecondOrderActuatorSection):
    """The nozzle's gimbal actuator, with its own position limit, and an optional
    transport delay of its command (:class:`~jaxfc.components.TransportDelay`):
    ``delay_s`` (s, >= 0) and ``delay_buffer_s``, the longest delay its buffer holds (s;
    default ``delay_s``, rounded up to whole frames; set it to disperse ``delay`` in a
    study). Neither set, or ``delay_s = 0`` without a buffer: no delay element."""

    natural_frequency_rad_s: PositiveFloat = 50.0
    damping: PositiveFloat = 0.7
    position_limit_deg: PositiveFloat = 8.0
    rate_limit_deg_s: PositiveFloat = 10.0
    acceleration_limit_deg_s2: PositiveFloat = 1000.0
    delay_s: NonNegFloat | None = None
    delay_buffer_s: PositiveFloat | None = None

    def actuator(self) -> SecondOrderActuator:
        return self.build(np.radians(self.position_limit_deg))


class SensorSection(StrictModel):
    sample_rate_hz: PositiveFloat = 100.0
    rate_noise_deg_s: NonNegFloat = 0.05
    attitude_noise_deg: NonNegFloat = 0.0


class ZeroCommand(StrictModel):
    kind: Literal["zero"]


class RampCommandSection(StrictModel):
    kind: Literal["ramp"]
    start_s: NonNegFloat = 0.0
    rate_deg_s: FiniteFloat = 0.1
    duration_s: PositiveFloat = 100.0


class GuidanceCommandSection(StrictModel):
    kind: Literal["guidance"]
    time_s: list[FiniteFloat]
    attitude_deg: list[FiniteFloat]


CommandSection = Annotated[
    ZeroCommand | RampCommandSection | GuidanceCommandSection, Field(discriminator="kind")
]


class NoWindSection(StrictModel):
    kind: Literal["none"]


class SyntheticWindSection(StrictModel):
    """Shears and a gust placed in flight time (``*_s`` keys) or, with
    ``placement = "altitude"``, the same keys read as altitudes in metres on the nominal
    trajectory (converted to times when the wind is built), and an optional
    ``[wind.turbulence]`` table of Dryden turbulence added on top, brought in linearly
    from zero at lift-off to its full value at ``turbulence_fade_in_s`` (s, default 10; 0:
    full from lift-off)."""

    kind: Literal["synthetic"]
    placement: Literal["time", "altitude"] = "time"
    shear_start_s: list[NonNegFloat] = []
    shear_end_s: list[NonNegFloat] = []
    shear_delta_m_s: list[FiniteFloat] = []
    gust_start_s: NonNegFloat = 50.0
    gust_length_m: PositiveFloat = 1000.0
    gust_amplitude_m_s: FiniteFloat = 0.0
    turbulence: TurbulenceSection | None = None
    # None: the default, 10 s (left out of the resolved config, so that a synthetic wind
    # without turbulence resolves and hashes as it did before the key existed).
    turbulence_fade_in_s: NonNegFloat | None = None

    @model_validator(mode="after")
    def _shears(self):
        n = {len(self.shear_start_s), len(self.shear_end_s), len(self.shear_delta_m_s)}
        if len(n) != 1:
            raise ValueError(
                "shear_start_s, shear_end_s and shear_delta_m_s must have the same length, got "
                f"{len(self.shear_start_s)}, {len(self.shear_end_s)}, {len(self.shear_delta_m_s)}"
            )
        for i, (a, b) in enumerate(zip(self.shear_start_s, self.shear_end_s, strict=True)):
            if not b > a:
                raise ValueError(f"shear {i}: shear_end_s ({b}) must be after shear_start_s ({a})")
        return self


class _TurbulenceKeys(StrictModel):
    """Dryden turbulence (:mod:`jaxfc.components`, MIL-F-8785C): exactly one of

    * ``level``: ``"light"``, ``"moderate"`` or ``"severe"`` (W20 = 15, 30, 45 kt below
      1000 ft; the high-altitude intensity of probability of exceedance 1e-2, 1e-3, 1e-5);
    * ``probability_of_exceedance``: one of the standard's 0.2, 0.1, 1e-2 .. 1e-6 for the
      high-altitude intensity, with ``wind_speed_20ft_m_s`` for the low-altitude one
      (needed unless the probability is a level's, whose W20 is the default);
    * ``sigma_m_s``: the intensity override, one intensity (m/s) at every altitude;

    and ``intensity_factor`` (default 1) on the intensity at every altitude.
    """

    level: Literal["light", "moderate", "severe"] | None = None
    probability_of_exceedance: PositiveFloat | None = None
    wind_speed_20ft_m_s: NonNegFloat | None = None
    sigma_m_s: NonNegFloat | None = None
    intensity_factor: NonNegFloat = 1.0


class TurbulenceSection(_TurbulenceKeys):
    """``[wind.turbulence]`` of a profile or synthetic wind: turbulence on top of it."""


SyntheticWindSection.model_rebuild()


class DrydenWindSection(_TurbulenceKeys):
    """Dryden turbulence alone (no mean wind); the keys of :class:`TurbulenceSection`,
    and ``fade_in_s`` (see :class:`ProfileWindSection`)."""

    kind: Literal["dryden"]
    fade_in_s: NonNegFloat = 10.0


class ProfileWindSection(StrictModel):
    """A profile of a wind-profile set flown on the nominal trajectory
    (:mod:`jaxfc.components`): ``file`` a profile file (a path, relative to the config
    file, or a name of the shipped ``configs/winds/``), ``profile`` its name or index
    (0 = the first), ``scale`` a factor on its speeds, ``azimuth_deg`` the flight azimuth
    (clockwise from north; needed when the profile gives directions), and an optional
    ``[wind.turbulence]`` table added on top. ``fade_in_s``: the wind (profile and
    turbulence) rises linearly from zero at lift-off to its full value at this time (s;
    0: full from lift-off), since ``alpha_w = -V_w / V`` at the few m/s of the first
    seconds would be of the order of a radian."""

    kind: Literal["profile"]
    file: str
    profile: str | Annotated[int, Field(ge=0, strict=True)] = 0
    scale: FiniteFloat = 1.0
    azimuth_deg: FiniteFloat | None = None
    fade_in_s: NonNegFloat = 10.0
    turbulence: TurbulenceSection | None = None


WindSection = Annotated[
    NoWindSection | SyntheticWindSection | DrydenWindSection | ProfileWindSection,
    Field(discriminator="kind"),
]


# A pole-placement number: a constant, or its values at controller.reference_time_s.
Scheduled = FiniteFloat | list[FiniteFloat]
SCHEDULED_KEYS = ("omega_rad_s", "zeta", "integral_pole_rad_s")


class _PoleSection(StrictModel):
    """The closed-loop (gain-scheduled) or reference-model (adaptive) poles: a second-order
    pair ``(omega_rad_s, zeta)`` and, for the PIDs, a real pole ``integral_pole_rad_s``.

    Each is a number (constant over the flight) or a list of values at the flight times
    ``reference_time_s`` (s, strictly increasing), interpolated linearly and held beyond
    the ends: the time-varying reference model ``omega_m(t), zeta_m(t)`` of section 3.5.
    """

    omega_rad_s: Scheduled = 3.5
    zeta: Scheduled = 0.7
    integral_pole_rad_s: Scheduled = 0.5
    reference_time_s: list[FiniteFloat] | None = None

    def pole_values(self, key: str, t: float) -> float:
        """The value of ``key`` (one of :data:`SCHEDULED_KEYS`) at flight time ``t`` (s)."""
        v = getattr(self, key)
        return float(np.interp(t, self.reference_time_s, v)) if isinstance(v, list) else float(v)


class GainScheduledSection(_PoleSection):
    kind: Literal["gain_scheduled_pd", "gain_scheduled_pid"]
    design_interval_s: PositiveFloat = 1.0


class SaturationAvoidanceSection(StrictModel):
    """Positive mu-modification (eq. 3.59-3.73): the adaptive command is blended with the
    output of the controller's own actuator model kept inside the *safe* limits by
    projection, and the reference model told the deficiency of the applied deflection.

    ``position_limit_deg`` and ``rate_limit_deg_s`` are the safe limits (inside the
    actuator's physical ones); ``mu`` >= 0 weighs the safe command (3.67); ``gamma_u`` is
    the adaptation rate of the deficiency gain (3.73); ``epsilon`` the projection's
    annulus (3.63); ``projection_weight`` its normalised weight (position, rate).
    """

    position_limit_deg: PositiveFloat
    rate_limit_deg_s: PositiveFloat
    mu: NonNegFloat = 10.0
    gamma_u: PositiveFloat = 1.0
    epsilon: PositiveFloat = 0.5
    projection_weight: list[PositiveFloat] = [0.01, 1.0]
    # The model's bandwidth (default: the actuator's). The blend puts the model's lag in
    # series with the actuator's; a faster model costs less phase margin.
    model_frequency_rad_s: PositiveFloat | None = None


class AdaptiveSection(_PoleSection):
    kind: Literal["adaptive_pd", "adaptive_pid"]
    gamma: list[FiniteFloat] = [1.0e4, 1.0e4, 1.0e4]
    zero_lag_reference: bool = False
    q_weight: list[FiniteFloat] | None = None
    # Update law (jaxfc.adaptation): the quadratic law, or robust modifications of it.
    law: Literal[tuple(UPDATE_LAWS)] = "quadratic"  # one of jaxfc.config.UPDATE_LAWS
    theta_max: PositiveFloat | None = None  # projection: bound on |Theta| (gain units, SI)
    projection_epsilon: PositiveFloat = 0.1
    dead_zone_radius_deg: PositiveFloat | None = None  # dead zone e_0 on |e| (deg, deg/s)
    dead_zone_delta: Annotated[float, Field(gt=0, lt=1)] = 0.5
    barrier_f_max: PositiveFloat | None = None  # BLF constraint-set size f_max
    barrier_error_weight: list[PositiveFloat] | None = None  # diag of Q_M: A_m^T M + M A_m = -Q_M
    design_time_s: NonNegFloat = 0.0
    saturation_avoidance: SaturationAvoidanceSection | None = None
    # true: the same autopilot with its gains frozen at the design point (the update law
    # wrapped in jaxfc.adaptation.FrozenGains), the frozen-gain twin of an adaptive one.
    frozen_gains: bool | None = None
    # A tabulated baseline (kind = "tabulated_gains", gains only) whose gains at
    # design_time_s are the adaptive PD's initial gains instead of the matched ones
    # (jaxfc.controllers.start_from_baseline).
    start_from_baseline: TabulatedSection | None = None


class AACSection(_PoleSection):
    """Adaptive augmenting control (:class:`~jaxfc.controllers.AdaptiveAugmentingControl`):
    the gain-scheduled autopilot ``baseline``, designed from the poles and
    ``design_interval_s`` as ``kind = "gain_scheduled_pd" | "gain_scheduled_pid"`` is, its
    command multiplied by the gain ``k_T`` adapted once per autopilot frame by
    ``k_T' = a y_pe^2 (k_max - k_T) - beta max(y_sd - y_0, 0) (k_T - k_min) - K_L (k_T - k_0)``.

    ``a = adaptation_gain_per_deg2_s`` per deg^2 of the performance error ``y_pe`` (the
    reference model's attitude less the attitude seen, low-passed at
    ``performance_lowpass_rad_s``); ``beta = damper_gain_per_deg2_s`` per deg^2 of the
    spectral damper's output ``y_sd`` (the command high-passed at ``highpass_rad_s``,
    squared, low-passed at ``lowpass_rad_s``) above ``y_0 = damper_threshold_deg2``;
    ``K_L = leakage_per_s``; ``k_0 = leakage_target`` (also ``k_T(0)``). The reference
    model is ``"baseline_loop"`` (the baseline flying the nominal rigid simplified plant)
    or ``"design_poles"`` (the zero-lag integral reference model of the same poles, which
    leaves out ``mu_alpha``; PID baseline only).

    ``baseline = "tabulated_gains"``: the baseline is the tabulated autopilot of the
    section ``tabulated_baseline`` (``kind = "tabulated_gains"``, its filter chain, delay
    and drift terms included), its ``"baseline_loop"`` reference model the table's
    attitude and rate gains flying the nominal rigid simplified plant
    (:class:`~jaxfc.controllers.TabulatedLoopReference`); the poles and
    ``design_interval_s`` are then unused.
    """

    kind: Literal["aac"]
    baseline: Literal["gain_scheduled_pd", "gain_scheduled_pid", "tabulated_gains"] = (
        "gain_scheduled_pid"
    )
    # The baseline of baseline = "tabulated_gains": a tabulated_gains section.
    tabulated_baseline: TabulatedSection | None = None
    design_interval_s: PositiveFloat = 1.0
    adaptation_gain_per_deg2_s: NonNegFloat = 500.0
    damper_gain_per_deg2_s: NonNegFloat = 50.0
    damper_threshold_deg2: NonNegFloat = 0.05
    highpass_rad_s: PositiveFloat = 10.0
    lowpass_rad_s: PositiveFloat = 2.0
    performance_lowpass_rad_s: PositiveFloat = 1.0
    leakage_per_s: NonNegFloat = 0.5
    leakage_target: PositiveFloat = 1.0
    k_min: PositiveFloat = 0.5
    k_max: PositiveFloat = 2.0
    reference_model: Literal["baseline_loop", "design_poles"] = "baseline_loop"


class _TimedFilter(StrictModel):
    """A filter section whose numbers are each a constant or a list of values at the
    flight times ``time_s`` (s, strictly increasing), interpolated linearly."""

    time_s: list[FiniteFloat] | None = None


class NotchFilterSection(_TimedFilter):
    """``(s^2 + 2 depth zeta w s + w^2) / (s^2 + 2 zeta w s + w^2)``: gain ``depth`` at
    the centre ``w = frequency_rad_s``, unity far from it; ``zeta`` sets the width."""

    kind: Literal["notch"]
    frequency_rad_s: Scheduled
    depth: Scheduled
    zeta: Scheduled = 0.5


class LeadLagFilterSection(_TimedFilter):
    """``(s / zero_rad_s + 1) / (s / pole_rad_s + 1)``: a lead for ``zero < pole``."""

    kind: Literal["lead_lag"]
    zero_rad_s: Scheduled
    pole_rad_s: Scheduled


class SecondOrderFilterSection(_TimedFilter):
    """``(b2 s^2 + b1 s + b0) / (s^2 + a1 s + a0)``: ``numerator = [b2, b1, b0]``,
    ``denominator = [1, a1, a0]`` (SI, powers of rad/s), or with ``time_s`` one such
    list per time (a phase-stabilising section scheduled over the flight)."""

    kind: Literal["second_order"]
    numerator: list[FiniteFloat] | list[list[FiniteFloat]]
    denominator: list[FiniteFloat] | list[list[FiniteFloat]]


AutopilotFilter = Annotated[
    NotchFilterSection | LeadLagFilterSection | SecondOrderFilterSection,
    Field(discriminator="kind"),
]

TABULATED_GAINS = ("k_theta", "k_theta_dot_s", "k_z_deg_m", "k_z_dot_deg_s_m")


class TabulatedSection(StrictModel):
    """The tabulated baseline autopilot (:class:`~jaxfc.controllers.TabulatedAutopilot`):
    gains over flight time ``time_s`` (s): ``k_theta`` (deg of deflection per deg of
    attitude error), ``k_theta_dot_s`` (deg per deg/s), and the optional drift-minimum
    terms ``k_z_deg_m`` (deg per m of lateral drift) and ``k_z_dot_deg_s_m`` (deg per m/s);
    the table must cover the flight. ``filters``: the chain of sections between the
    control law and the actuator, in order. ``delay_s``: an actuator transport delay
    (0: none), flown as its Pade approximant of order ``pade_order`` (1 or 2)."""

    kind: Literal["tabulated_gains"]
    time_s: list[FiniteFloat]
    k_theta: list[FiniteFloat]
    k_theta_dot_s: list[FiniteFloat]
    k_z_deg_m: list[FiniteFloat] | None = None
    k_z_dot_deg_s_m: list[FiniteFloat] | None = None
    filters: list[AutopilotFilter] = []
    delay_s: NonNegFloat = 0.0
    pade_order: Literal[1, 2] = 2


AdaptiveSection.model_rebuild()
AACSection.model_rebuild()

ControllerSection = Annotated[
    GainScheduledSection | AdaptiveSection | AACSection | TabulatedSection,
    Field(discriminator="kind"),
]


class EstimatorSection(StrictModel):
    """State estimation between the sensors and the autopilot (thesis section 3.4).

    ``kind = "none"``: the autopilot sees the held measurement. ``"ekf"``: a
    continuous-discrete EKF on the nominal plant of the run's kind, updated with every
    sample; the autopilot sees its estimate of attitude and rate. Noise and covariance
    entries are in SI units of the plant's states, in the plant's state order (rigid:
    theta, theta_dot, z_dot; flexible: theta, theta_dot, tau, tau_dot, q, q_dot).
    """

    kind: Literal["none", "ekf"] = "none"
    process_noise_si: list[NonNegFloat] | None = None  # sqrt of diag(Q), per state
    initial_std_si: list[PositiveFloat] | None = None  # sqrt of diag(P0), per state
    attitude_noise_floor_deg: PositiveFloat = 0.01  # keeps R invertible without attitude noise


class FilterSection(StrictModel):
    """A sensor filter between the sensors and the autopilot (:mod:`jaxfc.components`).

    ``kind = "none"``: the autopilot sees the held measurement. ``"slope_blending"``
    (flexible plant only): attitude and rate blended with the nominal vehicle's sensor
    mode slopes so that the sensed first bending mode cancels (``rate_lag_s``: the lag
    ``tau`` of the blended rate; ``crossover_rad_s``: below it the blended attitude is
    the attitude sensor's, above it the integrated gyro's).
    """

    kind: Literal["none", "slope_blending"] = "none"
    rate_lag_s: PositiveFloat = 0.02
    crossover_rad_s: PositiveFloat = 0.05


class LimitsSection(StrictModel):
    max_attitude_error_deg: PositiveFloat = 30.0
    max_alpha_deg: PositiveFloat = 30.0


class RunConfig(StrictModel):
    """One closed-loop run. See ``configs/runs/`` for annotated examples."""

    run: RunSection = RunSection()
    vehicle: VehicleSection = VehicleSection()
    perturbation: PerturbationSection = PerturbationSection()
    actuator: ActuatorSection = ActuatorSection()
    sensors: SensorSection = SensorSection()
    command: CommandSection = GuidanceCommandSection(
        kind="guidance", time_s=[0.0, 100.0], attitude_deg=[0.0, 0.0]
    )
    wind: WindSection = NoWindSection(kind="none")
    controller: ControllerSection = AdaptiveSection(kind="adaptive_pid")
    estimator: EstimatorSection = EstimatorSection()
    filter: FilterSection = FilterSection()
    limits: LimitsSection = LimitsSection()

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json", exclude_none=True)


def _check_rules(cfg: RunConfig, source: str) -> None:
    c = cfg.controller
    if isinstance(c, TabulatedSection):
        _check_tabulated(c, cfg, source)
    else:
        _check_poles(c, source)
    if isinstance(c, AdaptiveSection) and c.start_from_baseline is not None:
        _check_start_from_baseline(c, cfg, source)
    if isinstance(c, AdaptiveSection):
        size = 3 if c.kind == "adaptive_pid" else 2
        if c.zero_lag_reference and c.kind != "adaptive_pid":
            raise ConfigError(
                f"{source}: controller.zero_lag_reference = true: only adaptive_pid has it"
            )
        n_gains = 4 if c.zero_lag_reference else 3
        if len(c.gamma) != n_gains:
            raise ConfigError(
                f"{source}: controller.gamma = {c.gamma}: needs {n_gains} adaptation rates "
                "(one per adapted gain)"
            )
        for i, g in enumerate(c.gamma):
            if not g > 0:
                raise ConfigError(
                    f"{source}: controller.gamma[{i}] = {g}: adaptation rates must be > 0"
                )
        for key in UPDATE_LAWS[c.law].needs:
            if getattr(c, key) is None:
                raise ConfigError(
                    f"{source}: controller.law = {c.law!r} needs controller.{key} (not set)"
                )
        if c.barrier_error_weight is not None and len(c.barrier_error_weight) != size:
            raise ConfigError(
                f"{source}: controller.barrier_error_weight = {c.barrier_error_weight}: needs "
                f"{size} positive numbers (the diagonal of Q_M)"
            )
        if c.q_weight is not None:
            if len(c.q_weight) != size or any(not q > 0 for q in c.q_weight):
                raise ConfigError(
                    f"{source}: controller.q_weight = {c.q_weight}: must be {size} positive "
                    "numbers (the diagonal of Q)"
                )
        if c.saturation_avoidance is not None:
            _check_saturation_avoidance(c.saturation_avoidance, cfg, source)
    if isinstance(c, AACSection):
        _check_aac(c, cfg, source)
    est = cfg.estimator
    if est.kind == "ekf":
        size = {"simplified": 2, "rigid": 3, "flexible": 6}[cfg.vehicle.plant]
        for key in ("process_noise_si", "initial_std_si"):
            value = getattr(est, key)
            if value is None or len(value) != size:
                raise ConfigError(
                    f"{source}: estimator.{key} = {value}: the EKF on the {cfg.vehicle.plant} "
                    f"plant needs {size} entries, one per state"
                )
    filt = cfg.filter
    if filt.kind == "slope_blending":
        if cfg.vehicle.plant != "flexible":
            raise ConfigError(
                f"{source}: filter.kind = 'slope_blending' blends the sensed bending mode "
                f"away; vehicle.plant = {cfg.vehicle.plant!r} has none (use 'flexible')"
            )
        if est.kind != "none":
            raise ConfigError(
                f"{source}: filter.kind = 'slope_blending' with estimator.kind = "
                f"{est.kind!r}: the autopilot sees one of them; set the other to 'none'"
            )
        if filt.rate_lag_s < 10.0 * cfg.run.dt_s:
            raise ConfigError(
                f"{source}: filter.rate_lag_s = {filt.rate_lag_s}: must be at least 10 "
                f"integration steps (10 run.dt_s = {10.0 * cfg.run.dt_s:.3g} s) for the "
                "fixed-step solve to resolve it"
            )
    _check_wind(cfg.wind, source)
    if isinstance(cfg.command, GuidanceCommandSection):
        check_increasing(source, "command.time_s", cfg.command.time_s, cfg.command.attitude_deg)
    run, act, sens = cfg.run, cfg.actuator, cfg.sensors
    act.check_step(source, run.dt_s, "run.dt_s")
    _check_delay(act, 1.0 / sens.sample_rate_hz, source)
    check_frames(
        source,
        run.t_final_s,
        run.dt_s,
        1.0 / sens.sample_rate_hz,
        ("run.t_final_s", "run.dt_s", "1/sensors.sample_rate_hz"),
    )


MAX_DELAY_FRAMES = 1000
"""The longest transport-delay buffer a run config may ask for, in autopilot frames."""


def delay_frames(act: ActuatorSection, frame: float) -> int | None:
    """Frames the delay's buffer covers (``None``: the run has no delay element)."""
    if act.delay_buffer_s is None and not act.delay_s:
        return None
    span = act.delay_s if act.delay_buffer_s is None else act.delay_buffer_s
    return max(1, int(np.ceil(span / frame - 1e-9)))


def _check_delay(act: ActuatorSection, frame: float, source: str) -> None:
    frames = delay_frames(act, frame)
    if frames is None:
        return
    if frames > MAX_DELAY_FRAMES:
        raise ConfigError(
            f"{source}: actuator.delay_buffer_s = {act.delay_buffer_s}: the buffer would hold "
            f"{frames} autopilot frames; at most {MAX_DELAY_FRAMES}"
        )
    if act.delay_s is not None and act.delay_s > frames * frame * (1 + 1e-9):
        raise ConfigError(
            f"{source}: actuator.delay_s = {act.delay_s}: must be at most the buffer's "
            f"actuator.delay_buffer_s = {act.delay_buffer_s} s"
        )


def _check_wind(wind, source: str) -> None:
    """The turbulence keys: one way of setting the intensity, a tabulated probability."""
    if isinstance(wind, DrydenWindSection):
        _check_turbulence(wind, "wind", source)
    elif isinstance(wind, (ProfileWindSection, SyntheticWindSection)) and wind.turbulence:
        _check_turbulence(wind.turbulence, "wind.turbulence", source)


def _check_turbulence(t: _TurbulenceKeys, where: str, source: str) -> None:
    given = [
        k for k in ("level", "probability_of_exceedance", "sigma_m_s") if getattr(t, k) is not None
    ]
    if len(given) != 1:
        shown = ", ".join(f"{where}.{k} = {getattr(t, k)!r}" for k in given) or "none"
        raise ConfigError(
            f"{source}: {where}: {shown} given; give exactly one of level, "
            "probability_of_exceedance or sigma_m_s"
        )
    p = t.probability_of_exceedance
    if p is not None:
        tabulated = [q for q in EXCEEDANCE_PROBABILITIES if np.isclose(p, q, rtol=1e-9, atol=0)]
        if not tabulated:
            raise ConfigError(
                f"{source}: {where}.probability_of_exceedance = {p}: must be one of the "
                f"standard's {', '.join(f'{q:g}' for q in EXCEEDANCE_PROBABILITIES)}"
            )
        levels = [q for _, q in TURBULENCE_LEVELS.values()]
        if t.wind_speed_20ft_m_s is None and not np.isclose(levels, p, rtol=1e-9, atol=0).any():
            raise ConfigError(
                f"{source}: {where}.probability_of_exceedance = {p}: is no level's "
                f"({', '.join(f'{k} {q:g}' for k, (_, q) in TURBULENCE_LEVELS.items())}), so "
                f"the low-altitude intensity needs {where}.wind_speed_20ft_m_s"
            )
    if t.sigma_m_s is not None and t.wind_speed_20ft_m_s is not None:
        raise ConfigError(
            f"{source}: {where}.wind_speed_20ft_m_s = {t.wind_speed_20ft_m_s}: sigma_m_s sets "
            "the intensity at every altitude; remove one of them"
        )


def _check_saturation_avoidance(sa: SaturationAvoidanceSection, cfg: RunConfig, source: str):
    """Safe limits inside the physical ones; an annulus wide enough for the fixed step."""
    act, key = cfg.actuator, "controller.saturation_avoidance"
    for name, physical in (
        ("position_limit_deg", act.position_limit_deg),
        ("rate_limit_deg_s", act.rate_limit_deg_s),
    ):
        value = getattr(sa, name)
        if value > physical:
            raise ConfigError(
                f"{source}: {key}.{name} = {value}: the safe limit must not exceed the "
                f"actuator's physical limit actuator.{name} = {physical}"
            )
    if sa.model_frequency_rad_s is not None:
        check_actuator_step(
            source,
            sa.model_frequency_rad_s,
            cfg.run.dt_s,
            f"{key}.model_frequency_rad_s",
            "run.dt_s",
            blame="omega",
        )
    if len(sa.projection_weight) != 2:
        raise ConfigError(
            f"{source}: {key}.projection_weight = {sa.projection_weight}: needs 2 positive "
            "numbers (position, rate)"
        )
    # The projected model's field is as stiff as 2 (1 + eps) A / (eps rate_max) across the
    # annulus (jaxfc.adaptation.ProjectedActuatorModel); explicit steps need it * dt <= 1.
    stiffness = (
        2.0
        * (1.0 + sa.epsilon)
        * act.acceleration_limit_deg_s2
        / (sa.epsilon * sa.rate_limit_deg_s)
    )
    if stiffness * cfg.run.dt_s > 1.0:
        eps_min = 1.0 / (
            sa.rate_limit_deg_s / (2.0 * act.acceleration_limit_deg_s2 * cfg.run.dt_s) - 1.0
        )
        hint = f"epsilon >= {eps_min:.3g}" if eps_min > 0 else "a smaller run.dt_s"
        raise ConfigError(
            f"{source}: {key}.epsilon = {sa.epsilon}: the projected actuator model is too "
            f"stiff for run.dt_s = {cfg.run.dt_s} (2 (1 + eps) A / (eps rate_max) dt = "
            f"{stiffness * cfg.run.dt_s:.3g}; the rule is <= 1): use {hint}"
        )


def _check_aac(c: AACSection, cfg: RunConfig, source: str) -> None:
    """Gain limits around the baseline, filters the autopilot can realise, a reference
    model the baseline has."""
    if not (c.k_min < 1.0 < c.k_max):
        bad = "k_min" if not c.k_min < 1.0 else "k_max"
        raise ConfigError(
            f"{source}: controller.{bad} = {getattr(c, bad)}: the gain limits must bracket "
            f"the baseline gain, k_min < 1 < k_max (k_min = {c.k_min}, k_max = {c.k_max})"
        )
    if not (c.k_min <= c.leakage_target <= c.k_max):
        raise ConfigError(
            f"{source}: controller.leakage_target = {c.leakage_target}: must lie within the "
            f"gain limits [k_min, k_max] = [{c.k_min}, {c.k_max}]"
        )
    nyquist = np.pi * cfg.sensors.sample_rate_hz
    for key in ("highpass_rad_s", "lowpass_rad_s", "performance_lowpass_rad_s"):
        value = getattr(c, key)
        if not value < nyquist:
            raise ConfigError(
                f"{source}: controller.{key} = {value}: a filter corner must lie below the "
                f"Nyquist frequency of the autopilot, pi sensors.sample_rate_hz = "
                f"{nyquist:.4g} rad/s"
            )
        check_actuator_step(
            source, value, cfg.run.dt_s, f"controller.{key}", "run.dt_s", blame="omega"
        )
    tab, key = c.tabulated_baseline, "controller.tabulated_baseline"
    if (c.baseline == "tabulated_gains") != (tab is not None):
        raise ConfigError(
            f"{source}: controller.baseline = {c.baseline!r} with {key} "
            + ("not given" if tab is None else "given")
            + ": AAC flies the tabulated baseline of controller.tabulated_baseline (a "
            "tabulated_gains section) exactly when baseline = 'tabulated_gains'"
        )
    if tab is not None:
        _check_tabulated(tab, cfg, source, key)
    if c.reference_model == "design_poles" and c.baseline != "gain_scheduled_pid":
        raise ConfigError(
            f"{source}: controller.reference_model = 'design_poles' with controller.baseline "
            f"= {c.baseline!r}: the design-pole model is the PID's (integral pole, unit "
            "steady state); use 'baseline_loop' for the PD"
        )


def _check_start_from_baseline(c: AdaptiveSection, cfg: RunConfig, source: str) -> None:
    """An adaptive PD, started from a tabulated baseline of gains only (its law
    ``[-theta, -rate, u_c]`` has no place for drift terms, filters or a delay)."""
    key = "controller.start_from_baseline"
    b = c.start_from_baseline
    if c.kind != "adaptive_pd":
        raise ConfigError(
            f"{source}: {key} with controller.kind = {c.kind!r}: the tabulated baseline has "
            "no integral gain to start an adaptive PID's from; use kind = 'adaptive_pd'"
        )
    _check_tabulated(b, cfg, source, key)
    extra = [
        f"{key}.{name} = {getattr(b, name)}"
        for name in ("k_z_deg_m", "k_z_dot_deg_s_m", "filters", "delay_s")
        if getattr(b, name)
    ]
    if extra:
        raise ConfigError(
            f"{source}: {extra[0]}: the adaptive PD's law [-theta, -rate, u_c] holds the "
            "baseline's attitude and rate gains only; a start_from_baseline table has no "
            "drift terms, filters or delay"
        )


def _check_tabulated(
    c: TabulatedSection, cfg: RunConfig, source: str, key: str = "controller"
) -> None:
    """Gain tables over the flight, filters with stable, resolvable poles, a delay whose
    Pade poles the step resolves."""
    check_increasing(source, f"{key}.time_s", c.time_s, None)
    for name in TABULATED_GAINS:
        values = getattr(c, name)
        if values is not None and len(values) != len(c.time_s):
            raise ConfigError(
                f"{source}: {key}.{name} = {values}: has {len(values)} values but "
                f"{key}.time_s has {len(c.time_s)} times; they must match"
            )
    if c.time_s[0] > 0.0 or c.time_s[-1] < cfg.run.t_final_s:
        raise ConfigError(
            f"{source}: {key}.time_s = {c.time_s[0]:g}..{c.time_s[-1]:g} s: the gain table "
            f"must cover the flight, 0..run.t_final_s = {cfg.run.t_final_s:g} s"
        )
    dt = cfg.run.dt_s
    for i, f in enumerate(c.filters):
        where = f"{key}.filters[{i}]"
        for name, rows in _filter_rows(f).items():
            if f.time_s is None and len(rows) != 1:
                raise ConfigError(
                    f"{source}: {where}.{name} = {getattr(f, name)}: a list over flight time "
                    f"needs {where}.time_s"
                )
            if f.time_s is not None and len(rows) != len(f.time_s):
                raise ConfigError(
                    f"{source}: {where}.{name} = {getattr(f, name)}: has {len(rows)} values "
                    f"but {where}.time_s has {len(f.time_s)} times; they must match"
                )
        if f.time_s is not None:
            check_increasing(source, f"{where}.time_s", f.time_s, None)
        for name, value, rule in _filter_checks(f):
            if not rule(value):
                raise ConfigError(f"{source}: {where}.{name} = {value}: {_FILTER_RULES[name]}")
        for name, omega in _filter_frequencies(f):
            check_actuator_step(source, omega, dt, f"{where}.{name}", "run.dt_s", blame="omega")
    if c.delay_s > 0.0:
        omega = (2.0 if c.pade_order == 1 else np.sqrt(12.0)) / c.delay_s
        check_actuator_step(
            source,
            omega,
            dt,
            f"{key}.delay_s (Pade pole {omega:.4g} rad/s)",
            "run.dt_s",
            blame="omega",
        )


_FILTER_RULES = {
    "frequency_rad_s": "a notch's centre frequency must be > 0",
    "depth": "a notch's depth (gain at its centre) must be > 0",
    "zeta": "a notch's damping must be > 0",
    "zero_rad_s": "a lead/lag zero must be > 0 (rad/s)",
    "pole_rad_s": "a lead/lag pole must be > 0 (rad/s)",
    "numerator": "needs 3 finite numbers [b2, b1, b0]",
    "denominator": "needs [1, a1, a0] with a1 > 0 and a0 > 0 (a stable section)",
}


def _filter_rows(f) -> dict[str, list]:
    """Each number of a filter section as a list of its values (one per time)."""
    names = {
        "notch": ("frequency_rad_s", "depth", "zeta"),
        "lead_lag": ("zero_rad_s", "pole_rad_s"),
        "second_order": ("numerator", "denominator"),
    }[f.kind]
    out = {}
    for name in names:
        v = getattr(f, name)
        if f.kind == "second_order":
            out[name] = v if v and isinstance(v[0], list) else [v]
        else:
            out[name] = v if isinstance(v, list) else [v]
    return out


def _filter_checks(f):
    for name, rows in _filter_rows(f).items():
        for v in rows:
            if name == "numerator":
                yield name, v, lambda r: len(r) == 3
            elif name == "denominator":
                yield name, v, lambda r: len(r) == 3 and r[0] == 1.0 and r[1] > 0 and r[2] > 0
            else:
                yield name, v, lambda x: x > 0


def _filter_frequencies(f):
    """The section's pole frequencies (rad/s), which the step must resolve."""
    rows = _filter_rows(f)
    if f.kind == "notch":
        for w in rows["frequency_rad_s"]:
            yield "frequency_rad_s", w
    elif f.kind == "lead_lag":
        for p in rows["pole_rad_s"]:
            yield "pole_rad_s", p
    else:
        for d in rows["denominator"]:
            yield "denominator", max(np.sqrt(d[2]), d[1])


def _check_poles(c: GainScheduledSection | AdaptiveSection | AACSection, source: str) -> None:
    """The pole schedule: lists need ``reference_time_s`` (increasing, same length), and
    the poles must be stable at every knot (then also in between: interpolated positive
    numbers stay positive)."""
    lists = [k for k in SCHEDULED_KEYS if isinstance(getattr(c, k), list)]
    knots = c.reference_time_s
    if knots is None:
        if lists:
            raise ConfigError(
                f"{source}: controller.{lists[0]} = {getattr(c, lists[0])}: a list is a "
                "schedule over flight time and needs controller.reference_time_s (the knots, "
                "s) of the same length; give a single number for a constant value"
            )
    else:
        if not lists:
            raise ConfigError(
                f"{source}: controller.reference_time_s = {knots}: none of "
                f"{', '.join('controller.' + k for k in SCHEDULED_KEYS)} is a list, so there "
                "is nothing to schedule; remove reference_time_s or give lists of values"
            )
        check_increasing(source, "controller.reference_time_s", knots, None)
        for k in lists:
            if len(getattr(c, k)) != len(knots):
                raise ConfigError(
                    f"{source}: controller.{k} = {getattr(c, k)}: has {len(getattr(c, k))} "
                    f"values but controller.reference_time_s has {len(knots)} knots; they "
                    "must match"
                )
    pid = c.kind in ("adaptive_pid", "gain_scheduled_pid") or (
        c.kind == "aac" and c.baseline == "gain_scheduled_pid"
    )
    for i, t in enumerate(knots or [0.0]):
        w, z, p = (c.pole_values(k, t) for k in SCHEDULED_KEYS)
        a_m = _reference_matrix(w, z, p, pid)
        if not is_hurwitz(a_m):
            at = f" at reference_time_s[{i}] = {t} s" if knots else ""
            eig = np.linalg.eigvals(a_m)
            raise ConfigError(
                f"{source}: controller (omega_rad_s={w}, zeta={z}"
                + (f", integral_pole_rad_s={p}" if pid else "")
                + f"){at}: the reference model is not Hurwitz (eigenvalues "
                f"{np.round(eig, 4)}); every eigenvalue needs a negative real part: use "
                "omega, zeta (and the integral pole) > 0"
            )


def _reference_matrix(w: float, z: float, p: float, integral: bool) -> np.ndarray:
    """``A_m`` of the pole pair (and integral pole) at one frozen time."""
    if not integral:
        return np.array([[0.0, 1.0], [-(w**2), -2 * z * w]])
    a1, a2, a3 = -(w**2 + 2 * z * w * p), -(2 * z * w + p), -(w**2) * p
    return np.array([[0.0, 1.0, 0.0], [a1, a2, a3], [1.0, 0.0, 0.0]])


def parse_config(data: dict[str, Any], source: str = "config") -> RunConfig:
    """Validate a config mapping; raise :class:`ConfigError` on any violated rule."""
    return validate(RunConfig, data, source, _check_rules)


def load_config(path: str | Path, overrides: list[str] | None = None) -> RunConfig:
    """Read, override (``key=value`` strings) and validate a run config file."""
    path, data = load_file(path, overrides)
    base = data.get("vehicle", {}).get("file")
    if base is not None:
        data.setdefault("vehicle", {})["file"] = str(resolve_vehicle_path(base, path.parent))
    wind = data.get("wind", {})
    if (
        isinstance(wind, dict)
        and wind.get("kind") == "profile"
        and isinstance(wind.get("file"), str)
    ):
        wind["file"] = str(resolve_wind_path(wind["file"], path.parent))
    return parse_config(data, source=path.name)


def config_hash(cfg: RunConfig) -> str:
    """SHA-256 of the resolved config and the vehicle file's contents (hex, 16 chars)."""
    d = cfg.to_dict()
    if d["run"]["precision"] == "float32":  # the default hashes as before the option existed
        del d["run"]["precision"]
    for k, p in PERTURBATIONS.items():  # so do a coefficient vehicle's factors, when unset
        if p.vehicle == "coefficients" and d["perturbation"].get(k) == 0.0:
            del d["perturbation"][k]
    vehicle_bytes = Path(cfg.vehicle.file).read_bytes() if Path(cfg.vehicle.file).is_file() else b""
    d["vehicle"] = {**d["vehicle"], "file": Path(cfg.vehicle.file).name}
    wind_bytes = b""
    if isinstance(cfg.wind, ProfileWindSection):  # the profile file's contents, not its path
        wind = Path(cfg.wind.file)
        d["wind"] = {**d["wind"], "file": wind.name}
        wind_bytes = wind.read_bytes() if wind.is_file() else b""
    h = hashlib.sha256(json.dumps(d, sort_keys=True).encode())
    h.update(vehicle_bytes)
    h.update(wind_bytes)
    return h.hexdigest()[:16]
