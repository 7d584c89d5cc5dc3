"""Validated configs -> modules. The only place where config sections meet core code.

Degrees in the config become radians here, once.
"""

from __future__ import annotations

import functools
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..adaptation._frozen import FrozenGains
from ..adaptation._mu_modification import PositiveMuModification, ProjectedActuatorModel
from ..adaptation._quadratic import QuadraticLaw
from ..components._actuators import SecondOrderActuator
from ..components._commands import RampCommand, TabulatedCommand
from ..components._delay import TransportDelay
from ..components._disturbances import NoWind, SyntheticWind
from ..components._estimators import ExtendedKalmanFilter
from ..components._filters import slope_blending_filter
from ..components._reference import IntegralReference, SecondOrderReference
from ..components._sensors import PitchSensors
from ..components._turbulence import (
    HIGH_ALTITUDES_FT,
    KNOT,
    TURBULENCE_LEVELS,
    DrydenTurbulence,
    TurbulentWind,
    high_altitude_sigma,
    level_intensities,
)
from ..components._wind_profiles import ProfileWind, load_wind_profiles
from ..controllers._aac import adaptive_augmenting_control
from ..controllers._gain_scheduled import design_gain_schedule
from ..controllers._mrac import adaptive_pd, adaptive_pid
from ..controllers._tabulated import (
    TabulatedAutopilot,
    lead_lag_section,
    notch_section,
    pade_sections,
    second_order_section,
    start_from_baseline,
)
from ..loops._pitch import PitchClosedLoop, PlantDynamics, PlantSensing
from ..plants._flexible_slv import FlexiblePitchPlant
from ..plants._rigid_slv import RigidPitchPlant, SimplifiedPitchPlant
from ..sim._schedule import Schedule
from ..vehicles._coefficient_vehicle import CoefficientVehicle, load_pitch_vehicle
from ..vehicles._launch_vehicle import PERTURBATIONS, LaunchVehicle, load_launch_vehicle, perturb
from . import _run as C
from ._laws import UPDATE_LAWS

_f = functools.partial(jnp.asarray, dtype=float)


def load_vehicle_cached(path: str, loader=load_launch_vehicle):
    """Load (once per process and precision) a vehicle file with ``loader`` (the launch
    vehicle's by default, :func:`jaxfc.vehicles.load_reentry_vehicle` for the HL-20): a
    vehicle loaded for a float32 run is not reused inside ``jax.enable_x64``
    (``run.precision = "float64"``, a float64 gradient check), whose arrays are float64."""
    return _load_vehicle(path, jax.dtypes.canonicalize_dtype(np.float64) == np.float64, loader)


@functools.lru_cache(maxsize=16)
def _load_vehicle(path: str, x64: bool, loader):
    return loader(path)


load_vehicle_cached.cache_clear = _load_vehicle.cache_clear


def build_vehicle(cfg: C.RunConfig) -> tuple[LaunchVehicle, LaunchVehicle]:
    """``(nominal, perturbed)`` vehicles of the config: a physical vehicle file, or a
    coefficient vehicle file (:func:`jaxfc.vehicles.load_pitch_vehicle`)."""
    nominal = load_vehicle_cached(str(Path(cfg.vehicle.file)), load_pitch_vehicle)
    if isinstance(nominal, CoefficientVehicle):
        _check_coefficient_vehicle(cfg, nominal)
    # Vehicle-wide factors always (so that their leaves have one type whatever the
    # values); a slosh or bending factor only when set (a rigid vehicle has none), and
    # only the factors of the vehicle's kind unless set (then perturb refuses them).
    fractions = {
        k: v
        for k, v in cfg.perturbation.model_dump().items()
        if v != 0.0 or (PERTURBATIONS[k].needs is None and PERTURBATIONS[k].applies_to(nominal))
    }
    try:
        perturbed = perturb(nominal, **fractions)
    except ValueError as err:
        raise C.ConfigError(f"perturbation: {err}") from None
    return nominal, perturbed


