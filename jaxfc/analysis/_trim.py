# ruff: noqa: F722  (jaxtyping shape strings such as " 12" are not forward annotations)
"""Trim and linearisation of the re-entry vehicle, thesis section 4.2, eq. (4.10)-(4.23).

**Trim.** An unpowered vehicle cannot hold speed and flight-path angle at will: in a
steady straight glide (``beta = phi = p = q = r = 0``, still air) lift balances
``W cos(gamma)`` and drag balances ``-W sin(gamma)``, so at a given altitude and airspeed
the glide angle is set by the trimmed lift-to-drag ratio. :func:`trim` therefore solves

.. math::

    \\dot u(z) = \\dot w(z) = \\dot q(z) = 0

(the other accelerations vanish by symmetry) for three unknowns ``z``:

* default (``flight_path_angle=None``): ``z = (alpha, delta_e, gamma)`` with
  ``theta = alpha + gamma``: the equilibrium glide, ``gamma`` is an output;
* ``flight_path_angle`` given (an outer glide slope steeper than the clean glide):
  ``z = (alpha, delta_e, s)`` with ``theta = alpha + gamma`` and ``s`` the speed brake, the
  symmetric opening of the body flaps (:meth:`~jaxfc.vehicles.ControlMixer.elevon_rudder`),
  which adds drag; ``s < 0`` means the requested glide is shallower than the vehicle can
  fly unpowered, and :meth:`TrimPoint.check` refuses it.

The thesis trims only the moments and leaves the forces to guidance ("only the moments can
be balanced", section 4.2); balancing the forces as well gives the steady glide whose
linearisation is (4.10)-(4.23), and its moment balance is the thesis's trim. The altitude
is frozen: a descending trim is an instantaneous equilibrium of the
accelerations (the density gradient along the descent is slow and appears as the
altitude column of the full linear model). The equations are solved by Newton's method
with the Jacobian from ``jax.jacfwd``: three smooth equations in three unknowns converge
quadratically from a fixed guess in a handful of steps, a fixed step count keeps the solve
jit-, vmap- and grad-friendly, and it needs no dependency beyond JAX (optimistix would add
a dependency the project does not declare, for no gain on a 3 x 3 problem).

Defaults: 3000 m and 150 m/s (about Mach 0.46, qbar 10 kPa), the start of a lifting-body
approach and landing, at the airspeed of the TM-4302 check vector. The thesis gives no
numbers (the vehicle is "dropped from a helicopter", pulls up and flares, section 4.4.1).

**Linearisation.** ``A = df/dx``, ``B = df/du`` by ``jax.jacfwd`` about the trim, with the
12 body states of :mod:`jaxfc.plants` and the inputs of eq. (4.8),
``u = (delta_ail, delta_e, delta_rud)`` through the mixer. The decoupled models of the
thesis are read off after the change of coordinates
``y = (V, alpha, beta, p_s, q, r_s, phi, theta, psi, north, east, altitude)``
(``p_s, r_s`` the stability-axis rates of (4.15) at ``alpha_0``), ``A_y = J A J^-1``,
``B_y = J B`` with ``J = dy/dx``:

* longitudinal (4.10): states ``(V, alpha, q, theta)``, input ``delta_e``;
* short period (4.11): states ``(alpha, q)``, input ``delta_e``;
* lateral-directional (4.23): states ``(phi, beta, p_s, r_s)``, inputs
  ``(delta_ail, delta_rud)``.

The coupling between the two sets is exactly zero at a symmetric trim; what the thesis
drops is the altitude column (density gradient) and the position states.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ..plants._rlv import STATE_NAMES, RLVPlant
from ..vehicles._hl20 import SURFACES, ControlMixer

Scalar = Float[Array, ""]

DEFAULT_ALTITUDE_M = 3000.0
DEFAULT_AIRSPEED_M_S = 150.0
DEMAND_NAMES = ("delta_ail", "delta_e", "delta_rud")
"""The control demands of eq. (4.8), rad."""
FLIGHT_STATE_NAMES = (
    "V",
    "alpha",
    "beta",
    "p_s",
    "q",
    "r_s",
    "phi",
    "theta",
    "psi",
    "north",
    "east",
    "altitude",
)
"""States after the change to air-data and stability-axis coordinates."""

_NEWTON_STEPS = 12
_GUESS_ALPHA = np.deg2rad(8.0)
_GUESS_GAMMA = np.deg2rad(-15.0)
_GUESS_SPEED_BRAKE = np.deg2rad(10.0)
# Trim acceptance: accelerations below these (m/s^2, rad/s^2) count as zero.
_LINEAR_TOL = 1e-4
_ANGULAR_TOL = 1e-5
_ANGLE_TOL = 1e-8  # rad: a speed brake this far below 0 is 0
_ACCELERATIONS = (0, 1, 2, 3, 4, 5)  # u, v, w, p, q, r derivatives


class TrimPoint(eqx.Module):
    """A trimmed steady glide.

    Attributes:
        state: ``(12,)`` trim state (``jaxfc.plants.STATE_NAMES``).
        demand: ``(3,)`` trim demands ``(delta_ail, delta_e, delta_rud)``, rad.
        mixer: the control mixer (its body-flap offset holds the speed brake).
        airspeed: m/s. altitude: m.
        alpha, theta, flight_path_angle: rad (``gamma = theta - alpha``).
        speed_brake: symmetric body-flap opening, rad.
        residual: ``(6,)`` accelerations ``(u', v', w', p', q', r')`` at the trim.
    """

    state: Float[Array, " 12"]
    demand: Float[Array, " 3"]
    mixer: ControlMixer
    airspeed: Scalar
    altitude: Scalar
    alpha: Scalar
    theta: Scalar
    flight_path_angle: Scalar
    speed_brake: Scalar
    residual: Float[Array, " 6"]

    @property
    def elevon(self) -> Scalar:
        """Symmetric elevon (elevator) deflection ``delta_e``, rad, + trailing edge down."""
        return self.demand[1]

    @property
    def effectors(self) -> Float[Array, " 6"]:
        """Aero-effector deflections at trim, rad."""
        return self.mixer.effectors(self.demand)

    def check(self, plant: RLVPlant) -> TrimPoint:
        """Raise ``ValueError`` unless the trim converged, is physical and within limits."""
        lin = np.abs(np.asarray(self.residual)[:3]).max()
        ang = np.abs(np.asarray(self.residual)[3:]).max()
        if not (lin <= _LINEAR_TOL and ang <= _ANGULAR_TOL):
            raise ValueError(
                f"trim: no steady glide found at altitude = {float(self.altitude)} m, "
                f"airspeed = {float(self.airspeed)} m/s: residual accelerations "
                f"{np.asarray(self.residual).tolist()} (rule: below {_LINEAR_TOL} m/s^2 and "
                f"{_ANGULAR_TOL} rad/s^2); the lift needed may be out of reach within the "
                f"model's alpha envelope: try a higher airspeed or lower altitude"
            )
        if float(self.speed_brake) < -_ANGLE_TOL:
            raise ValueError(
                f"trim: flight_path_angle = {np.rad2deg(float(self.flight_path_angle)):.3f} deg "
                f"needs speed_brake = {np.rad2deg(float(self.speed_brake)):.3f} deg: the speed "
                f"brake must be >= 0, so the glide must be at least as steep as the clean "
                f"glide (omit flight_path_angle to get it)"
            )
        aero = plant.vehicle.aero
        alpha_deg = np.rad2deg(float(self.alpha))
        lo, hi = np.asarray(aero.alpha_limits_deg)
        if not lo <= alpha_deg <= hi:
            raise ValueError(
                f"trim: alpha = {alpha_deg:.3f} deg: outside the aerodynamic model's "
                f"validity [{lo}, {hi}] deg"
            )
        surfaces = np.asarray(self.mixer.surfaces(self.demand))
        limits = np.asarray(plant.vehicle.surface_limits)
        for name, x, (lo, hi) in zip(SURFACES, surfaces, limits, strict=True):
            if not lo - 1e-12 <= x <= hi + 1e-12:
                raise ValueError(
                    f"trim: {name} = {np.rad2deg(x):.3f} deg: outside its limits "
                    f"[{np.rad2deg(lo):.1f}, {np.rad2deg(hi):.1f}] deg"
                )
        return self


def _glide_state(airspeed, altitude, alpha, theta) -> Float[Array, " 12"]:
    return RLVPlant.state(
        airspeed,
        alpha,
        0.0,
        euler=jnp.stack([0.0 * theta, theta, 0.0 * theta]),
        position=jnp.stack([0.0 * altitude, 0.0 * altitude, altitude]),
    )


@eqx.filter_jit
def _solve(plant, altitude, airspeed, given, fixed_gamma):
    """Newton solve of the trim; ``given`` is gamma if ``fixed_gamma`` (0/1) else the brake.

    The mode is data, not structure, so both kinds of trim share one compilation.
    """

    def unpack(z):
        alpha, elevon, unknown = z
        gamma = jnp.where(fixed_gamma, given, unknown)
        brake = jnp.where(fixed_gamma, unknown, given)
        return alpha, elevon, gamma, brake

    def build(z):
        alpha, elevon, gamma, brake = unpack(z)
        x = _glide_state(airspeed, altitude, alpha, alpha + gamma)
        mixer = ControlMixer.elevon_rudder(brake)
        demand = jnp.stack([0.0 * elevon, elevon, 0.0 * elevon])
        return x, mixer, demand

    def accelerations(z):
        x, mixer, demand = build(z)
        return plant.derivative(0.0, x, mixer.effectors(demand))[jnp.array(_ACCELERATIONS)]

    def residual(z):
        return accelerations(z)[jnp.array([0, 2, 4])]  # u', w', q'

    def newton_step(_, z):
        return z - jnp.linalg.solve(jax.jacfwd(residual)(z), residual(z))

    guess = jnp.where(fixed_gamma, _GUESS_SPEED_BRAKE, _GUESS_GAMMA)
    z0 = jnp.array([_GUESS_ALPHA, 0.0, guess], dtype=airspeed.dtype)
    z = jax.lax.fori_loop(0, _NEWTON_STEPS, newton_step, z0)
    alpha, _, gamma, brake = unpack(z)
    x, mixer, demand = build(z)
    return TrimPoint(
        state=x,
        demand=demand,
        mixer=mixer,
        airspeed=airspeed,
        altitude=altitude,
        alpha=alpha,
        theta=alpha + gamma,
        flight_path_angle=gamma,
        speed_brake=brake,
        residual=accelerations(z),
    )


def trim(
    plant: RLVPlant,
    altitude: ArrayLike = DEFAULT_ALTITUDE_M,
    airspeed: ArrayLike = DEFAULT_AIRSPEED_M_S,
    flight_path_angle: ArrayLike | None = None,
    *,
    speed_brake: ArrayLike = 0.0,
    check: bool = True,
) -> TrimPoint:
    """Trim a steady straight glide at ``altitude`` (m) and ``airspeed`` (m/s).

    Args:
        plant: the 6-DoF plant (aero and gravity on).
        altitude: geometric altitude, m.
        airspeed: true airspeed, m/s.
        flight_path_angle: None for the equilibrium glide at ``speed_brake``; else the
            glide angle (rad, negative descending) to hold with the speed brake.
        speed_brake: body-flap opening (rad) when ``flight_path_angle`` is None.
        check: run :meth:`TrimPoint.check` (needs concrete values: pass False under jit
            or vmap).

    Returns:
        The :class:`TrimPoint`.

    Example:
        >>> point = trim(plant)  # the clean equilibrium glide at 3000 m, 150 m/s
        >>> steep = trim(plant, flight_path_angle=point.flight_path_angle - 0.02)
    """
    if not (plant.include_aero and plant.include_gravity):
        raise ValueError(
            "trim: the plant must include aero and gravity (include_aero, "
            "include_gravity = True) to have a glide equilibrium"
        )
    fixed_gamma = flight_path_angle is not None
    given = flight_path_angle if fixed_gamma else speed_brake
    point = _solve(
        plant,
        jnp.asarray(altitude, dtype=float),
        jnp.asarray(airspeed, dtype=float),
        jnp.asarray(given, dtype=float),
        jnp.asarray(fixed_gamma),
    )
    return point.check(plant) if check else point


class LinearModel(eqx.Module):
    """``x' = A x + B u`` about a trim (perturbation variables).

    Attributes:
        a: ``(n, n)``. b: ``(n, m)``.
        state_names, input_names: names of the states and inputs, in order.
    """

    a: Float[Array, "n n"]
    b: Float[Array, "n m"]
    state_names: tuple[str, ...] = eqx.field(static=True)
    input_names: tuple[str, ...] = eqx.field(static=True)

    def entry(self, row: str, column: str) -> Scalar:
        """``A[row, column]`` or, if ``column`` is an input, ``B[row, column]``, by name."""
        i = self.state_names.index(row)
        if column in self.input_names:
            return self.b[i, self.input_names.index(column)]
        return self.a[i, self.state_names.index(column)]

    def select(self, states: tuple[str, ...], inputs: tuple[str, ...]) -> LinearModel:
        """The sub-model on ``states`` driven by ``inputs`` (other states held at 0)."""
        i = jnp.array([self.state_names.index(s) for s in states])
        j = jnp.array([self.input_names.index(u) for u in inputs])
        return LinearModel(self.a[i][:, i], self.b[i][:, j], tuple(states), tuple(inputs))

    def modes(self) -> list[tuple[complex, float, float]]:
        """Eigenvalues with natural frequency (rad/s) and damping ratio, slowest first.

        For a real eigenvalue ``lambda`` the frequency is ``|lambda|`` and the damping
        ``-sign(lambda)``; complex pairs are listed once (positive imaginary part).
        """
        out = []
        for lam in np.linalg.eigvals(np.asarray(self.a, dtype=float)):
            if lam.imag < -1e-12:
                continue
            wn = abs(lam)
            out.append((complex(lam), float(wn), float(-lam.real / wn) if wn > 0 else 1.0))
        return sorted(out, key=lambda m: m[1])


@eqx.filter_jit
def linearise(plant: RLVPlant, point: TrimPoint) -> LinearModel:
    """The full 12-state model about ``point``: ``A = df/dx``, ``B = df/du`` (jax.jacfwd).

    States ``jaxfc.plants.STATE_NAMES``; inputs ``DEMAND_NAMES``, eq. (4.8), through
    the trim's mixer.
    """

    def f(x, demand):
        return plant.derivative(0.0, x, point.mixer.effectors(demand))

    a, b = jax.jacfwd(f, argnums=(0, 1))(point.state, point.demand)
    return LinearModel(a, b, STATE_NAMES, DEMAND_NAMES)


def _flight_coordinates(x: Float[Array, " 12"], alpha0: Scalar) -> Float[Array, " 12"]:
    u, v, w = x[0:3]
    airspeed = jnp.sqrt(u**2 + v**2 + w**2)
    p, q, r = x[3:6]
    ca, sa = jnp.cos(alpha0), jnp.sin(alpha0)
    return jnp.stack(
        [
            airspeed,
            jnp.arctan2(w, u),
            jnp.arcsin(v / airspeed),
            p * ca + r * sa,  # p_s, eq. (4.15)
            q,
            -p * sa + r * ca,  # r_s
            *x[6:],
        ]
    )


@eqx.filter_jit
def _to_flight_coordinates(body: LinearModel, point: TrimPoint) -> LinearModel:
    jac = jax.jacfwd(_flight_coordinates)(point.state, point.alpha)
    a = jac @ jnp.linalg.solve(jac.T, body.a.T).T  # J A J^-1
    return LinearModel(a, jac @ body.b, FLIGHT_STATE_NAMES, DEMAND_NAMES)


def flight_model(plant: RLVPlant, point: TrimPoint) -> LinearModel:
    """The 12-state model in ``FLIGHT_STATE_NAMES`` coordinates, ``J A J^-1`` and ``J B``."""
    return _to_flight_coordinates(linearise(plant, point), point)


def longitudinal_model(plant: RLVPlant, point: TrimPoint) -> LinearModel:
    """Eq. (4.10): states ``(V, alpha, q, theta)``, input ``delta_e``.

    .. math::

        A = \\begin{pmatrix} X_V & X_\\alpha & 0 & -g\\cos\\gamma_0 \\\\
        Z_V/V_0 & Z_\\alpha/V_0 & 1 + Z_q/V_0 & -g\\sin\\gamma_0/V_0 \\\\
        M_V & M_\\alpha & M_q & 0 \\\\ 0 & 0 & 1 & 0 \\end{pmatrix}
    """
    return flight_model(plant, point).select(("V", "alpha", "q", "theta"), ("delta_e",))


def short_period_model(plant: RLVPlant, point: TrimPoint) -> LinearModel:
    """Eq. (4.11): states ``(alpha, q)``, input ``delta_e``;
    ``A = [[Z_alpha/V0, 1 + Z_q/V0], [M_alpha, M_q]]``, ``B = [Z_de/V0, M_de]``."""
    return flight_model(plant, point).select(("alpha", "q"), ("delta_e",))


def lateral_directional_model(plant: RLVPlant, point: TrimPoint) -> LinearModel:
    """Eq. (4.23): states ``(phi, beta, p_s, r_s)``, inputs ``(delta_ail, delta_rud)``.

    .. math::

        A = \\begin{pmatrix} 0 & 0 & \\cos\\gamma_0/\\cos\\theta_0 &
        \\sin\\gamma_0/\\cos\\theta_0 \\\\
        g\\cos\\theta_0/V_0 & Y_\\beta/V_0 & Y_p/V_0 & Y_r/V_0 - 1 \\\\
        0 & L_\\beta & L_p & L_r \\\\ 0 & N_\\beta & N_p & N_r \\end{pmatrix}
    """
    return flight_model(plant, point).select(
        ("phi", "beta", "p_s", "r_s"), ("delta_ail", "delta_rud")
    )
