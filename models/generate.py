"""A seeded generator of quadrotor MJCF files in the conventions of
models/crazyflie and models/research_quad (see their README.md): one free body,
four rotor actuators on sites with gear (0, 0, 1, 0, 0, k), thrust along body z,
k the yaw torque per newton signed by the spin direction (diagonal rotors
alike), the control range the thrust range; plain `motor` actuators for
rotors without lag, `general` ones with dyntype filterexact otherwise.

The inertia is MuJoCo's, from a physically consistent mass distribution (a body
box, four arm capsules, four motor cylinders, each with its mass), so the
centre of mass moves off the geometric centre when the arms are unequal and
sits above or below the rotor plane. Collision geometry (body box and motor
pods) is sized with the vehicle.

    spec = random_spec(7)              # one vehicle drawn over the whole family
    path = write_vehicle(spec, folder)  # folder/<spec.name>.xml
    THIRD_PARTY, THIRD_PARTY_AS_PUBLISHED  # the issue-15 file, corrected and as published

The options `yaw_signs`, `thrust_to_weight` below 1.4 and `actuator` make the
deliberately broken files the refusal tests need.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

GRAVITY = 9.81  # m/s^2, MuJoCo's default
# Family bounds (issue 15, item 5).
MASS_RANGE = (0.02, 3.0)  # kg
ARM_RANGE = (0.03, 0.4)  # m, centre to rotor axis
THRUST_TO_WEIGHT_RANGE = (1.8, 5.0)
MAX_LAG = 0.08  # s
# Parts' shares of the mass: a frame's body (battery, electronics) carries most
# of it, motors about a third (Crazyflie-class and 450-class frames alike).
BODY_SHARE, ARMS_SHARE, MOTORS_SHARE = 0.58, 0.10, 0.32
# Rotors in the conventions' order (models/crazyflie/cf2.xml: M1 front-right,
# then round to M4 front-left), azimuths (rad) in each layout.
AZIMUTHS = {
    "x": np.radians([-45.0, -135.0, 135.0, 45.0]),
    "+": np.radians([0.0, -90.0, 180.0, 90.0]),
}
SPIN = (-1, 1, -1, 1)  # sign of gear[5]: rotors 1 and 3 alike, 2 and 4 alike
ACTUATORS = ("auto", "joint", "position", "velocity", "gain", "bias", "integrator")


@dataclass(frozen=True)
class VehicleSpec:
    """One generated quadrotor; every length in m, mass in kg."""

    mass: float = 1.0
    arm: float = 0.2  # centre to rotor axis, before `arm_scale`
    thrust_to_weight: float = 3.0  # 4 thrust_max / (m g)
    motor_lag: float = 0.0  # s; 0: plain motor actuators, else filterexact
    layout: str = "x"  # "x" or "+"
    arm_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # per rotor
    rotor_height: float = 0.0  # rotor plane above (+) or below (-) the body centre
    yaw_coefficient: float = 0.02  # N m of yaw reaction per N of thrust
    timestep: float = 0.002  # s, the file's <option timestep>
    start_height: float = 1.0  # m, the hover keyframe's altitude
    name: str = "generated"
    yaw_signs: tuple[int, int, int, int] = SPIN  # broken: e.g. (-1, 1, 1, -1), one side alike
    actuator: str = "auto"  # "auto", or a wrong kind from ACTUATORS for the refusal tests

    @property
    def rotor_xy(self) -> np.ndarray:
        """(4, 2) rotor axes' positions relative to the body origin."""
        az = AZIMUTHS[self.layout]
        r = self.arm * np.asarray(self.arm_scale, dtype=float)
        return np.column_stack([r * np.cos(az), r * np.sin(az)])

    @property
    def thrust_max(self) -> float:
        return self.thrust_to_weight * self.mass * GRAVITY / 4.0

    def parts(self) -> dict[str, float]:
        """Dimensions (m) of the parts, scaled with the arm."""
        a = self.arm
        return {
            "body_half": 0.32 * a,  # half the side of the body box
            "body_half_height": 0.10 * a,
            "arm_radius": 0.035 * a,
            "motor_radius": 0.12 * a,
            "motor_half_height": 0.07 * a,
            "prop_radius": 0.55 * a * min(self.arm_scale),
        }

    def centre_of_mass(self) -> np.ndarray:
        """(3,) the CoM relative to the body origin, from the parts' masses."""
        xy = self.rotor_xy
        z = self.rotor_height
        m = self.mass
        arm_mid = np.column_stack([xy / 2.0, np.full(4, z / 2.0)])
        motor = np.column_stack([xy, np.full(4, z - self.parts()["motor_half_height"])])
        com = (ARMS_SHARE / 4 * arm_mid.sum(0) + MOTORS_SHARE / 4 * motor.sum(0)) * m
        return com / m

    def hover_thrusts(self) -> np.ndarray:
        """(4,) N: the rotor thrusts that hold m g with no torque about the CoM
        (least squares where the layout is singular)."""
        rel = self.rotor_xy - self.centre_of_mass()[:2]
        k = self.yaw_coefficient * np.asarray(self.yaw_signs, dtype=float)
        a = np.stack([np.ones(4), rel[:, 1], -rel[:, 0], k])
        return np.linalg.lstsq(a, [self.mass * GRAVITY, 0, 0, 0], rcond=None)[0]