def _check_coefficient_vehicle(cfg: C.RunConfig, vehicle: CoefficientVehicle) -> None:
    """A coefficient vehicle's tables cover the flight, and hold the altitude a wind that
    is placed by altitude needs."""
    name = Path(cfg.vehicle.file).name
    try:
        vehicle.check_covers(cfg.run.t_final_s, "run.t_final_s")
    except ValueError as err:
        raise C.ConfigError(f"{err} (vehicle.file = {name!r})") from None
    w = cfg.wind
    needs = w.kind in ("profile", "dryden") or getattr(w, "placement", "time") == "altitude"
    if needs and "altitude" not in vehicle.time_columns:
        raise C.ConfigError(
            f"wind.kind = {w.kind!r}: the wind is placed by altitude, and the coefficient "
            f"vehicle file {name!r} has no altitude_m column"
        )


def _gain_schedule(section, nominal: LaunchVehicle, t_final: float, pid: bool):
    """The gain-scheduled autopilot of a section's poles at its design times."""
    times = np.arange(0.0, t_final + section.design_interval_s, section.design_interval_s)
    if section.reference_time_s is None:
        omega, zeta, pole = section.omega_rad_s, section.zeta, section.integral_pole_rad_s
    else:  # the pole schedule at the design times
        omega, zeta, pole = (
            np.array([section.pole_values(k, t) for t in times]) for k in C.SCHEDULED_KEYS
        )
    return design_gain_schedule(nominal, times, omega, zeta, pole if pid else None)


def build_aac(section: C.AACSection, nominal: LaunchVehicle, t_final: float):
    """Adaptive augmenting control on the gain-scheduled baseline of an ``"aac"`` section
    (the gains per deg^2 of the config become per rad^2)."""
    if section.baseline == "tabulated_gains":
        baseline = build_tabulated(section.tabulated_baseline)
    else:
        pid = section.baseline == "gain_scheduled_pid"
        baseline = _gain_schedule(section, nominal, t_final, pid)
    reference = None
    if section.reference_model == "design_poles":
        knots = None if section.reference_time_s is None else _f(section.reference_time_s)
        reference = IntegralReference(
            _f(section.omega_rad_s),
            _f(section.zeta),
            _f(section.integral_pole_rad_s),
            zero_lag=True,
            knots=knots,
        )
    per_rad2 = np.degrees(1.0) ** 2
    return adaptive_augmenting_control(
        nominal,
        baseline,
        adaptation_gain=section.adaptation_gain_per_deg2_s * per_rad2,
        damper_gain=section.damper_gain_per_deg2_s * per_rad2,
        highpass=section.highpass_rad_s,
        lowpass=section.lowpass_rad_s,
        performance_lowpass=section.performance_lowpass_rad_s,
        leakage=section.leakage_per_s,
        gain_limits=(section.k_min, section.k_max),
        damper_threshold=section.damper_threshold_deg2 / per_rad2,
        leakage_target=section.leakage_target,
        reference=reference,
    )


def build_controller(section, nominal: LaunchVehicle, t_final: float):
    """The autopilot of a controller section, designed on the nominal vehicle."""
    if isinstance(section, C.GainScheduledSection):
        return _gain_schedule(section, nominal, t_final, section.kind == "gain_scheduled_pid")
    if isinstance(section, C.AACSection):
        return build_aac(section, nominal, t_final)
    if isinstance(section, C.TabulatedSection):
        return build_tabulated(section)
    q = None if section.q_weight is None else jnp.diag(_f(section.q_weight))
    knots = None if section.reference_time_s is None else _f(section.reference_time_s)
    if section.kind == "adaptive_pd":
        ref = SecondOrderReference(_f(section.omega_rad_s), _f(section.zeta), knots)
        law = build_law(section, ref)
        start = section.start_from_baseline
        if start is None:
            design = lambda: adaptive_pd(nominal, ref, law, q, section.design_time_s)  # noqa: E731
        else:  # the baseline's gains at the design time (its projection checked)
            design = lambda: start_from_baseline(  # noqa: E731
                adaptive_pd(nominal, ref, law, q, section.design_time_s),
                build_tabulated(start),
                section.design_time_s,
            )
        return _checked(design, section)
    ref = IntegralReference(
        _f(section.omega_rad_s),
        _f(section.zeta),
        _f(section.integral_pole_rad_s),
        zero_lag=section.zero_lag_reference,
        knots=knots,
    )
    law = build_law(section, ref)
    return _checked(lambda: adaptive_pid(nominal, ref, law, q, section.design_time_s), section)


