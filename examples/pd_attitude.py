"""A user's controller: cascaded PD/PI position control on a PD attitude
controller, through swarm-mj's public controller interface
(controllers/interface.py), flown through `formation-square`:

    python examples/pd_attitude.py
    swarm-mj run formation-square --model physical --controller examples.pd_attitude:PDAttitude

1. Position PI-D: the desired acceleration from the position and velocity
   errors and the reference's acceleration fed forward.
2. Collective thrust and desired attitude from it, as in Lee, Leok and
   McClamroch, "Geometric tracking control of a quadrotor UAV on SE(3)"
   (CDC 2010), eqs. (15)-(16), z up: body z along the desired force, the
   thrust its projection on the present body z.
3. Attitude PD on the rotation error e_R = vee(Rd^T R - R^T Rd) / 2 and the
   rate error e_W = W - R^T Rd W_d (ibid., eqs. 10-11), plus the gyroscopic
   term W x J W: body torques. The desired rate W_d is the desired attitude's
   change over the last step (the references carry no jerk to derive it
   from); without it the attitude would trail its target by kW / kR (0.2 s on
   the Crazyflie), too slow for the position loop above it. The desired
   angular acceleration is left out (a second difference).
4. Its own allocation: rotor thrusts from VehicleParams.allocation's inverse,
   clipped to the range, yaw given what headroom is left; and, since
   the rotors follow their commands with the motor lag, the command leads the
   present thrust (read from the state) so that the thrust follows a lag
   LAG_SPEEDUP times shorter.

Every gain comes from the vehicle it is given (mass, inertia, rotor geometry,
thrust range, motor lag) and the physics step; nothing is tuned for one vehicle.
"""

from __future__ import annotations

import numpy as np

from controllers.interface import References, SwarmController, VehicleState

# The command leads the present thrust so that the thrust reaches its target
# with a lag this many times shorter than the motor's (the built-in PID's
# choice: controllers/pid.py LAG_SPEEDUP). More asks for commands at the range's ends.
LAG_SPEEDUP = 2.0
# A vehicle with no motor lag still waits a step for its commands (they apply
# from the next physics step) and is sampled: the attitude loop is designed
# as if the lag were this many physics steps (its bandwidth about 1/(12 dt)).
STEPS_AS_LAG = 5.0
# Attitude poles: -w and a pair at w with this damping (the pattern's sum is
# fixed by the lag: 1/tau = w (1 + 2 zeta)); 0.7: about 5% overshoot.
ATTITUDE_DAMPING = 0.7
# The largest attitude error the PD is sized for (rad): its torque there may
# not exceed the rotors' angular authority (then the gains are lowered).
TILT_ERROR = 0.5
# Cascade separation: the position loop's bandwidth is this fraction of the
# attitude loop's, so that the attitude is fast enough to be seen as instant
# (the usual factor 3-5 of cascaded multirotor control, e.g. Mahony, Kumar,
# Corke, IEEE RAM 2012, sec. "Hierarchical control").
POSITION_SEPARATION = 4.0
# The position loop's pair of poles critically damped: no overshoot of its
# own (formation-square, Crazyflie: 4.2% of samples beyond 0.15 m; at 0.9, 5.3%).
POSITION_DAMPING = 1.0
INTEGRAL_SLOWDOWN = 10.0  # the integral's pole at w_p / 10, as the built-ins (pid.py)
INTEGRAL_ACCELERATION = 0.1  # the integral's share of the acceleration, at most (in g)
# It integrates only a steady offset, not a transient (which would wind it up
# and overshoot): position error within INTEGRAL_ERROR (m) and velocity error
# within INTEGRAL_SPEED (m/s), the built-in LQR's rule (controllers/lqr.py).
INTEGRAL_ERROR, INTEGRAL_SPEED = 0.3, 0.1
# The reference's acceleration fed forward, at most (in g): the built-ins'
# bound (controllers/lqr.py ERROR_LIMITS, pid.py "feedforward"); the rest of
# the authority is left to the feedback.
FEEDFORWARD = 0.5
MAX_TILT = np.radians(45.0)  # the desired tilt, at most (the vertical then still holds)
HOVER_MARGIN = 1.2  # tilted to MAX_TILT, the rotors still give 1.2 m g upwards if they can


