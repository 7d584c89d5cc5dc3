# ruff: noqa: F722  (jaxtyping shape strings such as " 6" are not forward annotations)
"""The NASA HL-20 lifting body: TM-4302 subsonic aerodynamics, control mixing, vehicle loader.

The aerodynamic model is the preliminary subsonic model of NASA TM-4302 (Jackson & Cruz,
1992) with the TM-107580 mass properties, as carried by ``configs/vehicles/hl20.toml``
(written by ``configs/vehicles/convert_hl20.py``). Body axes: x forward, y right, z down.
All coefficients are built about the moment reference point and then transferred to the CG:

.. math::

    C_j = f_j\\,C_{j,\\mathrm{datum}}(a, b)
        + \\sum_e g_{e j}\\,P_{e j}(a)\\,\\tilde d_{e j}
        + \\text{damping}_j, \\qquad
    \\tilde d_{e j} = d_e \\ \\text{or}\\ |d_e| ,

for ``j`` in (CX, CY, CZ, Cl, Cm, Cn), where ``a``, ``b`` are alpha and beta in degrees
(clamped to the validity envelope, -10..30 and -10..10 deg), ``P_ej`` is the published
per-degree control polynomial of effector ``e`` (with its sign applied, e.g.
``CZ = -term_Z``), ``d_e`` the effector deflection in degrees, and ``f_j``, ``g_ej`` are
multiplicative dispersion factors (1 nominal). The datum is

.. math::

    [C_X, C_Z, C_m]_\\mathrm{datum} = \\sum_k c_k\\,r_k(a, b), \\quad
    r = [1, a, \\dots, a^6, |b|, b^2, |b|^3, b^4, a|b|],

    C_{Y} = C_{Y_\\beta} b, \\quad C_{l} = C_{l_\\beta} b, \\quad
    C_{n} = \\mathrm{sign}(b)\\,T(a, |b|)

(``T`` bilinear, clamped). Damping uses the non-dimensional rates:
``Cm += Cmq q c/2V``, ``Cl += Clp p b/2V + Clr r b/2V``, ``Cn += Cnp p b/2V + Cnr r b/2V``.
With ``dx = x_cg - x_ref`` (positive when the CG is aft of the reference point):
``Cm_cg = Cm_ref - (dx/c) CZ`` and ``Cn_cg = Cn_ref + (dx/b) CY``.

Inputs are SI (rad, rad/s, m/s); degrees appear only inside the published polynomials.

Effectors (the six aero-effect combinations of TM-4302, index order of every deflection
vector in jaxfc), from the seven physical surfaces (``SURFACES``):

==========================  ======  =========================================
effector                    symbol  definition (deg, + trailing edge down)
==========================  ======  =========================================
``elevator``                de      (dWFL + dWFR)/2, symmetric wing flaps
``aileron``                 da      (dWFL - dWFR)/2, differential wing flaps
``rudder``                  dr      dR, + trailing edge left
``lower_body_flap``         dfp     (dBFLL + dBFLR)/2, 0..60 ("positive")
``upper_body_flap``         dfn     (dBFUL + dBFUR)/2, -60..0 ("negative")
``differential_body_flap``  ddf     (dBFLL - dBFLR + dBFUL - dBFUR)/2
==========================  ======  =========================================

The aileron, rudder and differential body flap act on CX, CZ and Cm through ``|d|``
(lateral symmetry). The differential body flap's CX sign is unresolved in the data
(``dCX = +term_X |ddf|`` adopted, ``-term_X`` is the alternative): it is the ``sign`` of
``[aero.controls.differential_body_flaps.CX]`` in the vehicle file.

Example:
    >>> vehicle = load_reentry_vehicle("configs/vehicles/hl20.toml")
    >>> alpha = jnp.deg2rad(10.0)
    >>> c = vehicle.aero(alpha, 0.0, jnp.zeros(3), 150.0, deflections(elevator=jnp.deg2rad(5.0)))
    >>> lift, drag, pitch = c.lift(alpha), c.drag(alpha), c.Cm  # about the CG

References:
    E. B. Jackson, C. I. Cruz, "Preliminary Subsonic Aerodynamic Model for Simulation
    Studies of the HL-20 Lifting Body", NASA TM-4302, 1992. E. B. Jackson, C. I. Cruz,
    W. A. Ragsdale, "Real-Time Simulation Model of the HL-20 Lifting Body", NASA
    TM-107580, 1992. Both are US Government works in the public domain.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..sim._schedule import check_table
from ._files import vehicle_file

Scalar = Float[Array, ""]

COEFFICIENTS = ("CX", "CY", "CZ", "Cl", "Cm", "Cn")
"""Order of the body-axis coefficients in every coefficient vector."""
EFFECTORS = (
    "elevator",
    "aileron",
    "rudder",
    "lower_body_flap",
    "upper_body_flap",
    "differential_body_flap",
)
"""Order of the aero-effector deflections (rad) in every deflection vector."""
SURFACES = (
    "left_wing_flap",
    "right_wing_flap",
    "rudder",
    "upper_left_body_flap",
    "upper_right_body_flap",
    "lower_left_body_flap",
    "lower_right_body_flap",
)
"""Order of the physical control surfaces (rad) in every surface vector."""
DAMPING_TERMS = ("Cmq", "Clp", "Clr", "Cnp", "Cnr")
"""Order of the damping tables and their dispersion factors."""

# Section name in the vehicle file for each effector.
EFFECTOR_SECTIONS = (
    "elevator_symmetric_wing_flaps",
    "aileron_differential_wing_flaps",
    "rudder",
    "positive_body_flaps",
    "negative_body_flaps",
    "differential_body_flaps",
)
"""The data's (and the vehicle file's) name of each effector, in :data:`EFFECTORS` order."""
_EFFECTOR_SECTIONS = dict(zip(EFFECTORS, EFFECTOR_SECTIONS, strict=True))
# Physical surfaces -> aero effectors (TM-4302 / MathWorks Act2Aero), rows = EFFECTORS.
_SURFACE_TO_EFFECTOR = np.array(
    [
        [0.5, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.5, -0.5, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5],
        [0.0, 0.0, 0.0, 0.5, 0.5, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.5, -0.5, 0.5, -0.5],
    ]
)
# Published column feeding each coefficient (e.g. CZ = -term_Z: the sign is in the file).
_COLUMN = {
    "CX": "term_X",
    "CY": "term_Y",
    "CZ": "term_Z",
    "Cl": "term_l",
    "Cm": "term_m",
    "Cn": "term_n",
}
_MULTIPLIERS = ("deflection", "abs_deflection")
# Damping table -> (coefficient, rate) keys in the vehicle file.
_DAMPING_KEYS = {
    "Cmq": ("Cm", "q"),
    "Clp": ("Cl", "p"),
    "Clr": ("Cl", "r"),
    "Cnp": ("Cn", "p"),
    "Cnr": ("Cn", "r"),
}
_DATUM_LONGITUDINAL = ("CX", "CZ", "Cm")


@jax.custom_jvp
def symmetric_abs(x: ArrayLike) -> Array:
    """``|x|`` with the derivative ``sign(x)``, i.e. 0 at ``x = 0``.

    ``jax.numpy.abs`` has derivative 1 at 0, which would give a laterally symmetric
    vehicle a spurious first-order coupling of sideslip (or of an antisymmetric surface)
    into lift, drag and pitch at a symmetric trim. The mean of the one-sided derivatives,
    0, is also what a central finite difference sees.
    """
    return jnp.abs(x)


@symmetric_abs.defjvp
def _symmetric_abs_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    return jnp.abs(x), jnp.sign(x) * t


def _clamp(x: ArrayLike, lo: ArrayLike, hi: ArrayLike) -> Array:
    """``x`` clamped to ``[lo, hi]``, with slope 1 (not ``jnp.clip``'s 1/2) at the bounds."""
    return jnp.where(x < lo, lo, jnp.where(x > hi, hi, x))


def _interp_weights(x: Scalar, knots: Float[Array, " n"]) -> tuple[Array, Scalar]:
    """Segment index ``i`` and weight ``t`` of linear interpolation, clamped at the ends.

    ``y(x) = (1 - t) y[i] + t y[i + 1]`` equals ``jnp.interp(x, knots, y)``; one (i, t)
    serves every table on the same knots, and the comparison search compiles to a few
    ops for these short tables. At a knot the slope is that of the segment to the right,
    never an average of the two (a ``clip`` of ``t`` would halve it there).
    """
    x = _clamp(x, knots[0], knots[-1])
    i = jnp.clip(jnp.sum(x >= knots[1:-1]), 0, knots.shape[0] - 2)
    t = (x - knots[i]) / (knots[i + 1] - knots[i])
    return i, t


def _datum_regressor(name: str, a: Scalar, b: Scalar) -> Scalar:
    """One regressor of the datum polynomial; a, b in degrees."""
    abs_b = symmetric_abs(b)
    table = {
        "1": lambda: jnp.ones_like(a),
        "a": lambda: a,
        "|b|": lambda: abs_b,
        "a*|b|": lambda: a * abs_b,
    }
    if name in table:
        return table[name]()
    base, power = name.split("^")
    return {"a": a, "b": b, "|b|": abs_b}[base] ** int(power)


def _known_datum_regressor(name: str) -> bool:
    if name in ("1", "a", "|b|", "a*|b|"):
        return True
    base, _, power = name.partition("^")
    return base in ("a", "b", "|b|") and power.isdigit() and int(power) >= 1


def _alpha_power(name: str) -> int | None:
    """The power of ``a`` of a control regressor (``"1"``, ``"a"``, ``"a^k"``), else None."""
    if name == "1":
        return 0
    if name == "a":
        return 1
    base, _, power = name.partition("^")
    return int(power) if base == "a" and power.isdigit() else None


def deflections(**rad: ArrayLike) -> Float[Array, " 6"]:
    """A deflection vector (rad) in ``EFFECTORS`` order from keywords (rad); missing = 0.

    Example:
        >>> d = deflections(elevator=jnp.deg2rad(5.0), rudder=jnp.deg2rad(-2.0))
    """
    unknown = sorted(set(rad) - set(EFFECTORS))
    if unknown:
        raise ValueError(f"deflections: unknown effector {unknown[0]!r}; known: {list(EFFECTORS)}")
    return jnp.stack([jnp.asarray(rad.get(e, 0.0), dtype=float) for e in EFFECTORS])


def surfaces_to_effectors(surfaces: Float[Array, " 7"]) -> Float[Array, " 6"]:
    """Aero-effector deflections from the seven physical surfaces (``SURFACES`` order).

    ``de = (WFL + WFR)/2``, ``da = (WFL - WFR)/2``, ``dr = R``, ``dfp = (BFLL + BFLR)/2``,
    ``dfn = (BFUL + BFUR)/2``, ``ddf = (BFLL - BFLR + BFUL - BFUR)/2`` (rad in, rad out).
    """
    return jnp.asarray(_SURFACE_TO_EFFECTOR) @ surfaces


class AeroCoefficients(eqx.Module):
    """Body-axis force and moment coefficients (dimensionless).

    Attributes:
        CX, CY, CZ: force coefficients along body x (forward), y (right), z (down).
        Cl, Cm, Cn: moment coefficients about x, y, z (right-hand rule); reference lengths
            span (Cl, Cn) and chord (Cm).
    """

    CX: Scalar
    CY: Scalar
    CZ: Scalar
    Cl: Scalar
    Cm: Scalar
    Cn: Scalar

    @classmethod
    def from_array(cls, c: Float[Array, " 6"]) -> AeroCoefficients:
        return cls(*(c[i] for i in range(6)))

    def as_array(self) -> Float[Array, " 6"]:
        return jnp.stack([self.CX, self.CY, self.CZ, self.Cl, self.Cm, self.Cn])

    def lift(self, alpha: ArrayLike) -> Scalar:
        """Lift coefficient ``CL = -CZ cos(alpha) + CX sin(alpha)`` (alpha in rad)."""
        return -self.CZ * jnp.cos(alpha) + self.CX * jnp.sin(alpha)

    def drag(self, alpha: ArrayLike, beta: ArrayLike = 0.0) -> Scalar:
        """Wind-axis drag ``CD = -(CX cos a cos b + CY sin b + CZ sin a cos b)`` (rad).

        At ``beta = 0`` this is ``CD = -CX cos(alpha) - CZ sin(alpha)``.
        """
        cb = jnp.cos(beta)
        return -(
            self.CX * jnp.cos(alpha) * cb + self.CY * jnp.sin(beta) + self.CZ * jnp.sin(alpha) * cb
        )


class HL20Aerodynamics(eqx.Module):
    """TM-4302 subsonic aerodynamic model of the HL-20 (see the module docstring).

    Every number is an array leaf (dispersable, differentiable); the regressor names and
    which increments use ``|d|`` are structure. The polynomials hold the published values
    with the published sign mapping applied, per degree.

    Attributes:
        datum_regressors: names of the datum regressors (``"1"``, ``"a^2"``, ``"a*|b|"``...).
        datum_longitudinal: ``(n_regressors, 3)`` datum coefficients of (CX, CZ, Cm).
        side_force_beta, roll_beta: ``CY_beta``, ``Cl_beta`` per degree of beta.
        yaw_alpha_deg, yaw_beta_deg: knots (deg) of the Cn0 table; beta is signed (the
            published |beta| table extended as an odd function, so it is smooth at 0).
        yaw_table: ``(n_alpha, n_beta)`` Cn0 values.
        control_polynomials: ``(6, n_powers, 6)``: effector, power of alpha (deg), coefficient
            (``COEFFICIENTS`` order); increment per degree of deflection.
        control_uses_abs: for each effector and coefficient, True where ``|d|`` multiplies.
        damping_alpha_deg: ``(n,)`` alpha knots (deg) of the damping tables.
        damping: ``(5, n)`` tables in ``DAMPING_TERMS`` order, per rad of non-dimensional rate.
        reference_area (m^2), span (m), chord (m): reference geometry.
        cg_station, moment_reference_station: m aft of the nose.
        alpha_limits_deg, beta_limits_deg: validity envelope; angles are clamped to it.
        datum_factor: ``(6,)`` multiplies the datum of each coefficient (dispersion).
        control_factor: ``(6, 6)`` multiplies each effector's increment of each coefficient.
        damping_factor: ``(5,)`` multiplies each damping table.
    """

    datum_regressors: tuple[str, ...] = eqx.field(static=True)
    datum_longitudinal: Float[Array, "k 3"]
    side_force_beta: Scalar
    roll_beta: Scalar
    yaw_alpha_deg: Float[Array, " na"]
    yaw_beta_deg: Float[Array, " nb"]
    yaw_table: Float[Array, "na nb"]
    control_polynomials: Float[Array, "6 p 6"]
    control_uses_abs: tuple[tuple[bool, ...], ...] = eqx.field(static=True)
    damping_alpha_deg: Float[Array, " nd"]
    damping: Float[Array, "5 nd"]
    reference_area: Scalar
    span: Scalar
    chord: Scalar
    cg_station: Scalar
    moment_reference_station: Scalar
    alpha_limits_deg: Float[Array, " 2"]
    beta_limits_deg: Float[Array, " 2"]
    datum_factor: Float[Array, " 6"] = eqx.field(default_factory=lambda: jnp.ones(6))
    control_factor: Float[Array, "6 6"] = eqx.field(default_factory=lambda: jnp.ones((6, 6)))
    damping_factor: Float[Array, " 5"] = eqx.field(default_factory=lambda: jnp.ones(5))

    def _angles_deg(self, alpha: ArrayLike, beta: ArrayLike) -> tuple[Scalar, Scalar]:
        a = _clamp(jnp.rad2deg(alpha), self.alpha_limits_deg[0], self.alpha_limits_deg[1])
        b = _clamp(jnp.rad2deg(beta), self.beta_limits_deg[0], self.beta_limits_deg[1])
        return a, b

    def datum(self, alpha: ArrayLike, beta: ArrayLike) -> Float[Array, " 6"]:
        """Datum (controls 0, rates 0) coefficients about the reference point, incl. factors."""
        a, b = self._angles_deg(alpha, beta)
        r = jnp.stack([_datum_regressor(n, a, b) for n in self.datum_regressors])
        cx, cz, cm = r @ self.datum_longitudinal
        i, t = _interp_weights(a, self.yaw_alpha_deg)
        row = (1.0 - t) * self.yaw_table[i] + t * self.yaw_table[i + 1]  # bilinear table
        j, s = _interp_weights(b, self.yaw_beta_deg)
        cn = (1.0 - s) * row[j] + s * row[j + 1]
        c = jnp.stack([cx, self.side_force_beta * b, cz, self.roll_beta * b, cm, cn])
        return self.datum_factor * c

    def control_increments(
        self, alpha: ArrayLike, deflection: Float[Array, " 6"]
    ) -> Float[Array, " 6"]:
        """Sum of the effectors' increments (``COEFFICIENTS`` order); deflections in rad."""
        a, _ = self._angles_deg(alpha, 0.0)
        powers = [jnp.ones_like(a)]
        for _ in range(1, self.control_polynomials.shape[1]):
            powers.append(powers[-1] * a)
        powers = jnp.stack(powers)
        per_deg = jnp.einsum("k,ekc->ec", powers, self.control_polynomials)
        d = jnp.rad2deg(deflection)[:, None]
        uses_abs = np.asarray(self.control_uses_abs, dtype=bool)
        d_eff = jnp.where(uses_abs, symmetric_abs(d), d)
        return jnp.sum(self.control_factor * per_deg * d_eff, axis=0)

    def damping_terms(
        self, alpha: ArrayLike, rates: Float[Array, " 3"], airspeed: ArrayLike
    ) -> Float[Array, " 6"]:
        """Rate-damping increments (``COEFFICIENTS`` order); rates in rad/s, airspeed in m/s."""
        a, _ = self._angles_deg(alpha, 0.0)
        i, t = _interp_weights(a, self.damping_alpha_deg)
        tables = (1.0 - t) * self.damping[:, i] + t * self.damping[:, i + 1]
        cmq, clp, clr, cnp, cnr = self.damping_factor * tables
        p_hat = rates[0] * self.span / (2.0 * airspeed)
        q_hat = rates[1] * self.chord / (2.0 * airspeed)
        r_hat = rates[2] * self.span / (2.0 * airspeed)
        zero = jnp.zeros_like(q_hat)
        return jnp.stack(
            [zero, zero, zero, clp * p_hat + clr * r_hat, cmq * q_hat, cnp * p_hat + cnr * r_hat]
        )

    def about_reference(
        self,
        alpha: ArrayLike,
        beta: ArrayLike,
        rates: Float[Array, " 3"],
        airspeed: ArrayLike,
        deflection: Float[Array, " 6"],
    ) -> AeroCoefficients:
        """Coefficients about the moment reference point (TM-4302's build-up)."""
        c = (
            self.datum(alpha, beta)
            + self.control_increments(alpha, deflection)
            + self.damping_terms(alpha, rates, airspeed)
        )
        return AeroCoefficients.from_array(c)

    def transfer_to_cg(self, c: AeroCoefficients) -> AeroCoefficients:
        """``Cm_cg = Cm_ref - (dx/c) CZ``, ``Cn_cg = Cn_ref + (dx/b) CY``, dx = x_cg - x_ref."""
        dx = self.cg_station - self.moment_reference_station
        return AeroCoefficients(
            CX=c.CX,
            CY=c.CY,
            CZ=c.CZ,
            Cl=c.Cl,
            Cm=c.Cm - dx / self.chord * c.CZ,
            Cn=c.Cn + dx / self.span * c.CY,
        )

    def __call__(
        self,
        alpha: ArrayLike,
        beta: ArrayLike,
        rates: Float[Array, " 3"],
        airspeed: ArrayLike,
        deflection: Float[Array, " 6"],
    ) -> AeroCoefficients:
        """Body-axis coefficients about the CG.

        Args:
            alpha, beta: angle of attack and sideslip (rad); clamped to the validity envelope.
            rates: body rates ``(p, q, r)`` in rad/s.
            airspeed: true airspeed ``V`` in m/s (> 0; it scales the damping terms).
            deflection: ``(6,)`` effector deflections in rad, ``EFFECTORS`` order.

        Returns:
            The coefficients about the CG.
        """
        return self.transfer_to_cg(self.about_reference(alpha, beta, rates, airspeed, deflection))


class ControlMixer(eqx.Module):
    """Maps the control demands of thesis eq. (4.8) to surfaces and aero effectors.

    The thesis models roll, pitch and yaw control separately,
    ``u = (delta_ail, delta_e, delta_rud)`` (4.8), while the vehicle flies elevons (the two
    wing flaps), a rudder and four body flaps. The mixer is affine:

    .. math::

        \\delta_\\mathrm{surf} = M u + \\delta_0, \\qquad
        d = C\\,\\delta_\\mathrm{surf},

    with the default elevon-rudder matrix ``M`` (rows ``SURFACES``, columns
    ``delta_ail, delta_e, delta_rud``)::

        left wing flap    [ 1  1  0]   WFL = delta_e + delta_ail
        right wing flap   [-1  1  0]   WFR = delta_e - delta_ail
        rudder            [ 0  0  1]   R   = delta_rud
        four body flaps   [ 0  0  0]   (held at delta_0)

    and ``C`` the TM-4302 combination matrix (:func:`surfaces_to_effectors`), so
    ``de = delta_e``, ``da = delta_ail``, ``dr = delta_rud``. ``delta_0`` holds the body
    flaps; :meth:`elevon_rudder` opens them symmetrically as a speed brake (upper flaps
    ``-s``, lower ``+s``, i.e. ``dfp = s``, ``dfn = -s``, ``ddf = 0``), which adds axial
    force with almost no net normal force or pitching moment. Positive ``delta_ail`` rolls
    right wing down (``Cl > 0``), positive ``delta_e`` is trailing edge down (nose down),
    positive ``delta_rud`` is trailing edge left (nose left, ``Cn < 0``).

    Attributes:
        matrix: ``(7, 3)`` mixing matrix ``M``.
        surface_offset: ``(7,)`` surface deflections at zero demand ``delta_0`` (rad).
    """

    matrix: Float[Array, "7 3"]
    surface_offset: Float[Array, " 7"]

    @classmethod
    def elevon_rudder(cls, speed_brake: ArrayLike = 0.0) -> ControlMixer:
        """The default mixer; ``speed_brake`` (rad, >= 0) opens the body flaps symmetrically."""
        m = np.zeros((7, 3))
        m[0] = [1.0, 1.0, 0.0]
        m[1] = [-1.0, 1.0, 0.0]
        m[2] = [0.0, 0.0, 1.0]
        s = jnp.asarray(speed_brake, dtype=float)
        offset = jnp.stack([0.0 * s, 0.0 * s, 0.0 * s, -s, -s, s, s])
        return cls(jnp.asarray(m), offset)

    def surfaces(self, demand: Float[Array, " 3"]) -> Float[Array, " 7"]:
        """Physical surface deflections (rad, ``SURFACES`` order) for ``demand`` (rad)."""
        return self.matrix @ demand + self.surface_offset

    def effectors(self, demand: Float[Array, " 3"]) -> Float[Array, " 6"]:
        """Aero-effector deflections (rad, ``EFFECTORS`` order) for ``demand`` (rad)."""
        return surfaces_to_effectors(self.surfaces(demand))


class ReentryVehicle(eqx.Module):
    """A winged re-entry vehicle: mass properties, geometry (in ``aero``) and aerodynamics.

    Attributes:
        name: the vehicle's name.
        mass: kg.
        ixx, iyy, izz: principal-axis moments of inertia about the CG, kg m^2.
        ixz: product of inertia ``integral of x z dm``, kg m^2 (0 for the HL-20: not
            found in any accessible source, assumed).
        aero: the aerodynamic model (holds the reference geometry, CG and reference point).
        surface_limits: ``(7, 2)`` lower/upper deflection limits (rad) of ``SURFACES``.
        length: body length (m).
    """

    name: str = eqx.field(static=True)
    mass: Scalar
    ixx: Scalar
    iyy: Scalar
    izz: Scalar
    ixz: Scalar
    aero: HL20Aerodynamics
    surface_limits: Float[Array, "7 2"]
    length: Scalar

    @property
    def inertia(self) -> Float[Array, "3 3"]:
        """Inertia tensor about the CG, ``[[Ixx, 0, -Ixz], [0, Iyy, 0], [-Ixz, 0, Izz]]``."""
        z = jnp.zeros_like(self.ixx)
        return jnp.array([[self.ixx, z, -self.ixz], [z, self.iyy, z], [-self.ixz, z, self.izz]])

    @property
    def inverse_inertia(self) -> Float[Array, "3 3"]:
        """``I^-1`` in closed form, ``[[Izz, 0, Ixz], [0, G/Iyy, 0], [Ixz, 0, Ixx]] / G`` with
        ``G = Ixx Izz - Ixz^2`` (cheaper to compile than a general solve)."""
        z = jnp.zeros_like(self.ixx)
        g = self.ixx * self.izz - self.ixz**2
        return jnp.array(
            [
                [self.izz / g, z, self.ixz / g],
                [z, 1.0 / self.iyy, z],
                [self.ixz / g, z, self.ixx / g],
            ]
        )


# --- loading and validation -----------------------------------------------------------------------
class _Reader:
    """Reads fields of a parsed vehicle file, raising ValueErrors that name field/value/rule."""

    def __init__(self, data: dict, source: str):
        self.data = data
        self.source = source

    def fail(self, field: str, value, rule: str) -> ValueError:
        return ValueError(f"{self.source}: {field} = {value!r}: {rule}")

    def get(self, field: str):
        node = self.data
        parts = field.split(".")
        for i, part in enumerate(parts):
            if not isinstance(node, dict) or part not in node:
                where = ".".join(parts[:i]) or "the file"
                raise ValueError(f"{self.source}: missing {field!r} (no {part!r} in {where})")
            node = node[part]
        return node

    def number(self, field: str, *, positive: bool = False) -> float:
        value = self.get(field)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, value, "must be a number")
        if not math.isfinite(value):
            raise self.fail(field, value, "must be finite")
        if positive and not value > 0:
            raise self.fail(field, value, "must be > 0")
        return float(value)

    def array(self, field: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        value = self.get(field)
        try:
            a = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as err:
            raise self.fail(field, value, "must be an array of numbers") from err
        if shape is not None and a.shape != shape:
            raise self.fail(field, value, f"must have shape {shape}, has {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
            raise self.fail(f"{field}{list(bad)}", a[bad].item(), "must be finite")
        return a

    def interval(self, field: str) -> np.ndarray:
        a = self.array(field, (2,))
        if not a[0] <= a[1]:
            raise self.fail(field, a.tolist(), "must be [lower, upper] with lower <= upper")
        return a


def _read_datum(rd: _Reader) -> dict:
    names = rd.get("aero.datum.regressor")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise rd.fail("aero.datum.regressor", names, "must be a list of regressor names")
    for n in names:
        if not _known_datum_regressor(n):
            raise rd.fail(
                "aero.datum.regressor",
                n,
                "unknown regressor (known: 1, a, a^k, b^k, |b|, |b|^k, a*|b|)",
            )
    longitudinal = np.zeros((len(names), 3))
    for j, coefficient in enumerate(_DATUM_LONGITUDINAL):
        field = f"aero.datum.{coefficient}"
        sign = _sign(rd, f"{field}.sign")
        _column(rd, f"{field}.column", coefficient)
        longitudinal[:, j] = sign * rd.array(f"{field}.published", (len(names),))
    alpha = rd.array("aero.datum.Cn.alpha_deg")
    abs_beta = rd.array("aero.datum.Cn.abs_beta_deg")
    check_table(f"{rd.source}: aero.datum.Cn.alpha_deg", alpha)
    check_table(f"{rd.source}: aero.datum.Cn.abs_beta_deg", abs_beta)
    if abs_beta[0] != 0.0:
        raise rd.fail("aero.datum.Cn.abs_beta_deg[0]", abs_beta[0], "must be 0 (|beta| table)")
    table = rd.array("aero.datum.Cn.table", (alpha.size, abs_beta.size))
    if np.any(table[:, 0] != 0.0):
        raise rd.fail("aero.datum.Cn.table[:, 0]", table[:, 0].tolist(), "Cn0 at beta 0 must be 0")
    # Odd extension: sign(b) T(a, |b|) as one table over signed beta, smooth through 0.
    beta = np.concatenate([-abs_beta[:0:-1], abs_beta])
    odd = np.concatenate([-table[:, :0:-1], table], axis=1)
    return dict(
        datum_regressors=tuple(names),
        datum_longitudinal=jnp.asarray(longitudinal),
        side_force_beta=jnp.asarray(rd.number("aero.datum.CY.beta_per_deg")),
        roll_beta=jnp.asarray(rd.number("aero.datum.Cl.beta_per_deg")),
        yaw_alpha_deg=jnp.asarray(alpha),
        yaw_beta_deg=jnp.asarray(beta),
        yaw_table=jnp.asarray(odd),
    )


def _sign(rd: _Reader, field: str) -> float:
    sign = rd.get(field)
    if isinstance(sign, bool) or sign not in (1, -1):
        raise rd.fail(field, sign, "must be +1 or -1")
    return float(sign)


def _column(rd: _Reader, field: str, coefficient: str) -> None:
    column = rd.get(field)
    if column != _COLUMN[coefficient]:
        raise rd.fail(field, column, f"{coefficient} is fed by the column {_COLUMN[coefficient]!r}")


def _read_controls(rd: _Reader) -> dict:
    controls = rd.get("aero.controls")
    unknown = sorted(set(controls) - set(_EFFECTOR_SECTIONS.values()))
    if unknown:
        raise rd.fail(
            "aero.controls",
            unknown[0],
            f"unknown effector (known: {sorted(_EFFECTOR_SECTIONS.values())})",
        )
    parsed = []
    for effector in EFFECTORS:
        section = f"aero.controls.{_EFFECTOR_SECTIONS[effector]}"
        names = rd.get(f"{section}.regressor")
        powers = [_alpha_power(n) if isinstance(n, str) else None for n in names]
        if not isinstance(names, list) or None in powers:
            raise rd.fail(f"{section}.regressor", names, "must be powers of alpha: 1, a, a^k")
        entries = {k: v for k, v in rd.get(section).items() if isinstance(v, dict)}
        entries.pop("sign_uncertain", None)
        for key in entries:
            if key not in COEFFICIENTS:
                raise rd.fail(section, key, f"unknown coefficient (known: {list(COEFFICIENTS)})")
        parsed.append((effector, section, powers, entries))
    n_powers = 1 + max(max(p) for _, _, p, _ in parsed)
    poly = np.zeros((len(EFFECTORS), n_powers, len(COEFFICIENTS)))
    uses_abs = np.zeros((len(EFFECTORS), len(COEFFICIENTS)), dtype=bool)
    for e, (_, section, powers, entries) in enumerate(parsed):
        for coefficient in entries:
            field = f"{section}.{coefficient}"
            c = COEFFICIENTS.index(coefficient)
            sign = _sign(rd, f"{field}.sign")
            _column(rd, f"{field}.column", coefficient)
            multiplier = rd.get(f"{field}.multiplier")
            if multiplier not in _MULTIPLIERS:
                raise rd.fail(f"{field}.multiplier", multiplier, f"must be one of {_MULTIPLIERS}")
            published = rd.array(f"{field}.published", (len(powers),))
            poly[e, powers, c] = sign * published
            uses_abs[e, c] = multiplier == "abs_deflection"
    return dict(
        control_polynomials=jnp.asarray(poly),
        control_uses_abs=tuple(tuple(bool(x) for x in row) for row in uses_abs),
    )


def _read_damping(rd: _Reader) -> dict:
    alpha = rd.array("aero.damping.alpha_deg")
    check_table(f"{rd.source}: aero.damping.alpha_deg", alpha)
    tables = [
        rd.array(f"aero.damping.{coefficient}.{rate}", alpha.shape)
        for coefficient, rate in (_DAMPING_KEYS[t] for t in DAMPING_TERMS)
    ]
    return dict(damping_alpha_deg=jnp.asarray(alpha), damping=jnp.asarray(np.stack(tables)))


def _read_mass(rd: _Reader) -> dict:
    ixx, iyy, izz = (
        rd.number(f"mass_properties.{k}_kg_m2", positive=True) for k in "ixx iyy izz".split()
    )
    ixz = rd.number("mass_properties.ixz_kg_m2")
    inertia = np.array([[ixx, 0.0, -ixz], [0.0, iyy, 0.0], [-ixz, 0.0, izz]])
    principal = np.linalg.eigvalsh(inertia)
    if principal[0] <= 0:
        raise rd.fail(
            "mass_properties.ixz_kg_m2",
            ixz,
            f"makes the inertia tensor not positive definite "
            f"(needs Ixz^2 < Ixx Izz = {ixx * izz:.6g})",
        )
    if principal[0] + principal[1] < principal[2] * (1.0 - 1e-12):
        raise rd.fail(
            "mass_properties",
            [ixx, iyy, izz, ixz],
            "principal moments must satisfy the "
            "triangle inequality I1 + I2 >= I3 of a physical body",
        )
    return dict(
        mass=jnp.asarray(rd.number("mass_properties.mass_kg", positive=True)),
        ixx=jnp.asarray(ixx),
        iyy=jnp.asarray(iyy),
        izz=jnp.asarray(izz),
        ixz=jnp.asarray(ixz),
    )


def _read_limits(rd: _Reader) -> np.ndarray:
    wing = rd.interval("controls.limits_deg.wing_flaps")
    upper = rd.interval("controls.limits_deg.upper_body_flaps")
    lower = rd.interval("controls.limits_deg.lower_body_flaps")
    rudder = rd.interval("controls.limits_deg.rudder")
    return np.deg2rad(np.stack([wing, wing, rudder, upper, upper, lower, lower]))


def load_reentry_vehicle(path: str | Path) -> ReentryVehicle:
    """Read a re-entry vehicle description (TOML, e.g. ``configs/vehicles/hl20.toml``).

    Returns:
        The validated :class:`ReentryVehicle` (nominal: all dispersion factors 1).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the file is not TOML or not ``kind = "reentry_vehicle"``; a key is
            missing; a number is not finite; mass, inertia, reference geometry are not
            positive; stations lie off the body; a sign is not +-1; a multiplier, regressor,
            column, coefficient or effector is unknown; a table is not strictly increasing
            or has the wrong shape; the inertia tensor is not physical. The message names
            the file, the field, the value and the rule.
    """
    path = vehicle_file(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path.name}: not valid TOML: {err}") from err
    rd = _Reader(data, path.name)
    kind = rd.get("vehicle.kind")
    if kind != "reentry_vehicle":
        raise rd.fail("vehicle.kind", kind, "expected 'reentry_vehicle'")
    length = rd.number("geometry.length_m", positive=True)
    stations = {}
    for key in ("cg_station_m", "moment_reference_station_m"):
        x = rd.number(f"geometry.{key}")
        if not 0.0 <= x <= length:
            raise rd.fail(
                f"geometry.{key}", x, f"must lie on the body, in [0, length_m = {length}]"
            )
        stations[key] = jnp.asarray(x)
    aero = HL20Aerodynamics(
        **_read_datum(rd),
        **_read_controls(rd),
        **_read_damping(rd),
        reference_area=jnp.asarray(rd.number("geometry.reference_area_m2", positive=True)),
        span=jnp.asarray(rd.number("geometry.span_m", positive=True)),
        chord=jnp.asarray(rd.number("geometry.chord_m", positive=True)),
        cg_station=stations["cg_station_m"],
        moment_reference_station=stations["moment_reference_station_m"],
        alpha_limits_deg=jnp.asarray(rd.interval("validity.alpha_deg")),
        beta_limits_deg=jnp.asarray(rd.interval("validity.beta_deg")),
    )
    return ReentryVehicle(
        name=str(data["vehicle"].get("name", path.stem)),
        **_read_mass(rd),
        aero=aero,
        surface_limits=jnp.asarray(_read_limits(rd)),
        length=jnp.asarray(length),
    )


# --------------------------------------------------------------------------------------
# Perturbations (thesis Table 4.1)
# --------------------------------------------------------------------------------------

PERTURBATION_EFFECTORS = ("de", "da", "dr", "dfp", "dfn", "ddf")  # EFFECTORS order
PERTURBATION_COEFFICIENTS = ("Cx", "Cy", "Cz", "Cl", "Cm", "Cn")  # COEFFICIENTS order
PERTURBATION_KEYS = (
    *PERTURBATION_COEFFICIENTS,
    *(f"{c}_{e}" for c in PERTURBATION_COEFFICIENTS for e in PERTURBATION_EFFECTORS),
)
"""Every aerodynamic factor a perturbation can scale: ``Cx .. Cn`` (the datum) and
``<coefficient>_<effector>`` (an effector's increment), as in ``cases.perturbation``."""


def perturbation_target(key: str) -> tuple[str, tuple[int, ...]]:
    """``"Cm"`` -> datum factor of Cm; ``"Cl_da"`` -> control factor (aileron, Cl): the
    factor array and the index a key of :data:`PERTURBATION_KEYS` scales (``KeyError``
    for any other key)."""
    coef, _, effector = key.partition("_")
    if coef not in PERTURBATION_COEFFICIENTS or (
        effector and effector not in PERTURBATION_EFFECTORS
    ):
        raise KeyError(key)
    j = PERTURBATION_COEFFICIENTS.index(coef)
    if not effector:
        return "datum", (j,)
    return "control", (PERTURBATION_EFFECTORS.index(effector), j)


def perturbed_vehicle(vehicle: ReentryVehicle, perturbation: dict[str, float]) -> ReentryVehicle:
    """The vehicle with aerodynamic factors ``1 + fraction`` (Table 4.1).

    Keys: ``Cx, Cy, Cz, Cl, Cm, Cn`` scale the datum coefficient (the bare airframe);
    ``<coefficient>_<effector>`` (effector ``de, da, dr, dfp, dfn, ddf`` of
    ``jaxfc.vehicles.EFFECTORS``) scales that effector's increment of that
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