def build_tabulated(section: C.TabulatedSection) -> TabulatedAutopilot:
    """The tabulated baseline autopilot of a ``"tabulated_gains"`` section (degrees of
    the config become radians; the delay's Pade section last in the chain)."""
    n = len(section.time_s)
    deg = np.radians(1.0)
    drift = section.k_z_deg_m is not None or section.k_z_dot_deg_s_m is not None
    columns = [
        section.k_theta,
        section.k_theta_dot_s,
        np.asarray(section.k_z_deg_m or np.zeros(n)) * deg,
        np.asarray(section.k_z_dot_deg_s_m or np.zeros(n)) * deg,
    ]
    gains = Schedule(_f(section.time_s), _f(np.stack([np.asarray(c) for c in columns], -1)))
    sections = []
    for f in section.filters:
        times = None if f.time_s is None else np.asarray(f.time_s)
        if isinstance(f, C.NotchFilterSection):
            sections.append(notch_section(f.frequency_rad_s, f.depth, f.zeta, times))
        elif isinstance(f, C.LeadLagFilterSection):
            sections.append(lead_lag_section(f.zero_rad_s, f.pole_rad_s, times))
        else:
            sections.append(second_order_section(f.numerator, f.denominator, times))
    if section.delay_s > 0.0:
        sections.extend(pade_sections(section.delay_s, section.pade_order))
    return TabulatedAutopilot(gains, tuple(sections), navigated=drift)


def _with_saturation_avoidance(controller, cfg, actuator, nominal):
    section = cfg.controller
    if not isinstance(section, C.AdaptiveSection) or section.saturation_avoidance is None:
        return controller
    mu_c = nominal.coefficients(section.design_time_s).mu_c
    mod = build_saturation_avoidance(section, actuator, mu_c)
    return eqx.tree_at(
        lambda c: c.saturation_avoidance, controller, mod, is_leaf=lambda x: x is None
    )


def build_law(section, reference):
    """The update law a controller section names (:data:`jaxfc.config.UPDATE_LAWS`),
    wrapped in :class:`~jaxfc.adaptation.FrozenGains` with ``frozen_gains = true``."""
    law = UPDATE_LAWS[section.law].build(section, reference)
    return FrozenGains(law) if section.frozen_gains else law


def build_saturation_avoidance(section, actuator: SecondOrderActuator, mu_c):
    """The positive mu-modification of an adaptive section (``None`` without one), its
    actuator model the physical actuator's dynamics inside the safe limits."""
    sa = section.saturation_avoidance
    if sa is None:
        return None
    w = actuator.natural_frequency if sa.model_frequency_rad_s is None else sa.model_frequency_rad_s
    model = ProjectedActuatorModel(
        _f(w)[None],
        actuator.damping[None],
        _f([np.radians(sa.position_limit_deg)]),
        _f([np.radians(sa.rate_limit_deg_s)]),
        actuator.acceleration_limit[None],
        _f(sa.epsilon),
        _f(sa.projection_weight),
    )
    return PositiveMuModification(
        model, _f(sa.mu), QuadraticLaw(_f([sa.gamma_u])), jnp.reshape(mu_c, (1, 1))
    )


def _checked(design, section):
    """``design()`` (an adaptive controller), its refusal of a projection whose inner set
    does not hold the matched gains (Lemma 3.2, :func:`jaxfc.controllers.check_projection`)
    a :class:`ConfigError` naming ``controller.theta_max``."""
    if not UPDATE_LAWS[section.law].projected:
        return design()
    try:
        return design()
    except ValueError as err:
        raise C.ConfigError(f"controller.theta_max = {section.theta_max}: {err}") from None


def build_command(section):
    if isinstance(section, C.ZeroCommand):
        return RampCommand(_f(0.0), _f(0.0), _f(1.0))
    if isinstance(section, C.RampCommandSection):
        return RampCommand(
            _f(section.start_s), _f(np.radians(section.rate_deg_s)), _f(section.duration_s)
        )
    return TabulatedCommand(Schedule(_f(section.time_s), _f(np.radians(section.attitude_deg))))


