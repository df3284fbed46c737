"""Two plant fidelities behind one interface (``Plant``), each a thin class over the functions of its law.

- ``paper``: the paper's eqs (2)-(7) as corrected (``sim.paper_model``): Euler-rate model, thrust >= 0 per rotor,
  no rotor-speed limit unless asked, no motor lag, the penalty ground.
- ``rigid_body``: a 6-DOF rigid body with quaternion attitude and body rates, rotor speed limits, first-order motor
  lag, linear drag on the air-relative velocity, gyroscopic rotor torque, and ground contact that holds the vehicle
  on z = 0 (no sinking, no bounce) with friction and levelling legs (``sim.rigid_body``).

Both take squared rotor speed commands (``command``), integrate with RK4, and report the same sensor frame (x, y,
z, vx, vy, vz, roll, pitch, yaw, p, q, r): NWU position and velocity, ZYX Euler angles, FLU body rates.
``euler_state`` gives the paper's state s with Euler-angle rates; ``truth`` the (z, roll, pitch, yaw, x, y) that
traces and IAE use. World z is up (as the paper); the MAVLink boundary converts to NED (hexlink.link.frames).
"""

from __future__ import annotations

from typing import Protocol

from hexlink.link.state import EulerState, SensorFrame, new_record
from sim import paper_model, rigid_body
from sim.paper_model import PaperModel
from sim.params import VehicleParams
from sim.rigid_body import RigidBody

State = tuple[float, ...]


class Plant(Protocol):
    name: str
    n_states: int

    def initial_state(self) -> State: ...
    def command(self, omega_sq: list[float] | tuple[float, ...]) -> tuple: ...
    def derivative(self, x: State, u: tuple, dist: tuple) -> list[float] | tuple[float, ...]: ...
    def post_step(self, x: State) -> State: ...
    def step(self, x: State, u: tuple, t: float, h: float, dist_at) -> State: ...
    def steps(self, x: State, u: tuple, h: float, n: int, dist: tuple) -> State: ...
    def prepare(self, probe_blas: bool = True) -> None: ...
    def sensor_frame(self, x: State) -> SensorFrame: ...
    def euler_state(self, x: State) -> EulerState: ...
    def truth(self, x: State) -> tuple[float, float, float, float, float, float]: ...
    def apply_jump(self, x: State, position_m: tuple, euler_rad: tuple) -> State: ...
    def quaternion(self, x: State) -> tuple[float, float, float, float]: ...
    def rotor_speeds_sq(self, x: State, omega_sq_cmd: list[float]) -> list[float]: ...


class PaperPlant:
    """Eqs (2)-(7), corrected; the input is U = M omega^2 (and omega of eq 12) for the commanded speeds."""

    name = "paper"
    n_states = 12

    def __init__(self, vehicle: VehicleParams):
        self.vehicle = vehicle
        self.params = PaperModel.of(vehicle)

    def initial_state(self) -> State:
        return paper_model.INITIAL_STATE

    def command(self, omega_sq: list[float] | tuple[float, ...]) -> tuple[float, float, float, float, float]:
        return paper_model.command(self.params, omega_sq)

    def derivative(self, x: State, u: tuple, dist: tuple) -> tuple[float, ...]:
        return paper_model.derivative(self.params, x, u, dist)

    def post_step(self, x: State) -> State:
        return x

    def step(self, x: State, u: tuple, t: float, h: float, dist_at) -> State:
        return paper_model.step(self.params, x, u, h, dist_at(t), dist_at(t + 0.5 * h), dist_at(t + h))

    def steps(self, x: State, u: tuple, h: float, n: int, dist: tuple) -> State:
        """``n`` steps under one constant disturbance."""
        for _ in range(n):
            x = paper_model.step(self.params, x, u, h, dist, dist, dist)
        return x

    def prepare(self, probe_blas: bool = True) -> None:
        """Nothing to load: the paper's plant runs as plain functions."""

    def sensor_frame(self, x: State) -> SensorFrame:
        return new_record(SensorFrame, paper_model.sensor_frame(x))

    def euler_state(self, x: State) -> EulerState:
        return new_record(EulerState, x)

    def truth(self, x: State) -> tuple[float, float, float, float, float, float]:
        return paper_model.truth(x)

    def apply_jump(self, x: State, position_m: tuple, euler_rad: tuple) -> State:
        return paper_model.apply_jump(x, position_m, euler_rad)

    def quaternion(self, x: State) -> tuple[float, float, float, float]:
        """The attitude as a quaternion (w, x, y, z), body FLU -> world NWU (for an IMU, sim.imu)."""
        return paper_model.quaternion(x)

    def rotor_speeds_sq(self, x: State, omega_sq_cmd: list[float]) -> list[float]:
        """The squared rotor speeds flown: the command at once (no motor lag), within the limit if set."""
        hi = self.params.omega_sq_max
        return [0.0 if v <= 0.0 else (hi if v > hi else v) for v in omega_sq_cmd]


