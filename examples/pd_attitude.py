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
4. Since the rotors follow their commands with the motor lag, the wrench
   asked for leads the present rotors' wrench (read from the state) so that
   it is reached with a lag `speedup` times shorter; then its own allocation:
   rotor thrusts from VehicleParams.allocation's inverse, roll and pitch scaled
   down together until a collective fits the range, the collective as close
   as it fits, yaw given what headroom is left.

What made it track worse than the built-ins (formation-square, seeds 0-2:
4.2-7.5% of samples beyond 0.15 m on the Crazyflie, 2.8-5.0% on the 1 kg
quad): the lead was applied rotor by rotor after clipping each rotor on its
own, so a saturated rotor bent the torque's direction and lost the lead's
speed-up unevenly; the speed-up was a fixed 2 where the Crazyflie's slow
motors (72 ms) and ample authority allow twice that; and the authority
bound ignored the lead, which asks for `speedup` times a torque step at
first (at a speed-up of 3 the 1 kg quad then hit the ground). Now: 0.0-0.4%
and 1.8-2.0% (docs/extending.md).

Every gain comes from the vehicle it is given (mass, inertia, rotor geometry,
thrust range, motor lag) and the physics step; nothing is tuned for one vehicle.
"""

from __future__ import annotations

import numpy as np

from controllers.interface import References, SwarmController, VehicleState

# The wrench asked for leads the present one so that it is reached with a lag
# `speedup` times shorter than the motor's. The speed-up is the one at which
# the attitude loop's bandwidth (below) meets the rotors' angular authority,
# within these bounds: 2, the built-in PID's choice (controllers/pid.py
# LAG_SPEEDUP), and 4, the most tried here (the Crazyflie on formation-square
# seeds 0-2, position separation 6: at 4 no sample beyond 0.15 m, at 3
# 0.3-1.6%). Crazyflie: 4; the 1 kg quad, with a quarter of its authority: 2.05.
LAG_SPEEDUP = (2.0, 4.0)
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
# Corke, IEEE RAM 2012, sec. "Hierarchical control"). Seeds 0-2 of
# formation-square, worst of both vehicles: 4: 2.4%, 5: 2.0%, 6: 2.4%, 7: 2.3%.
POSITION_SEPARATION = 5.0
# The position loop's pair of poles critically damped: no overshoot of its
# own (at 0.8, 4.0% of samples beyond 0.15 m against 2.9%, 1 kg quad, separation 6).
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
        self.allocation = np.asarray(p.allocation, dtype=float)
        self.inverse = np.linalg.pinv(self.allocation)
        self.lo, self.hi = p.thrust_min, p.thrust_max

        # Lag compensation: the thrust moves a fraction `blend` of the way to the
        # command each step (exact for the first-order lag, as MuJoCo's
        # filterexact); commanding present + (fast / blend) (target - present)
        # makes it cover `fast`, the blend of a lag `speedup` times shorter.
        # The speed-up where the attitude bandwidth w = speedup / (tau (1 + 2 zeta))
        # meets the authority's bound cbrt(alpha / (tau TILT_ERROR)) (below, with
        # lead ~ speedup), within LAG_SPEEDUP.
        tau = float(np.max(p.motor_tau))
        alpha = self._angular_authority(p)
        z = ATTITUDE_DAMPING
        self.speedup = 1.0
        if tau > 0:
            matched = tau * (1.0 + 2.0 * z) * np.cbrt(alpha[:2].min() / (tau * TILT_ERROR))
            self.speedup = float(np.clip(matched, *LAG_SPEEDUP))
        self.blend = -np.expm1(-dt / tau) if tau > 0 else 1.0
        effective = max(tau / self.speedup, STEPS_AS_LAG * dt) if tau > 0 else STEPS_AS_LAG * dt
        fast = -np.expm1(-dt / effective)
        self.lead = fast / self.blend if tau > 0 else 1.0

        # Attitude PD on J theta'' = torque through the (sped-up) lag:
        # tau' s^3 + s^2 + kW s + kR = 0 per unit inertia. Poles -w and
        # w (-zeta +- j sqrt(1 - zeta^2)): w = 1 / (tau' (1 + 2 zeta)),
        # kR = tau' w^3, kW = tau' w^2 (1 + 2 zeta).
        w = 1.0 / (effective * (1.0 + 2.0 * z))
        # Per axis, no more torque at TILT_ERROR than the rotors can give from
        # hover, counting the lead, which first asks for `lead` times a step
        # of torque (lead kR e <= alpha); lower gains stay stable (Routh:
        # w < (1 + 2 zeta) / tau'). Without the lead counted, the 1 kg quad at
        # a speed-up of 3 rang at full tilt and hit the ground.
        w_axis = np.minimum(w, np.cbrt(alpha / (self.lead * effective * TILT_ERROR)))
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
        # the position loop's pace (rad/s). The desired attitude jumps with
        # the reference's jerk at each planner period's new segment (10 Hz),
        # far beyond the attitude loop: fed forward whole, those jumps saturated
        # the rotors and sent vehicles into the ground in formation-square (in
        # this file's first version: unbounded, 33% of samples beyond 0.15 m on
        # the Crazyflie and ground contact; none fed forward: 18%; bounded at
        # 1-3 rad/s: 5-7%). Being the desired attitude's step difference, W_d
        # also carries the feedback's derivative; the reference's jerk alone,
        # as the built-in se3 feeds it forward, tracked worse here (seeds 0-2,
        # both vehicles, speed-up 3, separation 6: 0.8-4.6% against 0.3-2.9%).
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

        # 4. The lead on the lag, in the wrench (the rotors' present wrench
        # from their thrusts), then the allocation.
        want = np.column_stack([thrust, torque])
        now = state.rotor_thrusts @ self.allocation.T
        return self.allocate(now + self.lead * (want - now))

    def allocate(self, wrench: np.ndarray) -> np.ndarray:
        """Rotor thrusts (N, R) in range for wrenches (N, 4) (T, tx, ty, tz).
        Roll and pitch first, scaled down together (keeping the torque's
        direction) to the largest share for which some collective fits every
        rotor; then the collective as close to the request as fits; then as
        much yaw as the headroom leaves (the weakest, least urgent axis, as
        the built-in mixer, controllers/mixer.py)."""
        u = self.inverse[:, 0]  # (R,) rotor thrust per newton of collective (> 0)
        d = wrench[:, 1:3] @ self.inverse[:, 1:3].T  # (N, R) roll/pitch part
        lo, hi = self.lo, self.hi
        # A collective c fits with roll/pitch share s iff for every pair of
        # rotors r, q: (lo_r - s d_r) / u_r <= (hi_q - s d_q) / u_q, i.e.
        # s (d_q / u_q - d_r / u_r) <= hi_q / u_q - lo_r / u_r.
        slope = (d / u)[:, None, :] - (d / u)[:, :, None]  # [n, r, q]
        room = (hi / u)[None, None, :] - (lo / u)[None, :, None]
        bound = np.where(slope > 0, room / np.where(slope > 0, slope, 1.0), np.inf)
        share = np.clip(bound.reshape(len(d), -1).min(axis=1), 0.0, 1.0)[:, None]
        d = share * d
        c_lo, c_hi = ((lo - d) / u).max(axis=1), ((hi - d) / u).min(axis=1)
        base = np.clip(wrench[:, 0], c_lo, np.maximum(c_lo, c_hi))[:, None] * u + d
        yaw = np.outer(wrench[:, 3], self.inverse[:, 3])
        safe = np.where(yaw == 0.0, 1.0, yaw)
        up, down = (hi - base) / safe, (lo - base) / safe
        headroom = np.where(yaw > 0, up, np.where(yaw < 0, down, np.inf))
        yaw_share = np.clip(headroom.min(axis=1, keepdims=True), 0.0, 1.0)
        return np.clip(base + yaw_share * yaw, lo, hi)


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