def _f(v: float) -> str:
    return f"{v:.9g}"


def vehicle_xml(spec: VehicleSpec) -> str:
    """The MJCF text of `spec`."""
    if spec.layout not in AZIMUTHS:
        raise ValueError(f"layout: {spec.layout!r} is not one of {', '.join(AZIMUTHS)}")
    if spec.actuator not in ACTUATORS:
        raise ValueError(f"actuator: {spec.actuator!r} is not one of {', '.join(ACTUATORS)}")
    p = spec.parts()
    m = spec.mass
    xy, z = spec.rotor_xy, spec.rotor_height
    tmax = spec.thrust_max
    lagged = spec.motor_lag > 0
    geoms = [
        f'<geom name="body_collision" class="collision" type="box" size="{_f(p["body_half"])} '
        f'{_f(p["body_half"])} {_f(p["body_half_height"])}" mass="{_f(BODY_SHARE * m)}"/>'
    ]
    sites = []
    for i, (x, y) in enumerate(xy, start=1):
        geoms.append(
            f'<geom name="arm{i}" class="visual" type="capsule" fromto="0 0 0 {_f(x)} {_f(y)} '
            f'{_f(z)}" size="{_f(p["arm_radius"])}" mass="{_f(ARMS_SHARE * m / 4)}"/>'
        )
        geoms.append(
            f'<geom name="motor{i}" class="collision" type="cylinder" pos="{_f(x)} {_f(y)} '
            f'{_f(z - p["motor_half_height"])}" size="{_f(p["motor_radius"])} '
            f'{_f(p["motor_half_height"])}" mass="{_f(MOTORS_SHARE * m / 4)}"/>'
        )
        geoms.append(
            f'<geom name="prop{i}" class="visual" type="cylinder" pos="{_f(x)} {_f(y)} {_f(z)}" '
            f'size="{_f(p["prop_radius"])} {_f(0.01 * spec.arm)}" mass="0" rgba="0.3 0.3 0.3 0.3"/>'
        )
        sites.append(f'<site name="thrust{i}" pos="{_f(x)} {_f(y)} {_f(z)}"/>')
    actuators = []
    for i, sign in enumerate(spec.yaw_signs, start=1):
        k = _f(sign * spec.yaw_coefficient)
        rng = f'ctrlrange="0 {_f(tmax)}"'
        target = f'site="thrust{i}"'
        gear = f'gear="0 0 1 0 0 {k}"'
        kind = spec.actuator
        if kind == "joint":
            target = 'joint="root"'
        if kind == "position":
            actuators.append(f'<position name="rotor{i}" {target} {gear} kp="1" {rng}/>')
        elif kind == "velocity":
            actuators.append(f'<velocity name="rotor{i}" {target} {gear} kv="1" {rng}/>')
        elif kind == "gain":
            actuators.append(f'<general name="rotor{i}" {target} {gear} gainprm="2" {rng}/>')
        elif kind == "bias":
            actuators.append(
                f'<general name="rotor{i}" {target} {gear} biastype="affine" '
                f'biasprm="0.1 0 0" {rng}/>'
            )
        elif kind == "integrator":
            actuators.append(
                f'<general name="rotor{i}" {target} {gear} dyntype="integrator" {rng}/>'
            )
        elif lagged:
            actuators.append(
                f'<general name="rotor{i}" {target} {gear} dyntype="filterexact" '
                f'dynprm="{_f(spec.motor_lag)}" gaintype="fixed" gainprm="1" biastype="none" '
                f"{rng}/>"
            )
        else:
            actuators.append(f'<motor name="rotor{i}" {target} {gear} {rng}/>')
    hover = " ".join(_f(t) for t in np.clip(spec.hover_thrusts(), 0.0, tmax))
    has_act = lagged and spec.actuator in ("auto", "joint")
    has_act = has_act or spec.actuator == "integrator"
    act = f' act="{hover}"' if has_act else ""
    indent = "\n      "
    return f"""<!--
  Generated by models/generate.py (issue 15's vehicle family): {spec!r}
  Conventions as models/crazyflie/README.md. Inertia: MuJoCo's, from the parts'
  masses and shapes (body {BODY_SHARE:.0%}, arms {ARMS_SHARE:.0%}, motors {MOTORS_SHARE:.0%}).
  Thrust limit per rotor: T/W x m g / 4 = {spec.thrust_to_weight:g} x {m:g} x {GRAVITY} / 4 N.
-->
<mujoco model="{spec.name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(spec.timestep)}" integrator="implicitfast"/>

  <default>
    <default class="vehicle">
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" rgba="0.2 0.2 0.2 1"/>
      </default>
      <default class="collision">
        <geom group="3" condim="3" friction="0.6 0.005 0.0001"/>
      </default>
      <site group="5" type="sphere" size="{_f(0.05 * spec.arm)}"/>
    </default>
  </default>

  <worldbody>
    <body name="{spec.name}" pos="0 0 {_f(spec.start_height)}" childclass="vehicle">
      <freejoint name="root"/>
      {indent.join(geoms)}
      {indent.join(sites)}
      <site name="imu" pos="0 0 0"/>
    </body>
  </worldbody>

  <actuator>
    {(chr(10) + "    ").join(actuators)}
  </actuator>

  <sensor>
    <gyro name="body_gyro" site="imu"/>
    <accelerometer name="body_linacc" site="imu"/>
    <framequat name="body_quat" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <!-- Hover at {_f(spec.start_height)} m: each rotor's share of m g with no torque. -->
    <key name="hover" qpos="0 0 {_f(spec.start_height)} 1 0 0 0"{act} ctrl="{hover}"/>
  </keyframe>
</mujoco>
"""


