"""The public controller interface: what a controller of N vehicles is given and
what it returns, at the control rate (every physics step).

    class MyController(SwarmController):
        def __init__(self, vehicle, n, dt):
            super().__init__(vehicle, n, dt)
            ...  # gains from vehicle.mass, vehicle.inertia, vehicle.motor_tau, dt

        def compute(self, state, references):
            return thrusts  # (N, R) rotor thrust commands, N

Frames and units: world frame z up (MuJoCo's), SI units. Quaternions are
MuJoCo's (w, x, y, z), body to world; a rotation matrix R maps body-frame
vectors to the world frame (its third column is the body z axis, along which
every rotor pushes). Body rates are in the body frame (MuJoCo's free-joint
qvel[3:6]).

The built-in laws are available through the same interface
(`swarm_mj.sim.physical.make_controller`), and are flown compiled; a user's
controller runs from Python once per physics step, and the compiled loop
around it still does the reference, the scoring, the failure checks and the
rotors (the commanded thrusts clamped to their range, the motor lag, the
wrench). Controllers import nothing of swarm_mj: this module is the contract.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.vehicle import VehicleParams


@dataclass(frozen=True)
class VehicleState:
    """The state of all N vehicles at one control step (arrays are the
    controller's own copies).

    positions: (N, 3) m, world frame (measured, with noisy sensing).
    velocities: (N, 3) m/s, world frame (measured, with noisy sensing).
    quaternions: (N, 4) w, x, y, z, body to world (unit).
    rotations: (N, 3, 3) body to world, the same attitudes as matrices.
    body_rates: (N, 3) rad/s, angular velocity in the body frame.
    rotor_thrusts: (N, R) N, the rotors' present thrusts (behind the commands
      by the motor lag `VehicleParams.motor_tau`; equal to the last command
      clamped to the range when there is no lag).
    time: s since the start of the run.
    active: (N,) bool, False for a vehicle lost to a fault (its motors are
      stopped whatever it is commanded).
    """

    positions: np.ndarray
    velocities: np.ndarray
    quaternions: np.ndarray
    rotations: np.ndarray
    body_rates: np.ndarray
    rotor_thrusts: np.ndarray
    time: float
    active: np.ndarray


@dataclass(frozen=True)
class References:
    """What each vehicle should do now: the reference generator's path point
    (controllers/reference.py), bounded in speed and acceleration and
    consistent step to step (p[k+1] = p[k] + dt v[k+1], v[k+1] = v[k] + dt a[k+1]).

    positions: (N, 3) m, world frame.
    velocities: (N, 3) m/s, world frame.
    accelerations: (N, 3) m/s^2, world frame (gravity not included).
    yaw: (N,) rad, the heading to hold (0 today: the planner gives none).
    """

    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    yaw: np.ndarray


class SwarmController:
    """A controller of N identical vehicles at the physics rate.

    Built once per run as `ClassName(vehicle, n, dt)`: `vehicle` the
    parameters read from the vehicle's MJCF (mass, inertia, rotor geometry
    and allocation, thrust range, motor lag; `vehicle.timestep` is the run's
    step), `n` the number of vehicles, `dt` s the physics step, which is the
    control period: `compute` is called once per step, in order, from the
    start of the run. The controller's internal state (integrators, filters)
    is its own.
    """

    def __init__(self, vehicle: VehicleParams, n: int, dt: float):
        self.vehicle, self.n, self.dt = vehicle, int(n), float(dt)

    def compute(self, state: VehicleState, references: References) -> np.ndarray:
        """The rotor thrust commands (N, R) in N, each within the vehicle's
        [thrust_min, thrust_max] (a command outside it is refused, not clipped:
        say in your controller how it saturates)."""
        raise NotImplementedError
