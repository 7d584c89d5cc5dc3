"""The flexible launch vehicle: rigid body, one slosh pendulum and the first bending mode.

Thesis eq. (3.16)-(3.17), the model of chapter 3, with the coefficients of
:meth:`jaxfc.vehicles.LaunchVehicle.flexible_coefficients` at time ``t``.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ..vehicles._launch_vehicle import FlexibleCoefficients, LaunchVehicle
from ._base import AbstractPitchPlant, Scalar


class FlexiblePitchPlant(AbstractPitchPlant):
    """Rigid body + slosh pendulum + first bending mode, eq. (3.16)-(3.17).

    States ``x = [theta, theta_dot, tau, tau_dot, q, q_dot]``: attitude (rad), pitch rate
    (rad/s), slosh pendulum angle (rad) and its rate (rad/s), the bending mode's generalised
    coordinate (m, the nose-tip deflection) and its rate (m/s). Inputs: engine deflection
    ``delta`` (rad) and the wind angle of attack ``alpha_w`` (rad). As in the thesis the drift
    is neglected, ``alpha = theta + alpha_w``. With the frozen-time coefficients
    (:class:`~jaxfc.vehicles.FlexibleCoefficients`),

    .. math::

        \\ddot\\theta &= \\mu_\\alpha \\alpha - \\mu_p \\tau
            - \\frac{T_c (l_c \\sigma_{lt} + \\varphi_{lt})}{I} q + \\mu_c \\delta \\\\
        a_z &= \\frac{-L_\\alpha \\alpha + T_c (\\delta - \\sigma_{lt} q) + m_p a_x \\tau}{m_0} \\\\
        \\ddot\\tau &= -\\omega_p^2 \\tau - 2 \\zeta_p \\omega_p \\dot\\tau
            + \\frac{(l_p - L_p) \\ddot\\theta - a_z}{L_p} \\\\
        \\ddot q &= \\left(-\\omega_q^2 + \\frac{T_c \\sigma_{lt} \\varphi_{lt}}{M}\\right) q
            - 2 \\zeta_q \\omega_q \\dot q - \\frac{T_c \\varphi_{lt}}{M} \\delta

    with ``omega_p^2 = a_x / L_p``. ``a_z`` is the lateral acceleration of the vehicle's
    rigid part (the bracket ``w' - U_0 theta'`` of eq. 3.5): lift, the deflected thrust
    tilted by the local slope at the gimbal, and the pendulum's pull at its hinge. The
    pendulum equation is eq. (3.5) with ``theta''`` substituted; expanded, it is the second
    line of eq. (3.16) term by term (``A_p41``, ``A_p43``, ``A_p44``, ``A_p45`` of 3.17). Two
    misprints of the thesis are corrected by that derivation and by units: the damping term
    acts on ``tau_dot`` (as ``A_p44`` says, not on ``tau``), and the deflection enters the
    pendulum as ``-(1/L_p)(T_c/m_0 - (l_p - L_p) mu_c) delta`` (as in 3.16, not ``B_p4``'s
    ``+(T_c/m_0 - ...)``, which is not an angular acceleration). The wind enters wherever
    ``alpha`` does (``mu_alpha`` and ``L_alpha``), as in chapter 2.

    Signs: the mode shape ``phi`` is positive on the side the nose moves for positive
    ``theta`` and the slope is ``sigma = -d phi/dl`` (eq. 3.13, stations aft); with that
    convention every term above follows from the forces (thrust line displaced by
    ``phi_lt q`` and tilted by ``sigma_lt q``; generalised force ``-T_c phi_lt (delta -
    sigma_lt q)``). The sensors see eq. (3.17):
    ``theta_m = theta + sigma_pos q``, ``rate_m = theta_dot + sigma_r q_dot``.

    Example:
        >>> from jaxfc.vehicles import load_launch_vehicle
        >>> plant = FlexiblePitchPlant(load_launch_vehicle("configs/vehicles/slv_generic.toml"))
        >>> a, b, e = plant.matrices(50.0)  # shapes (6, 6), (6, 1), (6, 1)
        >>> theta_m, rate_m = plant.sensed(50.0, plant.init())
    """

    vehicle: LaunchVehicle

    def __check_init__(self):
        if self.vehicle.slosh is None or self.vehicle.bending is None:
            missing = "[slosh]" if self.vehicle.slosh is None else "[bending]"
            raise ValueError(
                f"FlexiblePitchPlant: vehicle {self.vehicle.name!r} has no {missing} section; "
                "the flexible model needs slosh and bending tables (use a rigid plant instead)"
            )

    def init(self) -> Float[Array, " 6"]:
        return jnp.zeros(6)

    def angle_of_attack(self, t: Scalar, x: Float[Array, " 6"], alpha_w: Scalar) -> Scalar:
        return x[0] + alpha_w

    def signals(self, t: Scalar, x: Float[Array, " 6"]) -> dict[str, Scalar]:
        """Slosh displacement ``tau`` and bending coordinate ``q`` for time histories."""
        return {"slosh": x[2], "bending": x[4]}

    def sensed(self, t: Scalar, x: Float[Array, " 6"]) -> tuple[Scalar, Scalar]:
        """``(theta + sigma_pos q, theta_dot + sigma_r q_dot)``, eq. (3.17)."""
        c = self.vehicle.flexible_coefficients(t)
        return x[0] + c.slope_at_attitude_sensor * x[4], x[1] + c.slope_at_rate_sensor * x[5]

    def derivative(
        self, t: Scalar, x: Float[Array, " 6"], delta: Scalar, alpha_w: Scalar
    ) -> Float[Array, " 6"]:
        c = self.vehicle.flexible_coefficients(t)
        theta, rate, tau, tau_dot, q, q_dot = x
        alpha = theta + alpha_w
        theta_dd = (
            c.rigid.mu_alpha * alpha - c.mu_p * tau - _bending_moment(c) * q + c.rigid.mu_c * delta
        )
        lateral_accel = (
            -c.lift_slope * alpha
            + c.control_thrust * (delta - c.slope_at_gimbal * q)
            + c.slosh_mass * c.axial_accel * tau
        ) / c.rigid_mass
        mass_arm = c.slosh_arm - c.slosh_length
        tau_dd = (
            mass_arm * theta_dd - lateral_accel - c.axial_accel * tau
        ) / c.slosh_length - 2.0 * c.slosh_damping * c.slosh_frequency * tau_dot
        q_dd = (
            -(c.bending_frequency**2 - _thrust_stiffness(c)) * q
            - 2.0 * c.bending_damping * c.bending_frequency * q_dot
            - c.control_thrust * c.shape_at_gimbal / c.generalised_mass * delta
        )
        return jnp.stack([rate, theta_dd, tau_dot, tau_dd, q_dot, q_dd])

    def matrices(
        self, t: Scalar
    ) -> tuple[Float[Array, "6 6"], Float[Array, "6 1"], Float[Array, "6 1"]]:
        """``(A_p, B_p, E_p)`` of eq. (3.17) at frozen time ``t``:
        ``x' = A_p x + B_p delta + E_p alpha_w``.

        The entries are the thesis's closed forms (``A_p12 = 1``, ``A_p21 = mu_alpha``,
        ``A_p23 = -mu_p``, ``A_p25 = -T_c (l_c sigma_lt + phi_lt) / I``, ...), with ``B_p4``
        as in eq. (3.16); ``E_p`` is the aerodynamic part of the first column.
        """
        c = self.vehicle.flexible_coefficients(t)
        length, arm = c.slosh_length, c.slosh_arm - c.slosh_length
        m0, thrust = c.rigid_mass, c.control_thrust
        mu_a, mu_c = c.rigid.mu_alpha, c.rigid.mu_c
        a41 = (c.lift_slope / m0 + arm * mu_a) / length
        entries = {
            (0, 1): 1.0,
            (1, 0): mu_a,
            (1, 2): -c.mu_p,
            (1, 4): -_bending_moment(c),
            (2, 3): 1.0,
            (3, 0): a41,
            (3, 2): -((1.0 + c.slosh_mass / m0) * c.axial_accel + arm * c.mu_p) / length,
            (3, 3): -2.0 * c.slosh_damping * c.slosh_frequency,
            (3, 4): (thrust * c.slope_at_gimbal / m0 - arm * _bending_moment(c)) / length,
            (4, 5): 1.0,
            (5, 4): -(c.bending_frequency**2) + _thrust_stiffness(c),
            (5, 5): -2.0 * c.bending_damping * c.bending_frequency,
        }
        a = jnp.zeros((6, 6))
        for (i, j), value in entries.items():
            a = a.at[i, j].set(value)
        b = jnp.zeros((6, 1))
        b = b.at[1, 0].set(mu_c)
        b = b.at[3, 0].set(-(thrust / m0 - arm * mu_c) / length)
        b = b.at[5, 0].set(-thrust * c.shape_at_gimbal / c.generalised_mass)
        e = jnp.zeros((6, 1)).at[1, 0].set(mu_a).at[3, 0].set(a41)
        return a, b, e

    def output_matrix(self, t: Scalar) -> Float[Array, "2 6"]:
        """``C_p`` of eq. (3.17): ``[theta_m, rate_m] = C_p x`` (``D_p = 0``)."""
        c = self.vehicle.flexible_coefficients(t)
        c_p = jnp.eye(2, 6)
        return c_p.at[0, 4].set(c.slope_at_attitude_sensor).at[1, 5].set(c.slope_at_rate_sensor)


def _bending_moment(c: FlexibleCoefficients) -> Scalar:
    """``T_c (l_c sigma_lt + phi_lt) / I`` (1/(m s^2)): pitch acceleration per unit ``q``."""
    arm = c.control_arm * c.slope_at_gimbal + c.shape_at_gimbal
    return c.control_thrust * arm / c.pitch_inertia


def _thrust_stiffness(c: FlexibleCoefficients) -> Scalar:
    """``T_c sigma_lt phi_lt / M`` (1/s^2): the follower thrust's change of modal stiffness."""
    return c.control_thrust * c.slope_at_gimbal * c.shape_at_gimbal / c.generalised_mass