def _altitude_to_time(vehicle: LaunchVehicle, altitudes, field: str) -> list[float]:
    """Times (s) at which the nominal trajectory reaches ``altitudes`` (m)."""
    t = np.asarray(vehicle.altitude.knots)
    h = np.asarray(vehicle.altitude.values)
    out = []
    for i, a in enumerate(np.atleast_1d(altitudes)):
        if not h[0] <= a <= h[-1]:
            raise C.ConfigError(
                f"wind.{field}[{i}] = {a} m: outside the nominal trajectory's altitudes "
                f"{h[0]:.0f}..{h[-1]:.0f} m (placement = 'altitude')"
            )
        out.append(float(np.interp(a, h, t)))
    return out


def _trajectory(vehicle: LaunchVehicle) -> Schedule:
    """The nominal velocity (m/s) and altitude (m) over flight time (s), one table."""
    knots = vehicle.time_tables.knots
    values = jnp.stack([vehicle.velocity.values, vehicle.altitude.values], axis=-1)
    return Schedule(knots, values)


def build_turbulence(section, vehicle: LaunchVehicle, fade_in_s: float = 0.0) -> DrydenTurbulence:
    """The Dryden turbulence of a validated turbulence section (``[wind]`` of kind
    ``"dryden"`` or ``[wind.turbulence]``) along the vehicle's nominal trajectory,
    brought in over the first ``fade_in_s`` seconds."""
    if section.sigma_m_s is not None:  # one intensity at every altitude
        w20 = 10.0 * section.sigma_m_s
        high = np.full(len(HIGH_ALTITUDES_FT), section.sigma_m_s)
    elif section.level is not None:
        w20, high = level_intensities(section.level)
    else:
        high = high_altitude_sigma(section.probability_of_exceedance)
        w20 = section.wind_speed_20ft_m_s
        if w20 is None:  # a level's probability (checked): that level's W20
            (knots,) = [
                k
                for k, p in TURBULENCE_LEVELS.values()
                if np.isclose(p, section.probability_of_exceedance, rtol=1e-9, atol=0)
            ]
            w20 = knots * KNOT
    if section.level is not None and section.wind_speed_20ft_m_s is not None:
        w20 = section.wind_speed_20ft_m_s
    return DrydenTurbulence(
        _trajectory(vehicle), _f(w20), _f(high), _f(section.intensity_factor), _f(fade_in_s)
    )


def _profile_wind(section, vehicle: LaunchVehicle) -> ProfileWind:
    try:
        profiles = load_wind_profiles(section.file)
        index = profiles.index(section.profile)
        altitudes, table = profiles.table(section.azimuth_deg)
    except ValueError as err:  # WindProfileError, or directions without an azimuth
        raise C.ConfigError(f"wind.file = {Path(section.file).name!r}: {err}") from None
    return ProfileWind(
        vehicle.altitude,
        Schedule(_f(altitudes), _f(table)),
        _f(index),
        _f(section.scale),
        _f(section.fade_in_s),
    )


def build_wind(section, vehicle: LaunchVehicle):
    """The wind of a validated ``[wind]`` section, on the vehicle's nominal trajectory:
    :class:`~jaxfc.components.NoWind`, :class:`~jaxfc.components.SyntheticWind`,
    :class:`~jaxfc.components.ProfileWind`, or a synthetic wind, a profile or calm air
    with Dryden turbulence on top (:class:`~jaxfc.components.TurbulentWind`)."""
    if isinstance(section, C.NoWindSection):
        return NoWind()
    if isinstance(section, C.DrydenWindSection):
        return TurbulentWind(NoWind(), build_turbulence(section, vehicle, section.fade_in_s))
    if isinstance(section, C.ProfileWindSection):
        wind = _profile_wind(section, vehicle)
        if section.turbulence is None:
            return wind
        turbulence = build_turbulence(section.turbulence, vehicle, section.fade_in_s)
        return TurbulentWind(wind, turbulence)
    starts, ends, gust = section.shear_start_s, section.shear_end_s, section.gust_start_s
    if section.placement == "altitude":
        starts = _altitude_to_time(vehicle, starts, "shear_start_s")
        ends = _altitude_to_time(vehicle, ends, "shear_end_s")
        (gust,) = _altitude_to_time(vehicle, [gust], "gust_start_s")
    shears = [starts, ends, section.shear_delta_m_s]
    if not section.shear_start_s:
        shears = [[0.0], [1.0], [0.0]]
    wind = SyntheticWind.from_gust_length(
        *(_f(s) for s in shears),
        _f(gust),
        section.gust_length_m,
        _f(section.gust_amplitude_m_s),
        float(vehicle.velocity(gust)),
    )
    if section.turbulence is None:
        return wind
    fade_in = 10.0 if section.turbulence_fade_in_s is None else section.turbulence_fade_in_s
    return TurbulentWind(wind, build_turbulence(section.turbulence, vehicle, fade_in))


