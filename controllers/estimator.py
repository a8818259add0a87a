"""On-board state estimation from noisy position (and velocity) measurements.

A vehicle whose position sensor is noisy (`faults.position_noise`) does not
feed the raw measurement to its controller: as the Crazyflie's estimator does
with its accelerometer and a positioning system, it predicts its position and
velocity from the measured acceleration and corrects them with each
measurement. Here that is a steady-state Kalman filter, the same on every axis
and vehicle (vectorised over (N, 3)), with the semi-implicit Euler model of
MuJoCo's integrator:

    v(k+1) = v(k) + dt a(k),   p(k+1) = p(k) + dt v(k+1)

a(k) the accelerometer's reading (true acceleration plus white noise of
ACCEL_NOISE). Velocity is measured too only where `velocity_std` > 0;
otherwise it is estimated.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

# m/s^2, standard deviation of the accelerometer's reading per sample: the
# vibration level of a small quadrotor's IMU in flight (its MEMS sensor noise,
# about 0.03 m/s^2 at 500 Hz for the Crazyflie's BMI088, is far below it).
ACCEL_NOISE = 0.5


def kalman_gain(dt: float, position_std: float, velocity_std: float) -> np.ndarray:
    """Steady-state gain (2, M) of one axis [p, v]; M = 1 (position measured)
    or 2 (position and velocity)."""
    a = np.array([[1.0, dt], [0.0, 1.0]])
    g = np.array([[dt * dt], [dt]])  # how an acceleration error enters [p, v]
    q = ACCEL_NOISE**2 * (g @ g.T)
    if velocity_std > 0:
        h, r = np.eye(2), np.diag([position_std**2, velocity_std**2])
    else:
        h, r = np.array([[1.0, 0.0]]), np.array([[position_std**2]])
    p = solve_discrete_are(a.T, h.T, q, r)  # a priori covariance
    return p @ h.T @ np.linalg.inv(h @ p @ h.T + r)


class KalmanFilter:
    """Position and velocity estimates (N, 3) of N vehicles."""

    def __init__(
        self,
        position: np.ndarray,
        velocity: np.ndarray,
        dt: float,
        *,
        position_std: float,
        velocity_std: float,
    ):
        self.dt = dt
        self.position = np.array(position, float)
        self.velocity = np.array(velocity, float)
        self.measures_velocity = velocity_std > 0
        self.gain = kalman_gain(dt, max(position_std, 1e-6), velocity_std)

    def update(
        self,
        acceleration: np.ndarray,
        position: np.ndarray,
        velocity: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Predict one step with the measured `acceleration`, then correct with the
        measured `position` (and `velocity`); returns the estimates."""
        self.velocity += self.dt * acceleration
        self.position += self.dt * self.velocity
        dp = position - self.position
        if self.measures_velocity:
            dv = velocity - self.velocity
            self.position += self.gain[0, 0] * dp + self.gain[0, 1] * dv
            self.velocity += self.gain[1, 0] * dp + self.gain[1, 1] * dv
        else:
            self.position += self.gain[0, 0] * dp
            self.velocity += self.gain[1, 0] * dp
        return self.position.copy(), self.velocity.copy()
