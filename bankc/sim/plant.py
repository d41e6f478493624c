"""The nonlinear plant: full rigid-body motion of the quadrotor (eq. 1-5), RK4 at 1 kHz.

The attitude is a unit quaternion q = [q_w, q_x, q_y, q_z] (Hamilton convention, body to
inertial), so the plant has no Euler-angle singularity; Euler angles are only an output,
read from the rotation matrix in the paper's yaw-pitch-roll convention (eq. 1):
R = Rz(yaw) Ry(pitch) Rx(roll), roll = atan2(R32, R33), pitch = -asin(R31),
yaw = atan2(R21, R11).

State vector, shape (13 + n,) for n rotors (17 for a quadrotor)::

    [0:3]   position xi in the inertial frame, m
    [3:6]   velocity v = xi_dot, m/s
    [6:10]  quaternion q (unit)
    [10:13] body rates omega = [p, q, r], rad/s
    [13:]   rotor speeds |Omega_i|, rad/s

Dynamics::

    xi_ddot   = -g e3 + R(q) [0, 0, T] / m                         (eq. 4)
    q_dot     = q * [0, omega] / 2                                 (kinematics; eq. 2 in Euler form)
    omega_dot = J^-1 (-omega x J omega + tau)                      (eq. 5)
    Omega_dot = (Omega_cmd - Omega) / tau_m   (tau_m > 0; else Omega = Omega_cmd)

with (T, tau) from the rotor speeds through eq. 3 (:meth:`bankc.quadrotor.Rotors.wrench`; the
mixer of any other layout, :meth:`bankc.quadrotor.Multirotor.wrench`). The rotor
command is held constant over a call of :meth:`Plant.advance` (zero-order hold). After
every RK4 step the quaternion is renormalised (a projection back onto the unit sphere,
which only removes integration error).
"""

from __future__ import annotations

import math

import numpy as np

from bankc.errors import BankcValueError, ShapeError

__all__ = [
    "PLANT_DT",
    "STATE_SIZE",
    "quat_from_euler",
    "rotation_matrix",
    "euler_from_rotation",
    "euler_from_quat",
    "rigid_body_derivative",
    "rk4_step",
    "Plant",
]

PLANT_DT = 1e-3  # s, RK4 step of the plant (1 kHz)
STATE_SIZE = 17  # a quadrotor's; 13 + n for n rotors

POS, VEL, QUAT, OMEGA, ROTORS = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, None)


def quat_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Unit quaternion of R = Rz(yaw) Ry(pitch) Rx(roll) (eq. 1).

    Parameters
    ----------
    roll, pitch, yaw : float
        rad.

    Returns
    -------
    ndarray, shape (4,)
        [q_w, q_x, q_y, q_z].
    """
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ]
    )


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (body to inertial) of a unit quaternion.

    Parameters
    ----------
    q : ndarray, shape (4,)

    Returns
    -------
    ndarray, shape (3, 3)
    """
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def euler_from_rotation(R: np.ndarray) -> np.ndarray:
    """[roll, pitch, yaw] in rad of R in the yaw-pitch-roll convention of eq. 1.

    roll, yaw in (-pi, pi], pitch in [-pi/2, pi/2].

    Parameters
    ----------
    R : ndarray, shape (3, 3)

    Returns
    -------
    ndarray, shape (3,)
    """
    return np.array(
        [
            math.atan2(R[2, 1], R[2, 2]),
            -math.asin(max(-1.0, min(1.0, R[2, 0]))),
            math.atan2(R[1, 0], R[0, 0]),
        ]
    )


def euler_from_quat(q: np.ndarray) -> np.ndarray:
    """[roll, pitch, yaw] in rad of a unit quaternion (eq. 1 convention)."""
    return euler_from_rotation(rotation_matrix(q))