def build_closed_loop(cfg: C.RunConfig) -> PitchClosedLoop:
    """The closed loop a config describes (perturbed plant, nominal-designed autopilot)."""
    nominal, perturbed = build_vehicle(cfg)
    plant_cls = {
        "rigid": RigidPitchPlant,
        "simplified": SimplifiedPitchPlant,
        "flexible": FlexiblePitchPlant,
    }[cfg.vehicle.plant]
    if cfg.vehicle.plant == "flexible" and (nominal.slosh is None or nominal.bending is None):
        raise C.ConfigError(
            f"vehicle.plant = 'flexible': the vehicle file {Path(cfg.vehicle.file).name} has no "
            "[slosh] and [bending] sections; the flexible plant needs both"
        )
    actuator = cfg.actuator.actuator()
    s = cfg.sensors
    sensors = PitchSensors(
        _f(np.radians(s.attitude_noise_deg)),
        _f(np.radians(s.rate_noise_deg_s)),
        1.0 / s.sample_rate_hz,
    )
    estimator, covariance = build_estimator(cfg, plant_cls(nominal), sensors)
    return PitchClosedLoop(
        estimator=estimator,
        estimator_covariance=covariance,
        plant=plant_cls(perturbed),
        actuator=actuator,
        sensors=sensors,
        controller=_with_saturation_avoidance(
            build_controller(cfg.controller, nominal, cfg.run.t_final_s), cfg, actuator, nominal
        ),
        command=build_command(cfg.command),
        wind=build_wind(cfg.wind, nominal),
        max_attitude_error=_f(np.radians(cfg.limits.max_attitude_error_deg)),
        max_alpha=_f(np.radians(cfg.limits.max_alpha_deg)),
        sensor_filter=build_filter(cfg, nominal),
        delay=build_delay(cfg),
    )


def build_delay(cfg: C.RunConfig) -> TransportDelay | None:
    """The transport delay of the actuator command (``None`` without one): a buffer of
    ``delay_buffer_s`` (whole frames) at the autopilot's frame."""
    frame = 1.0 / cfg.sensors.sample_rate_hz
    frames = C.delay_frames(cfg.actuator, frame)
    if frames is None:
        return None
    return TransportDelay(_f(cfg.actuator.delay_s or 0.0), frame, frames + 1)


def build_filter(cfg: C.RunConfig, nominal: LaunchVehicle):
    """The sensor filter of the config (``None`` for none), designed on the nominal vehicle
    at whole seconds over the flight."""
    f = cfg.filter
    if f.kind == "none":
        return None
    times = np.arange(0.0, np.ceil(cfg.run.t_final_s) + 1.0, 1.0)
    try:
        return slope_blending_filter(nominal, times, f.rate_lag_s, f.crossover_rad_s)
    except ValueError as err:
        raise C.ConfigError(f"filter.kind = 'slope_blending': {err}") from None


def build_estimator(cfg: C.RunConfig, nominal_plant, sensors: PitchSensors):
    """``(estimator, initial covariance)`` of the config (``(None, None)`` for none)."""
    e = cfg.estimator
    if e.kind == "none":
        return None, None
    floor = np.radians(e.attitude_noise_floor_deg)
    r = jnp.diag(
        jnp.stack([jnp.maximum(sensors.attitude_noise_std, floor), sensors.rate_noise_std]) ** 2
    )
    ekf = ExtendedKalmanFilter(
        dynamics=PlantDynamics(nominal_plant),
        measurement=PlantSensing(nominal_plant),
        process_noise=jnp.diag(_f(e.process_noise_si) ** 2),
        measurement_noise=r,
    )
    return ekf, jnp.diag(_f(e.initial_std_si) ** 2)


def case_key(seed: int, case: int = 0):
    """The PRNG key of case ``case`` of a study seeded with ``seed``:
    ``fold_in(key(seed), case)``, so a case is the same whether run alone or in a batch."""
    return jax.random.fold_in(jax.random.key(seed), case)
