"""The simulated vehicle: a plant, its state and time, disturbances, sensor noise and the RK4 loop.

Transport-free: the sim process, the in-process experiments and the tests all drive this class.
Per controller tick: ``sensor_frame()`` (what the sensors report, with noise), then ``set_command``
with the rotor speeds (or ``set_pwm``), then ``advance(n)`` physics steps of ``dt`` each, then (where the
battery matters) ``discharge(tick)``: the pack (``sim.battery``) is updated once per tick, not per step.
"""

from __future__ import annotations

from collections.abc import Sequence

from hexlink.link.airframe import EscCurve
from hexlink.link.state import EulerState, SensorFrame, new_record
from sim.battery import Pack
from sim.disturbances import DisturbanceSchedule, DisturbanceSpec
from sim.noise import NoiseSpec, SensorNoise, add_noise
from sim.params import VehicleParams
from sim.plants import make_plant

MAX_UNDRAWN = 64            # discharges noted before they are drawn whether the pack is read or not


class Simulator:
    def __init__(self, vehicle: VehicleParams, fidelity: str = "rigid_body", physics_dt: float = 1e-3,
                 disturbances: DisturbanceSpec | None = None, noise: NoiseSpec | None = None,
                 compiled_step: bool = True):
        if not physics_dt > 0:
            raise ValueError("physics_dt must be positive")
        self.vehicle = vehicle
        self.plant = make_plant(fidelity, vehicle, compiled_step)
        self.dt = physics_dt
        self.disturbances = DisturbanceSchedule(disturbances or DisturbanceSpec())
        self.noise = SensorNoise(noise) if noise is not None else None
        self.esc = EscCurve.from_params(vehicle.esc, vehicle.rotors)
        self.x: tuple[float, ...] = self.plant.initial_state()
        self.t = 0.0
        self.steps = 0
        self.u = self.plant.command([0.0] * 6)
        self.omega_sq_cmd: list[float] = [0.0] * 6
        self._health: tuple[float, ...] | None = None
        self._motor_events = list(self.disturbances.motor_events)
        self._pack = Pack(vehicle.battery, vehicle.rotors.thrust_coeff)
        self._undrawn: list[tuple[tuple, list[float], float]] = []     # discharges not yet drawn (discharge)

    # --- inputs --------------------------------------------------------------------------------
    def set_command(self, omega_sq: Sequence[float]) -> None:
        self.omega_sq_cmd = list(omega_sq)
        health = self._health
        self.u = self.plant.command(self.omega_sq_cmd if health is None else
                                    [w * h for w, h in zip(self.omega_sq_cmd, health)])

    def _motor_event(self) -> None:
        """A motor failure is due: from now each motor makes its share of the command."""
        while self._motor_events and self._motor_events[0] <= self.t + 1e-12:
            self._motor_events.pop(0)
        self._health = self.disturbances.motor_health(self.t)
        self.set_command(self.omega_sq_cmd)

    def set_pwm(self, pwm_us: Sequence[float]) -> None:
        """Six ESC pulse widths [us]: 1000 stopped ... 2000 full speed (see hexlink.link.airframe)."""
        omega = self.esc.omega_from_pwm
        self.set_command([omega(p) ** 2 for p in pwm_us])

    # --- outputs -------------------------------------------------------------------------------
    def true_frame(self) -> SensorFrame:
        return self.plant.sensor_frame(self.x)

    def sensor_frame(self) -> SensorFrame:
        frame = self.plant.sensor_frame(self.x)
        if self.noise is None:
            return frame
        return new_record(SensorFrame, add_noise(frame, self.noise.draw()))

    def euler_state(self) -> EulerState:
        return self.plant.euler_state(self.x)

    def truth(self) -> tuple[float, float, float, float, float, float]:
        """(z, roll, pitch, yaw, x, y) of the true state: what traces and IAE use."""
        return self.plant.truth(self.x)

    def velocity(self) -> tuple[float, float, float]:
        """The true velocity [m/s, world NWU] (both plants keep it in states 3-5)."""
        x = self.x
        return x[3], x[4], x[5]

    def quaternion(self) -> tuple[float, float, float, float]:
        """The true attitude, body FLU -> world NWU, as (w, x, y, z)."""
        return self.plant.quaternion(self.x)

    # --- time ----------------------------------------------------------------------------------
    def prepare(self, probe_blas: bool = True) -> None:
        """Have the plant's compiled step ready now rather than at the first step (``sim.plants``)."""
        self.plant.prepare(probe_blas)

    def discharge(self, dt: float) -> None:
        """Draw ``dt`` seconds of the rotors' power (at their speeds now) from the battery. The pack never changes
        the physics, so the draw is noted now and made when the pack is next read (``battery``) or ``draw_pending``
        is called: a link can make it after its frame has gone out."""
        self._undrawn.append((self.x, self.omega_sq_cmd, dt))
        if len(self._undrawn) > MAX_UNDRAWN:
            self.draw_pending()

    def draw_pending(self) -> None:
        """Make the draws ``discharge`` noted, in their order."""
        pack, speeds_sq = self._pack, self.plant.rotor_speeds_sq
        for x, omega_sq_cmd, dt in self._undrawn:
            pack.step(speeds_sq(x, omega_sq_cmd), dt)
        self._undrawn.clear()

    @property
    def battery(self) -> Pack:
        """The pack, every draw noted so far made."""
        if self._undrawn:
            self.draw_pending()
        return self._pack

    def advance(self, n_steps: int = 1) -> None:
        """Integrate ``n_steps`` RK4 steps with the held command, applying any state jumps that are due."""
        plant, u, dist_at, h = self.plant, self.u, self.disturbances.at, self.dt
        step = plant.step
        events = self._motor_events
        if n_steps > 1 and self.disturbances.constant:
            # No disturbance changes within the steps and no jump or motor failure falls due at their start times
            # (as the loop below checks them): the steps in one call.
            last = (self.steps + n_steps - 1) * h + 1e-12
            if self.disturbances.next_jump_s() > last and not (events and events[0] <= last):
                self.x = plant.steps(self.x, u, h, n_steps, dist_at(self.t))
                self.steps += n_steps
                self.t = self.steps * h
                return
        for _ in range(n_steps):
            for jump in self.disturbances.jumps_due(self.t):
                self.x = plant.apply_jump(self.x, jump.position_m, jump.euler_rad)
            if events and events[0] <= self.t + 1e-12:
                self._motor_event()
                u = self.u
            self.x = step(self.x, u, self.t, h, dist_at)
            self.steps += 1
            self.t = self.steps * h

    def advance_by(self, dt: float, n_steps: int = 1) -> None:
        """``n_steps`` RK4 steps of ``dt`` each from the current time, whatever ``self.dt`` is: for a link whose step
        may change from one frame to the next (ArduPilot's JSON frame rate). Time accumulates, ``t += dt``."""
        if not dt > 0:
            raise ValueError("a physics step must be positive")
        plant, u, dist_at = self.plant, self.u, self.disturbances.at
        step = plant.step
        events = self._motor_events
        for _ in range(n_steps):
            for jump in self.disturbances.jumps_due(self.t):
                self.x = plant.apply_jump(self.x, jump.position_m, jump.euler_rad)
            if events and events[0] <= self.t + 1e-12:
                self._motor_event()
                u = self.u
            self.x = step(self.x, u, self.t, dt, dist_at)
            self.steps += 1
            self.t += dt