def write_vehicle(spec: VehicleSpec, folder: str | Path) -> Path:
    """Write `spec`'s MJCF as folder/<name>.xml; returns the path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{spec.name}.xml"
    path.write_text(vehicle_xml(spec))
    return path


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


# Arm against mass: a power law through the family's corners (20 g: 3 cm,
# 3 kg: 40 cm; the Crazyflie, 27 g / 4.6 cm, and a 1 kg / 23 cm 450-class frame
# lie inside its band), times a band of +-35% (log-uniform).
ARM_EXPONENT = math.log(ARM_RANGE[1] / ARM_RANGE[0]) / math.log(MASS_RANGE[1] / MASS_RANGE[0])
ARM_BAND = 1.35


def random_spec(seed: int, **fixed) -> VehicleSpec:
    """One vehicle drawn over the whole family from `seed` (log-uniform mass,
    arm correlated with it, T/W, lag (0 for a quarter), layout, asymmetric
    arms for half, rotors above or below the CoM, yaw coefficient);
    keywords in `fixed` override the draw."""
    rng = np.random.default_rng([15, seed])
    mass = _log_uniform(rng, *MASS_RANGE)
    nominal = ARM_RANGE[0] * (mass / MASS_RANGE[0]) ** ARM_EXPONENT
    arm = float(np.clip(nominal * _log_uniform(rng, 1 / ARM_BAND, ARM_BAND), *ARM_RANGE))
    tw = float(rng.uniform(*THRUST_TO_WEIGHT_RANGE))
    lag = 0.0 if rng.uniform() < 0.25 else float(rng.uniform(0.01, MAX_LAG))
    layout = "x" if rng.uniform() < 0.5 else "+"
    scale = (1.0,) * 4
    if rng.uniform() < 0.5:
        scale = tuple(float(s) for s in rng.uniform(0.8, 1.2, 4))
    height = float(rng.uniform(-0.3, 0.3)) * arm
    # Yaw torque per thrust grows with the propeller, i.e. with the arm
    # (Crazyflie 0.006 N m/N at 4.6 cm: 0.13 arm; the 1 kg frame 0.02 at 23 cm: 0.09 arm).
    yaw = float(rng.uniform(0.06, 0.15)) * arm
    spec = VehicleSpec(
        mass=mass,
        arm=arm,
        thrust_to_weight=tw,
        motor_lag=lag,
        layout=layout,
        arm_scale=scale,
        rotor_height=height,
        yaw_coefficient=yaw,
        name=f"family{seed}",
    )
    return replace(spec, **fixed)


# The third-party file of issue 15: 1.3 kg, rotors 0.46 m apart on the
# motor-to-motor diagonal (arm 0.23 m), T/W 4, plain motors, timestep 0.01 s;
# as published its yaw gears had one sign per side (rotors 1 and 4, the front,
# alike) instead of per diagonal.
THIRD_PARTY = VehicleSpec(
    mass=1.3,
    arm=0.23,
    thrust_to_weight=4.0,
    motor_lag=0.0,
    yaw_coefficient=0.0201,
    timestep=0.01,
    name="third_party",
)
THIRD_PARTY_AS_PUBLISHED = replace(THIRD_PARTY, yaw_signs=(-1, 1, 1, -1), name="third_party_bug")
