"""The controller interface: what a user's attitude/altitude controller implements to fly the vehicle
(``hexlink sitl --controller package.module:Class``; docs/controllers.md). The paper's SMC and PID implement
it too.

A controller is built once as ``Class(airframe)`` with the flight controller's own airframe configuration
(nominal mass, inertia, rotor table, ESC), then, every controller tick::

    out = controller.control(t, state, setpoint, dt)

- ``t`` simulation time of the sensor frame [s]; ``dt`` the controller period [s];
- ``state`` the measured ``EulerState`` (world NWU, z up, ZYX Euler angles and their rates);
- ``setpoint`` the reference the autopilot or the scripted flight asks for (``Setpoint``);
- ``out``: with ``commands = "wrench"`` the four numbers U1 [N] (total thrust), U2, U3 [N] (roll and pitch
  differential thrusts, torques l U2 and l U3) and U4 [N m] (yaw torque), which the mixer turns into rotor
  speeds; with ``commands = "motors"`` six squared rotor speeds omega_i^2 [rad^2/s^2] in the rotor table's
  order, which go straight to the ESC curve, skipping the mixer.

``reset()`` clears the controller's state; it is called on arming, at takeoff, on every tick on the ground
and when the simulator restarts.

A user module needs to import only this one: the records (``EulerState``, ``Setpoint``), the airframe
(``Airframe``), the return types and the two ``commands`` values are all here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple, Protocol, runtime_checkable

from hexlink.link.airframe import Airframe
from hexlink.link.state import EulerState

__all__ = ["WRENCH", "MOTORS", "COMMANDS", "Airframe", "AttitudeController", "ContinuousTime", "EulerState",
           "MotorCommands", "Setpoint", "Wrench"]

WRENCH = "wrench"          # control() returns (U1, U2, U3, U4): the mixer allocates it to the rotors
MOTORS = "motors"          # control() returns six omega_i^2: straight to the ESC curve
COMMANDS = (WRENCH, MOTORS)

Wrench = tuple[float, float, float, float]      # U1 [N], U2 [N], U3 [N], U4 [N m]
MotorCommands = Sequence[float]                  # six omega_i^2 [rad^2/s^2], rotor-table order


class Setpoint(NamedTuple):
    """Reference r for z [m] and the Euler angles [rad], with optional rates and accelerations: world NWU, z up,
    ZYX Euler angles as in ``EulerState``."""

    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    z_rate: float = 0.0
    roll_rate: float = 0.0
    pitch_rate: float = 0.0
    yaw_rate: float = 0.0
    z_acc: float = 0.0
    roll_acc: float = 0.0
    pitch_acc: float = 0.0
    yaw_acc: float = 0.0


@runtime_checkable
class AttitudeController(Protocol):
    """A sampled attitude/altitude controller: the whole interface a plug-in must implement.

    Optional: ``rotor_feedback = True`` asks the control law to keep ``self.rotor_omega`` set, before each
    ``control`` call, to the gyroscopic rotor speed of the last command, Omega = -sum(s_i omega_i) [rad/s]
    (eq 12 of the paper; the SMC's u_eq uses it).
    """

    name: str          # the flight software's status and error messages name it
    commands: str      # WRENCH or MOTORS

    def reset(self) -> None: ...

    def control(self, t: float, state: EulerState, setpoint: Setpoint, dt: float) -> Wrench | MotorCommands: ...


@runtime_checkable
class ContinuousTime(Protocol):
    """Optional, for the in-process continuous-time experiments (``hexlink experiment paper`` without a rate):
    the controller's own states xc (``n_states`` of them) are integrated by the caller together with the plant
    (RK4), as the paper's Simulink model. ``output`` must not change the controller; ``derivative`` is dxc/dt.
    Only for ``commands = "wrench"`` controllers."""

    n_states: int

    def output(self, xc: list[float], meas: EulerState, sp: Setpoint, rotor_omega: float = 0.0) -> Wrench: ...

    def derivative(self, xc: list[float], meas: EulerState, sp: Setpoint) -> list[float]: ...