def rigid_body_derivative(state13: np.ndarray, thrust: float, torque: np.ndarray, vehicle,
                          J_inv: np.ndarray | None = None) -> np.ndarray:
    """Time derivative of [xi, v, q, omega] under a body thrust and torque (eq. 4, 5).

    Parameters
    ----------
    state13 : ndarray, shape (13,)
        [position (m), velocity (m/s), quaternion, omega (rad/s)].
    thrust : float
        T along the body z axis, N.
    torque : ndarray, shape (3,)
        Body torque, N*m.
    vehicle : Vehicle
    J_inv : ndarray, shape (3, 3), optional
        Precomputed J^-1.

    Returns
    -------
    ndarray, shape (13,)
    """
    J = vehicle.inertia
    if J_inv is None:
        J_inv = np.linalg.inv(J)
    qw, qx, qy, qz = state13[6:10]
    p, q, r = state13[10:13]
    f_m = thrust / vehicle.mass
    out = np.empty(13)
    out[0:3] = state13[3:6]
    # third column of R(q) times T/m, minus gravity (eq. 4)
    out[3] = f_m * 2 * (qx * qz + qw * qy)
    out[4] = f_m * 2 * (qy * qz - qw * qx)
    out[5] = f_m * (1 - 2 * (qx * qx + qy * qy)) - vehicle.gravity
    out[6] = 0.5 * (-qx * p - qy * q - qz * r)
    out[7] = 0.5 * (qw * p + qy * r - qz * q)
    out[8] = 0.5 * (qw * q + qz * p - qx * r)
    out[9] = 0.5 * (qw * r + qx * q - qy * p)
    h = J @ state13[10:13]
    gyro = np.array([q * h[2] - r * h[1], r * h[0] - p * h[2], p * h[1] - q * h[0]])
    out[10:13] = J_inv @ (torque - gyro)  # eq. 5
    return out