class RigidBodyPlant:
    """6-DOF rigid body: state (x, y, z, vx, vy, vz, qw, qx, qy, qz, p, q, r, w1..w6). Its step is the compiled one
    (``sim.compiled``: the same floats, a fraction of the CPU; loaded at the first step) unless ``compiled_step`` is
    False."""

    name = "rigid_body"
    n_states = 19

    def __init__(self, vehicle: VehicleParams, compiled_step: bool = True):
        self.vehicle = vehicle
        self.params = RigidBody.of(vehicle)
        self._steps = _LATER if compiled_step else None      # the compiled step, loaded at the first step
        self._lag: tuple[float, tuple[float, float]] = (-1.0, (0.0, 0.0))     # (h, motor_lag(h))
        # The state one step ended in usually starts the next: the wrench of its rotor speeds is kept (state, wrench).
        self._end_wrench: tuple[tuple | None, tuple] = (None, ())

    def initial_state(self) -> State:
        return rigid_body.INITIAL_STATE

    def prepare(self, probe_blas: bool = True) -> None:
        """The compiled step loaded now (else at the first step; ``compiled_steps``)."""
        if self._steps is _LATER:
            self._steps = compiled_steps(self.params, probe_blas)

    def command(self, omega_sq: list[float] | tuple[float, ...]) -> tuple[float, ...]:
        """Rotor speed targets, limited to [omega_min, omega_max] (what the ESCs can do)."""
        return rigid_body.command(self.params, omega_sq)

    def rotor_wrench(self, w) -> tuple[float, float, float, float, float]:
        """(thrust, roll, pitch and yaw torques, h_z) of rotor speeds w (``sim.rigid_body.wrench``)."""
        return rigid_body.wrench(self.params, w)

    def derivative(self, x: State, u: tuple, dist: tuple) -> list[float]:
        """Full 19-state derivative, motors included (continuous-time loops and the solve_ivp oracle)."""
        return rigid_body.derivative(self.params, x, u, dist)

    def _start(self, x: State, h: float) -> tuple:
        """The motor lag for ``h`` (kept while ``h`` stays) and the wrench at ``x`` (kept from the last step's end
        unless ``x`` is another state, e.g. after a jump)."""
        lag_h, lag = self._lag
        if lag_h != h:
            lag = rigid_body.motor_lag(self.params, h)
            self._lag = (h, lag)
        end, wrench = self._end_wrench
        return lag, (wrench if x is end else rigid_body.start_wrench(self.params, x))

    def step(self, x: State, u: tuple, t: float, h: float, dist_at) -> State:
        """One RK4 step with the motor lag solved exactly (``sim.rigid_body.step``): the hot path."""
        P = self.params
        lag, f0 = self._start(x, h)
        if self._steps is _LATER:
            self.prepare()
        if self._steps is None:
            out, f1 = rigid_body.step(P, x, u, h, lag, dist_at(t), dist_at(t + 0.5 * h), dist_at(t + h), f0)
        else:
            out, f1 = self._steps(P, *_tuples(x, u), h, lag, tuple(dist_at(t)), tuple(dist_at(t + 0.5 * h)),
                                  tuple(dist_at(t + h)), f0, 1)
        self._end_wrench = (out, f1)
        return out

    def steps(self, x: State, u: tuple, h: float, n: int, dist: tuple) -> State:
        """``n`` steps under one constant disturbance: one call of the compiled loop, or ``step`` n times."""
        if self._steps is _LATER:
            self.prepare()
        if self._steps is None:
            for _ in range(n):
                x = self.step(x, u, 0.0, h, lambda _t: dist)
            return x
        lag, f0 = self._start(x, h)
        dist = tuple(dist)
        out, f1 = self._steps(self.params, *_tuples(x, u), h, lag, dist, dist, dist, f0, n)
        self._end_wrench = (out, f1)
        return out

    def post_step(self, x: State) -> State:
        return rigid_body.post_step(x)

    def sensor_frame(self, x: State) -> SensorFrame:
        return new_record(SensorFrame, rigid_body.sensor_frame(x))

    def euler_state(self, x: State) -> EulerState:
        return new_record(EulerState, rigid_body.euler_state(x))

    def truth(self, x: State) -> tuple[float, float, float, float, float, float]:
        return rigid_body.truth(x)

    def apply_jump(self, x: State, position_m: tuple, euler_rad: tuple) -> State:
        return rigid_body.apply_jump(x, position_m, euler_rad)

    def rotor_speeds(self, x: State) -> list[float]:
        return list(x[13:19])

    def rotor_speeds_sq(self, x: State, omega_sq_cmd: list[float]) -> list[float]:
        """The squared rotor speeds of the state (the motors' lag included; the command is not used)."""
        return [w * w for w in x[13:19]]

    def quaternion(self, x: State) -> tuple[float, float, float, float]:
        """The attitude as a quaternion (w, x, y, z), body FLU -> world NWU (for an IMU, sim.imu)."""
        return x[6], x[7], x[8], x[9]


_LATER = object()                 # a plant's compiled step before its first step


def compiled_steps(P: RigidBody, probe_blas: bool = True):
    """The compiled steps (``sim.compiled.steps``) ready for ``P``'s record types: numba and the cached code loaded
    now if they were not (a few tenths of a second, once per process; ``sim.compiled.compile_for``)."""
    from sim import compiled  # noqa: PLC0415 - numba: loaded when a rigid body is first simulated
    compiled.compile_for(P, probe_blas)
    return compiled.steps


def _tuples(x, u) -> tuple[tuple, tuple]:
    """The state and the input as the compiled step takes them (tuples; a caller may hold lists)."""
    return (x if type(x) is tuple else tuple(x)), (u if type(u) is tuple else tuple(u))


FIDELITIES = ("paper", "rigid_body")


def make_plant(fidelity: str, vehicle: VehicleParams, compiled_step: bool = True) -> PaperPlant | RigidBodyPlant:
    if fidelity == "paper":
        return PaperPlant(vehicle)
    if fidelity == "rigid_body":
        return RigidBodyPlant(vehicle, compiled_step)
    raise ValueError(f"unknown plant fidelity {fidelity!r}; expected one of {FIDELITIES}")
