"""A user's controller (controllers/interface.py) in the physical run: found
(`package.module:ClassName`, a class or an instance), built, and called once
per physics step, its rotor thrusts checked before the compiled loop applies
them (swarm_mj/sim/kernels.py `apply_commands`).

A class that cannot be used is refused in one line naming it
(`UserClassError`, exit 2): a name that does not import, a constructor that
raises. A `compute` that raises, or returns thrusts of the wrong shape, not
finite or out of the rotors' range, is the user's code failing
(`UserCodeError`): the run ends with status `error` and keeps what it
completed; at the first step there is nothing to keep, and `simulate`
refuses the class in one line (exit 2), as for planners.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers import CONTROLLERS
from controllers.interface import References, SwarmController, VehicleState
from controllers.vehicle import VehicleParams
from swarm_mj.common.errors import UserClassError, UserCodeError, one_line
from swarm_mj.common.userclass import class_name, import_class
from swarm_mj.sim.rotors import quat_to_mat

# N: a command this far outside the thrust range is still taken as in it (and
# clamped by the rotors): rounding in the user's own clip or allocation.
THRUST_TOLERANCE = 1e-9


def is_user_controller(controller) -> bool:
    """True for what is not a built-in's name: a `module:Class` name, a class
    or an instance."""
    return not isinstance(controller, str) or ":" in controller


@dataclass(frozen=True)
class UserController:
    """A user's controller as named: its class, or a ready instance."""

    name: str
    cls: type
    instance: object | None = None

    @classmethod
    def of(cls, controller) -> UserController:
        """From a `module:Class` name, a class or an instance (UserClassError if
        it cannot be used)."""
        if isinstance(controller, str):
            if controller in CONTROLLERS or ":" not in controller:
                raise ValueError(f"{controller!r} names no user controller")
            found, instance, name = import_class(controller, "controller"), None, controller
        elif isinstance(controller, type):
            found, instance, name = controller, None, class_name(controller)
        else:
            found, instance, name = type(controller), controller, class_name(type(controller))
        if not callable(getattr(found, "compute", None)) or (
            getattr(found, "compute", None) is SwarmController.compute
        ):
            raise UserClassError(f"controller {name}: defines no compute(state, references)")
        return cls(name, found, instance)

    def build(self, vehicle: VehicleParams, n: int, dt: float):
        """The controller for this run: `ClassName(vehicle, n, dt)`, or the
        instance given (built for the same n and dt)."""
        if self.instance is not None:
            for what, want in (("n", n), ("dt", dt)):
                have = getattr(self.instance, what, want)
                if have != want:
                    raise UserClassError(
                        f"controller {self.name}: the instance has {what} = {have!r}; this "
                        f"run needs {what} = {want!r}"
                    )
            return self.instance
        try:
            return self.cls(vehicle, n, dt)
        except Exception as exc:  # noqa: BLE001 - the user's constructor, whatever it raises
            raise UserClassError(
                f"controller {self.name}: ClassName(vehicle, n, dt) raised {one_line(exc)}"
            ) from None


class UserControl:
    """A user's controller on the per-step path: each step the state and the
    references as the interface gives them, `compute`, and its thrusts checked.

    quat_idx (N, 4) and rate_idx (N, 3): each vehicle's quaternion in qpos and
    body rate in qvel.
    """

    def __init__(
        self,
        user: UserController,
        vehicle: VehicleParams,
        n: int,
        dt: float,
        quat_idx: np.ndarray,
        rate_idx: np.ndarray,
    ):
        self.name = user.name
        self.controller = user.build(vehicle, n, dt)
        self.shape = (n, len(vehicle.rotor_names))
        self.lo, self.hi = vehicle.thrust_min, vehicle.thrust_max
        self.rotor_names = vehicle.rotor_names
        self.quat_idx, self.rate_idx = quat_idx, rate_idx

    def commands(self, k: int, data, position, velocity, loop) -> np.ndarray:
        """The checked rotor thrusts (N, R) for the next physics step of
        iteration `k`, from mjData `data` (attitude, rates, time), the
        `position` and `velocity` the vehicles know and the loop's state
        (references, rotor thrusts, which vehicles are live)."""
        quat = data.qpos[self.quat_idx]
        st = loop.state
        state = VehicleState(
            positions=np.array(position, dtype=float),
            velocities=np.array(velocity, dtype=float),
            quaternions=quat,
            rotations=quat_to_mat(quat),
            body_rates=data.qvel[self.rate_idx],
            rotor_thrusts=st["thrust"].copy(),
            time=float(data.time),
            active=st["live"] > 0.0,
        )
        references = References(
            positions=st["ref_p"].copy(),
            velocities=st["ref_v"].copy(),
            accelerations=st["ref_a"].copy(),
            yaw=np.zeros(len(st)),
        )
        try:
            return self.check(self.controller.compute(state, references), state.time)
        except Exception as exc:  # noqa: BLE001 - the user's code, whatever it raises
            raise UserCodeError("controller", self.name, k, exc) from exc

    def check(self, out, time: float) -> np.ndarray:
        """`out` as rotor thrusts (N, R), or ValueError naming what is wrong."""
        where = f"compute at t = {time:.6g} s returned"  # UserCodeError names the class
        try:
            thrust = np.asarray(out, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                f"{where} {type(out).__name__}, not rotor thrusts (N, R) = {self.shape}"
            ) from None
        if thrust.shape != self.shape:
            raise ValueError(
                f"{where} shape {thrust.shape}, expected (N, R) = {self.shape} rotor thrusts"
            )
        bad = ~np.isfinite(thrust)
        if bad.any():
            i, r = np.argwhere(bad)[0]
            raise ValueError(f"{where} {thrust[i, r]} N for {self._rotor(i, r)}")
        low, high = thrust < self.lo - THRUST_TOLERANCE, thrust > self.hi + THRUST_TOLERANCE
        if low.any() or high.any():
            i, r = np.argwhere(low | high)[0]
            raise ValueError(
                f"{where} {thrust[i, r]:.6g} N for {self._rotor(i, r)}, outside its range "
                f"[{self.lo[r]:g}, {self.hi[r]:g}] N"
            )
        return thrust

    def _rotor(self, i: int, r: int) -> str:
        return f"vehicle {i} rotor {r} ({self.rotor_names[r]})"