def rk4_step(f, y: np.ndarray, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of y_dot = f(y)."""
    k1 = f(y)
    k2 = f(y + 0.5 * dt * k1)
    k3 = f(y + 0.5 * dt * k2)
    k4 = f(y + dt * k3)
    return y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class Plant:
    """The simulated quadrotor.

    Parameters
    ----------
    vehicle : Vehicle
    dt : float
        RK4 step in s (default 1 ms).

    Attributes
    ----------
    vehicle : Vehicle
    dt : float
    t : float
        Simulated time in s.
    state : ndarray, shape (13 + n,)
        See the module docstring.
    """

    def __init__(self, vehicle, dt: float = PLANT_DT):
        if not (dt > 0 and np.isfinite(dt)):
            raise BankcValueError(f"Plant: dt must be > 0 s, got {dt!r}")
        self.vehicle = vehicle
        self.dt = float(dt)
        self._J_inv = np.linalg.inv(vehicle.inertia)
        self._rotors = vehicle.rotors
        self._n = self._rotors.n_rotors
        self.t = 0.0
        self.state = np.zeros(13 + self._n)
        self.reset()

    def reset(self, position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
              euler=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), rotor_speeds=None) -> None:
        """Set the state; time restarts at 0.

        Parameters
        ----------
        position : array_like, shape (3,)
            m.
        velocity : array_like, shape (3,)
            m/s.
        euler : array_like, shape (3,)
            [roll, pitch, yaw] in rad.
        omega : array_like, shape (3,)
            rad/s.
        rotor_speeds : array_like, shape (n,), optional
            rad/s; default: every rotor at the hover speed.
        """
        s = np.zeros(13 + self._n)
        s[POS] = _vec(position, 3, "position")
        s[VEL] = _vec(velocity, 3, "velocity")
        s[QUAT] = quat_from_euler(*_vec(euler, 3, "euler"))
        s[OMEGA] = _vec(omega, 3, "omega")
        if rotor_speeds is None:
            s[ROTORS] = math.sqrt(self.vehicle.hover_rotor_speed_sq)
        else:
            s[ROTORS] = _vec(rotor_speeds, self._n, "rotor_speeds")
        self.state = s
        self.t = 0.0

    # ---- outputs ---------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        """xi, shape (3,), m."""
        return self.state[POS].copy()

    @property
    def velocity(self) -> np.ndarray:
        """v, shape (3,), m/s."""
        return self.state[VEL].copy()

    @property
    def quaternion(self) -> np.ndarray:
        """q, shape (4,)."""
        return self.state[QUAT].copy()

    @property
    def rotation(self) -> np.ndarray:
        """R (body to inertial), shape (3, 3)."""
        return rotation_matrix(self.state[QUAT])

    @property
    def euler(self) -> np.ndarray:
        """[roll, pitch, yaw] in rad (eq. 1 convention), shape (3,)."""
        return euler_from_quat(self.state[QUAT])

    @property
    def omega(self) -> np.ndarray:
        """Body rates [p, q, r], shape (3,), rad/s."""
        return self.state[OMEGA].copy()

    @property
    def attitude_state(self) -> np.ndarray:
        """The controllers' state x = [roll, pitch, yaw, p, q, r], shape (6,)."""
        return np.concatenate([self.euler, self.state[OMEGA]])

    @property
    def rotor_speeds(self) -> np.ndarray:
        """|Omega_i|, shape (n,), rad/s."""
        return self.state[ROTORS].copy()

    def wrench(self) -> tuple[float, np.ndarray]:
        """Thrust (N) and body torque (N*m, shape (3,)) the rotors make now (eq. 3)."""
        return self._rotors.wrench(self.state[ROTORS] ** 2)

    # ---- integration -----------------------------------------------------------------
    def advance(self, rotor_speed_sq_cmd: np.ndarray, duration: float) -> None:
        """Integrate over ``duration`` with the rotor command held (zero-order hold).

        Parameters
        ----------
        rotor_speed_sq_cmd : ndarray, shape (n,)
            Commanded Omega_i^2 in rad^2/s^2 (already inside the rotor limits; see
            :meth:`bankc.quadrotor.Rotors.allocate`).
        duration : float
            s; must be a whole number of plant steps.
        """
        n = round(duration / self.dt)
        if n < 1 or abs(n * self.dt - duration) > 1e-9 * max(1.0, duration):
            raise BankcValueError(
                f"Plant.advance: duration {duration!r} s is not a whole number of plant steps "
                f"of {self.dt!r} s"
            )
        cmd = np.sqrt(np.maximum(_vec(rotor_speed_sq_cmd, self._n, "rotor_speed_sq_cmd"), 0.0))
        tau_m = self.vehicle.motor_time_constant
        if tau_m == 0.0:
            self.state[ROTORS] = cmd
        f = self._lagged_derivative(cmd) if tau_m > 0 else self._held_derivative()
        s = self.state
        for _ in range(n):
            s = rk4_step(f, s, self.dt)
            s[QUAT] /= np.linalg.norm(s[QUAT])
        self.state = s
        self.t += n * self.dt

    def _held_derivative(self):
        thrust, torque = self._rotors.wrench(self.state[ROTORS] ** 2)
        vehicle, J_inv, size = self.vehicle, self._J_inv, self.state.size

        def f(s):
            out = np.zeros(size)
            out[:13] = rigid_body_derivative(s[:13], thrust, torque, vehicle, J_inv)
            return out

        return f

    def _lagged_derivative(self, cmd):
        vehicle, J_inv, tau_m = self.vehicle, self._J_inv, self.vehicle.motor_time_constant
        rotors = self._rotors

        def f(s):
            thrust, torque = rotors.wrench(s[ROTORS] ** 2)
            out = np.empty(s.size)
            out[:13] = rigid_body_derivative(s[:13], thrust, torque, vehicle, J_inv)
            out[ROTORS] = (cmd - s[ROTORS]) / tau_m
            return out

        return f


def _vec(value, n: int, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (n,):
        raise ShapeError(f"{name}: expected shape ({n},), got {v.shape}")
    return v
