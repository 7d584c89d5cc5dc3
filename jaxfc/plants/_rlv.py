# ruff: noqa: F722  (jaxtyping shape strings such as " 12" are not forward annotations)
"""Rigid-body 6-DoF equations of a winged re-entry vehicle, thesis eq. (4.1)-(4.7).

The approach and landing phase lasts a minute or two over a few tens of kilometres, so the
Earth is taken flat and non-rotating (an inertial north-east-down frame, constant gravity
``g``): Coriolis, centripetal and gravity-gradient terms are below 1e-3 g at 150 m/s and
do not matter for attitude control. The vehicle is unpowered; the forces are aerodynamic
and gravitational.

State ``x`` (12,), SI, the thesis's order (section 4.2):

===  ==========  =====================================================
 0   ``u``       body-axis velocity along x (forward), m/s
 1   ``v``       body-axis velocity along y (right wing), m/s
 2   ``w``       body-axis velocity along z (down), m/s
 3   ``p``       roll rate, rad/s
 4   ``q``       pitch rate, rad/s
 5   ``r``       yaw rate, rad/s
 6   ``phi``     bank (roll) angle, rad, right wing down positive
 7   ``theta``   pitch angle, rad, nose up positive
 8   ``psi``     heading, rad, clockwise from north
 9   ``north``   position north of the origin, m
10   ``east``    position east of the origin, m
11   ``altitude``  geometric altitude, m (up)
===  ==========  =====================================================

Equations (``omega = (p, q, r)``, ``v_b = (u, v, w)``):

.. math::

    m \\dot v_b = -\\omega \\times m v_b + F_a
        + m g\\,(-\\sin\\theta,\\ \\cos\\theta\\sin\\phi,\\ \\cos\\theta\\cos\\phi)
        \\quad (4.1)

    I \\dot\\omega = -\\omega \\times I\\omega + M_a \\quad (4.2)

    (\\dot\\phi, \\dot\\theta, \\dot\\psi) = E(\\phi, \\theta)\\,\\omega \\quad (4.3)

    (\\dot N, \\dot E, -\\dot h) = C_{bn}^T v_b, \\quad
    C_{bn} = R_1(\\phi) R_2(\\theta) R_3(\\psi) \\quad (4.7)

The aerodynamic forces and moments are ``F_a = qbar S (CX, CY, CZ)`` and
``M_a = qbar S (b Cl, c Cm, b Cn)`` with body-axis coefficients about the CG, evaluated at
the air-data angles of (4.4), ``V = |v_r|``, ``alpha = atan2(w_r, u_r)``,
``beta = asin(v_r / V)``, of the air-relative velocity ``v_r = v_b - C_bn w_ned``. Gusts in
the alpha and beta channels (thesis 4.4.3) add to those angles.

Two remarks on the thesis's printed equations. (4.5)-(4.6) resolve lift and drag into body
axes; with body-axis coefficients (as TM-4302 gives them) that step is not needed, and
the drag term of (4.5) in y, ``+D sin(beta)``, has the opposite sign of a drag opposing
the motion (``-D sin(beta)``). (4.7) multiplies ``(u, v, w)`` by ``C_bn``, the NED-to-body
rotation; body-to-NED is its transpose, used here. Euler angles are singular at
``theta = +-90 deg``.

``include_aero`` and ``include_gravity`` (static flags) switch the forces off: with both
off the body is torque-free and conserves kinetic energy and angular momentum; with
gravity only it conserves kinetic plus potential energy (tested).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..components._atmosphere import StandardAtmosphere
from ..vehicles._hl20 import ReentryVehicle

Scalar = Float[Array, ""]

STATE_NAMES = ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "north", "east", "altitude")
"""Names of the 12 states, in order."""
STANDARD_GRAVITY = 9.80665
"""m/s^2, the constant gravity of the flat-Earth model."""


def body_from_ned(phi: ArrayLike, theta: ArrayLike, psi: ArrayLike) -> Float[Array, "3 3"]:
    """The rotation ``C_bn = R1(phi) R2(theta) R3(psi)`` taking NED components to body axes."""
    cf, sf = jnp.cos(phi), jnp.sin(phi)
    ct, st = jnp.cos(theta), jnp.sin(theta)
    cp, sp = jnp.cos(psi), jnp.sin(psi)
    return jnp.array(
        [
            [ct * cp, ct * sp, -st],
            [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
            [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct],
        ]
    )


class Wind(eqx.Module):
    """Air-mass motion: a steady wind and gusts in the alpha and beta channels.

    Attributes:
        velocity_ned: ``(3,)`` velocity of the air relative to the ground in north-east-down
            axes, m/s (a 10 m/s wind *from* the north is ``(-10, 0, 0)``).
        gust_alpha: angle-of-attack gust, rad, added to the air-data alpha (thesis 4.4.3).
        gust_beta: sideslip gust, rad, added to the air-data beta.
    """

    velocity_ned: Float[Array, " 3"]
    gust_alpha: Scalar
    gust_beta: Scalar

    @classmethod
    def calm(cls) -> Wind:
        """No wind and no gust."""
        return cls(jnp.zeros(3), jnp.array(0.0), jnp.array(0.0))


class RLVPlant(eqx.Module):
    """Rigid re-entry vehicle over a flat, non-rotating Earth (see the module docstring).

    Attributes:
        vehicle: mass properties, geometry and aerodynamics.
        atmosphere: density against altitude (ICAO standard atmosphere).
        gravity: m/s^2.
        include_aero: static; False drops the aerodynamic forces and moments.
        include_gravity: static; False drops gravity.

    Example:
        >>> plant = RLVPlant.icao(load_reentry_vehicle("configs/vehicles/hl20.toml"))
        >>> x = RLVPlant.state(150.0, jnp.deg2rad(9.0), position=(0.0, 0.0, 3000.0))
        >>> xdot = plant.derivative(0.0, x, jnp.zeros(6))  # effectors: all surfaces at 0
    """

    vehicle: ReentryVehicle
    atmosphere: StandardAtmosphere
    gravity: Scalar = eqx.field(default_factory=lambda: jnp.array(STANDARD_GRAVITY))
    include_aero: bool = eqx.field(static=True, default=True)
    include_gravity: bool = eqx.field(static=True, default=True)

    @classmethod
    def icao(
        cls, vehicle: ReentryVehicle, *, include_aero: bool = True, include_gravity: bool = True
    ) -> RLVPlant:
        """The plant in the ICAO standard atmosphere."""
        return cls(
            vehicle,
            StandardAtmosphere.icao(),
            include_aero=include_aero,
            include_gravity=include_gravity,
        )

    @staticmethod
    def state(
        airspeed: ArrayLike,
        alpha: ArrayLike = 0.0,
        beta: ArrayLike = 0.0,
        rates: ArrayLike = (0.0, 0.0, 0.0),
        euler: ArrayLike = (0.0, 0.0, 0.0),
        position: ArrayLike = (0.0, 0.0, 0.0),
    ) -> Float[Array, " 12"]:
        """A state from air data (still air): ``u = V cos a cos b``, ``v = V sin b``,
        ``w = V sin a cos b``; ``rates`` (rad/s), ``euler = (phi, theta, psi)`` (rad),
        ``position = (north, east, altitude)`` (m)."""
        v = jnp.asarray(airspeed, dtype=float)
        body = v * jnp.stack(
            [jnp.cos(alpha) * jnp.cos(beta), jnp.sin(beta), jnp.sin(alpha) * jnp.cos(beta)]
        )
        rest = [jnp.asarray(z, dtype=float) for z in (rates, euler, position)]
        return jnp.concatenate([body, *rest])

    def air_data(
        self, x: Float[Array, " 12"], wind: Wind | None = None
    ) -> tuple[Scalar, Scalar, Scalar]:
        """True airspeed (m/s), angle of attack and sideslip (rad, gusts included), eq. (4.4)."""
        wind = Wind.calm() if wind is None else wind
        c_bn = body_from_ned(x[6], x[7], x[8])
        u, v, w = x[0:3] - c_bn @ wind.velocity_ned
        airspeed = jnp.sqrt(u**2 + v**2 + w**2)
        alpha = jnp.arctan2(w, u) + wind.gust_alpha
        beta = jnp.arcsin(v / airspeed) + wind.gust_beta
        return airspeed, alpha, beta

    def aero_forces_moments(
        self, x: Float[Array, " 12"], effectors: Float[Array, " 6"], wind: Wind | None = None
    ) -> tuple[Float[Array, " 3"], Float[Array, " 3"]]:
        """Aerodynamic force (N) and moment about the CG (N m), body axes.

        Args:
            x: the state.
            effectors: ``(6,)`` aero-effector deflections (rad), ``jaxfc.vehicles.EFFECTORS``
                order (use :class:`~jaxfc.vehicles.ControlMixer` to get them from demands).
            wind: air-mass motion; calm if None.
        """
        airspeed, alpha, beta = self.air_data(x, wind)
        aero = self.vehicle.aero
        c = aero(alpha, beta, x[3:6], airspeed, effectors)
        qbar_s = 0.5 * self.atmosphere.density(x[11]) * airspeed**2 * aero.reference_area
        force = qbar_s * jnp.stack([c.CX, c.CY, c.CZ])
        moment = qbar_s * jnp.stack([aero.span * c.Cl, aero.chord * c.Cm, aero.span * c.Cn])
        return force, moment

    def specific_force(
        self, x: Float[Array, " 12"], effectors: Float[Array, " 6"], wind: Wind | None = None
    ) -> Float[Array, " 3"]:
        """Accelerometer outputs ``(A_x, A_y, A_z)`` of (4.9): aerodynamic force / mass, m/s^2."""
        force, _ = self.aero_forces_moments(x, effectors, wind)
        return force / self.vehicle.mass

    def derivative(
        self,
        t: ArrayLike,
        x: Float[Array, " 12"],
        effectors: Float[Array, " 6"],
        wind: Wind | None = None,
    ) -> Float[Array, " 12"]:
        """Time derivative of the state, eq. (4.1)-(4.3) and (4.7).

        Args:
            t: time (s); unused (the plant is time-invariant), kept for ODE solvers.
            x: the state (see the module docstring).
            effectors: ``(6,)`` aero-effector deflections, rad.
            wind: air-mass motion; calm if None.
        """
        del t
        vb, omega = x[0:3], x[3:6]
        phi, theta, psi = x[6], x[7], x[8]
        mass = self.vehicle.mass
        inertia = self.vehicle.inertia
        force = jnp.zeros(3)
        moment = jnp.zeros(3)
        if self.include_aero:
            force, moment = self.aero_forces_moments(x, effectors, wind)
        if self.include_gravity:
            force = force + mass * self.gravity * jnp.stack(
                [-jnp.sin(theta), jnp.cos(theta) * jnp.sin(phi), jnp.cos(theta) * jnp.cos(phi)]
            )
        vb_dot = force / mass - jnp.cross(omega, vb)
        omega_dot = self.vehicle.inverse_inertia @ (moment - jnp.cross(omega, inertia @ omega))
        p, q, r = omega
        euler_dot = jnp.stack(
            [
                p + jnp.tan(theta) * (q * jnp.sin(phi) + r * jnp.cos(phi)),
                q * jnp.cos(phi) - r * jnp.sin(phi),
                (q * jnp.sin(phi) + r * jnp.cos(phi)) / jnp.cos(theta),
            ]
        )
        ned_dot = body_from_ned(phi, theta, psi).T @ vb
        position_dot = jnp.stack([ned_dot[0], ned_dot[1], -ned_dot[2]])
        return jnp.concatenate([vb_dot, omega_dot, euler_dot, position_dot])

    def energy(self, x: Float[Array, " 12"]) -> Scalar:
        """Mechanical energy (J): ``m|v|^2/2 + omega^T I omega/2`` (+ ``m g h`` with gravity)."""
        mass = self.vehicle.mass
        omega = x[3:6]
        e = 0.5 * mass * jnp.sum(x[0:3] ** 2) + 0.5 * omega @ self.vehicle.inertia @ omega
        if self.include_gravity:
            e = e + mass * self.gravity * x[11]
        return e

    def angular_momentum_ned(self, x: Float[Array, " 12"]) -> Float[Array, " 3"]:
        """Angular momentum about the CG in NED axes, ``C_bn^T I omega`` (kg m^2/s)."""
        return body_from_ned(x[6], x[7], x[8]).T @ (self.vehicle.inertia @ x[3:6])