class PDAttitude(SwarmController):
    """Cascaded position PI-D -> attitude PD -> allocation, for N vehicles."""

    def __init__(self, vehicle, n: int, dt: float):
        super().__init__(vehicle, n, dt)
        p = vehicle
        self.mass, self.g = p.mass, p.gravity
        self.inertia = np.asarray(p.inertia, dtype=float)
        # The allocation's inverse: rotor thrusts per (thrust, tx, ty, tz),
        # column by column (pinv: any rotor count that spans the wrench).
        self.inverse = np.linalg.pinv(p.allocation)
        self.lo, self.hi = p.thrust_min, p.thrust_max

        # Lag compensation: the thrust moves a fraction `blend` of the way to the
        # command each step (exact for the first-order lag, as MuJoCo's
        # filterexact); commanding present + (fast / blend) (target - present)
        # makes it cover `fast`, the blend of a lag LAG_SPEEDUP times shorter.
        tau = float(np.max(p.motor_tau))
        self.blend = -np.expm1(-dt / tau) if tau > 0 else 1.0
        effective = max(tau / LAG_SPEEDUP, STEPS_AS_LAG * dt)
        fast = -np.expm1(-dt / effective)
        self.lead = fast / self.blend if tau > 0 else 1.0

        # Attitude PD on J theta'' = torque through the (sped-up) lag:
        # tau' s^3 + s^2 + kW s + kR = 0 per unit inertia. Poles -w and
        # w (-zeta +- j sqrt(1 - zeta^2)): w = 1 / (tau' (1 + 2 zeta)),
        # kR = tau' w^3, kW = tau' w^2 (1 + 2 zeta).
        z = ATTITUDE_DAMPING
        w = 1.0 / (effective * (1.0 + 2.0 * z))
        # Per axis, no more torque at TILT_ERROR than the rotors can give from
        # hover (kR e <= alpha): lower gains stay stable (Routh: w < (1 + 2 zeta) / tau').
        alpha = self._angular_authority(p)
        w_axis = np.minimum(w, np.cbrt(alpha / (effective * TILT_ERROR)))
        self.k_rot = effective * w_axis**3
        self.k_rate = effective * w_axis**2 * (1.0 + 2.0 * z)

        # Position PI-D on p'' = a: poles a pair (w_p, zeta_p) and -w_p / 10:
        # (s^2 + 2 zeta w s + w^2)(s + w / 10) = s^3 + kd s^2 + kp s + ki.
        wp = float(w_axis[:2].min()) / POSITION_SEPARATION
        zp, wi = POSITION_DAMPING, wp / INTEGRAL_SLOWDOWN
        self.kd = 2.0 * zp * wp + wi
        self.kp = wp**2 + 2.0 * zp * wp * wi
        self.ki = wp**2 * wi
        self.integral = np.zeros((n, 3))  # m s
        self.last_desired = None  # (N, 3, 3): the last step's desired attitude
        self.integral_limit = INTEGRAL_ACCELERATION * self.g / self.ki
        # The desired rate fed forward, at most: a tilt of TILT_ERROR swept at
        # the position loop's pace (rad/s). The desired attitude also jumps with
        # the reference's jerk at each planner period's new segment (10 Hz),
        # far beyond the attitude loop: fed forward whole, those jumps saturated
        # the rotors and sent vehicles into the ground in formation-square
        # (unbounded: 33% of samples beyond 0.15 m on the Crazyflie, ground
        # contact; none fed forward: 18%; bounded at 1-3 rad/s: 5-7%, with
        # POSITION_DAMPING 0.9).
        self.rate_limit = wp * TILT_ERROR

        # Acceleration bounds from the thrust range: up to what all rotors give,
        # down to free fall; tilt up to MAX_TILT while the vertical holds.
        lift = float(np.sum(p.thrust_max)) / self.mass
        self.a_up = lift - self.g
        self.max_tilt = min(MAX_TILT, np.arccos(min(1.0, HOVER_MARGIN * self.g / lift)))

    @staticmethod
    def _angular_authority(p) -> np.ndarray:
        """(3,) rad/s^2 about each body axis from hover: each rotor moved by its
        smaller margin, times its lever (y, x, yaw torque), over the inertia."""
        hover = p.hover_rotor_thrusts
        margin = np.minimum(hover - p.thrust_min, p.thrust_max - hover)
        lever = np.abs(np.column_stack([p.rotor_pos[:, 1], p.rotor_pos[:, 0], p.rotor_torque]))
        return (margin @ lever) / np.diag(p.inertia)

    def compute(self, state: VehicleState, references: References) -> np.ndarray:
        g, e3 = self.g, np.array([0.0, 0.0, 1.0])
        ep = references.positions - state.positions
        ev = references.velocities - state.velocities
        steady = (np.linalg.norm(ep, axis=1, keepdims=True) < INTEGRAL_ERROR) & (
            np.abs(ev) < INTEGRAL_SPEED
        )
        self.integral = np.clip(
            self.integral + steady * ep * self.dt, -self.integral_limit, self.integral_limit
        )

        # 1. Desired acceleration, bounded by the thrust range and the tilt.
        ff = references.accelerations
        ff = ff * np.minimum(
            1.0, FEEDFORWARD * g / np.maximum(np.linalg.norm(ff, axis=1, keepdims=True), 1e-12)
        )
        acc = ff + self.kp * ep + self.kd * ev + self.ki * self.integral
        acc[:, 2] = np.clip(acc[:, 2], -0.9 * g, self.a_up)
        horizontal = np.linalg.norm(acc[:, :2], axis=1, keepdims=True)
        reach = (acc[:, 2:] + g) * np.tan(self.max_tilt)
        acc[:, :2] *= np.minimum(1.0, reach / np.maximum(horizontal, 1e-12))

        # 2. Collective thrust and desired attitude (Lee et al. eqs. 15-16, z up).
        force = self.mass * (acc + g * e3)  # (N, 3) N, world
        rot = state.rotations
        thrust = np.einsum("ni,ni->n", force, rot[:, :, 2])  # onto the present body z
        b3 = force / np.linalg.norm(force, axis=1, keepdims=True)
        heading = np.column_stack(
            [np.cos(references.yaw), np.sin(references.yaw), np.zeros(len(b3))]
        )
        b2 = np.cross(b3, heading)
        b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
        desired = np.stack([np.cross(b2, b3), b2, b3], axis=2)  # (N, 3, 3) body -> world

        # 3. Attitude PD (Lee et al. eqs. 10-11's errors), gyroscopic term added.
        s = np.einsum("nji,njk->nik", desired, rot)  # Rd^T R
        e_rot = _vee(0.5 * (s - np.transpose(s, (0, 2, 1))))
        rate = state.body_rates
        desired_rate = np.zeros_like(rate)  # in the desired frame
        if self.last_desired is not None:  # vee(Rd^T dRd/dt), the step's difference
            change = np.einsum("nji,njk->nik", desired, desired - self.last_desired)
            desired_rate = _vee(0.5 * (change - np.transpose(change, (0, 2, 1)))) / self.dt
            norm = np.linalg.norm(desired_rate, axis=1, keepdims=True)
            desired_rate *= np.minimum(1.0, self.rate_limit / np.maximum(norm, 1e-12))
        self.last_desired = desired
        e_rate = rate - np.einsum("nji,nj->ni", s, desired_rate)  # W - R^T Rd W_d
        momentum = rate @ self.inertia.T
        torque = (-self.k_rot * e_rot - self.k_rate * e_rate) @ self.inertia.T
        torque += np.cross(rate, momentum)

        # 4. Allocation (thrust and roll/pitch clipped to the range; as much yaw
        # as the headroom then leaves: the weakest, least urgent axis, as the
        # built-in mixer, controllers/mixer.py), then the lead on the lag.
        wrench = np.column_stack([thrust, torque[:, :2]])
        base = np.clip(wrench @ self.inverse[:, :3].T, self.lo, self.hi)
        yaw = np.outer(torque[:, 2], self.inverse[:, 3])
        safe = np.where(yaw == 0.0, 1.0, yaw)
        room = np.where(
            yaw > 0, (self.hi - base) / safe, np.where(yaw < 0, (self.lo - base) / safe, np.inf)
        )
        share = np.clip(room.min(axis=1, keepdims=True), 0.0, 1.0)
        target = np.clip(base + share * yaw, self.lo, self.hi)
        present = state.rotor_thrusts
        return np.clip(present + self.lead * (target - present), self.lo, self.hi)


def _vee(skew: np.ndarray) -> np.ndarray:
    """(N, 3) the vectors of skew-symmetric matrices (N, 3, 3)."""
    return np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1)


def main() -> None:
    import swarm_mj

    result = swarm_mj.simulate("formation-square", "physical", controller=PDAttitude)
    m = result.metrics
    c = m["collisions"]
    print(f"formation-square, physical, controller {m['controller']}")
    for key in (
        "status",
        "formation_error_final",
        "tracking_rmse",
        "far_from_reference_share",
        "min_interagent_distance",
        "goal_reached",
    ):
        print(f"  {key:<26} {m[key]}")
    print(f"  {'collisions':<26} agent-agent {c['agent_agent']}, ground {c['ground']}")
    print(f"  {'wall_time_s':<26} {m['wall_time_s']:.2f}")


if __name__ == "__main__":
    main()
