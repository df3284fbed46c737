"""Whether a gain set survives being sampled at the controller's rate: the limits of docs/paper.md section 5
and docs/rates.md, computed from the gains and the controller's own airframe (no simulator involved).

Each channel (z, roll, pitch, yaw) is a double integrator y'' = b u with the airframe's gain
b = 1/m, l/Ix, l/Iy, 1/Iz (hover, level; motor lag left out).

SMC: inside the boundary layer the channel is s' = -(a / delta) s with a = b k_D. Sampled at period h with a
zero-order hold and a loop delay D = (m + alpha) h the recursion is
    s[k+1] = s[k] - g ((1 - alpha) s[k-m] + alpha s[k-m-1]),     g = (a / delta) h
stable while every root of z^(m+2) - z^(m+1) + g (1 - alpha) z + g alpha lies inside the unit circle
(g < 2 without delay). Above the limit the control jumps between +-k_D every tick: it chatters.

PID: exactly as ``PidController.control`` runs it, parallel form, forward-Euler integral, the derivative
filter x_f' = N (e - x_f) discretised with a zero-order hold, e = -y (the loop's own dynamics, no reference),
the output held for one period. State (y, v, I, x_f):
    u      = -(Kp + Kd N) y + Ki I - Kd N x_f
    y[k+1] = y + h v + b h^2 / 2 u,   v[k+1] = v + b h u,   I[k+1] = I - h y,   x_f[k+1] = x_f + c (-y - x_f)
with c = 1 - exp(-N h): stable while the spectral radius of that 4 x 4 matrix is below 1 (with Ki = 0 the
integrator is left out: it does not reach u). The lockstep SITL pair answers every sensor frame before the
next physics step, which is this model without added delay; the limits of a loop delay are the SMC's
``delay_s`` argument and docs/rates.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from firmware_model.control.gains import AXES, PidAxis, PidGains, SmcAxis, SmcGains
from hexlink.link.airframe import Airframe

MAX_RATE_HZ = 1e5                 # the highest rate the searches consider
PID_STABLE_BELOW = 1.0 - 1e-9     # spectral radius: a mode that decays slower than 1e-9 per tick does not count
STATUSTEXT_CHARS = 50             # what one MAVLink STATUSTEXT carries


def channel_authority(axis: str, airframe: Airframe) -> float:
    """The channel's gain b, acceleration per unit of U (hover, level): 1/m, l/Ix, l/Iy, 1/Iz. The SMC's a of
    docs/paper.md section 5 is b k_D."""
    body, arm = airframe.body, airframe.rotors.arm_length_m
    return {"z": 1.0 / body.mass_kg, "roll": arm / body.ixx_kgm2, "pitch": arm / body.iyy_kgm2,
            "yaw": 1.0 / body.izz_kgm2}[axis]


# --- SMC: the sampled boundary layer ---------------------------------------------------------------------

def spectral_radius(g: float, delay_periods: float) -> float:
    """The largest root magnitude of the sampled boundary-layer recursion with g = (a / delta) h."""
    m = int(math.floor(delay_periods + 1e-12))
    alpha = delay_periods - m
    coeffs = np.zeros(m + 3)
    coeffs[0], coeffs[1] = 1.0, -1.0          # z^(m+2) - z^(m+1)
    coeffs[-2] += g * (1.0 - alpha)           # + g (1 - alpha) z
    coeffs[-1] += g * alpha                   # + g alpha
    return float(np.max(np.abs(np.roots(coeffs))))


@lru_cache(maxsize=4096)
def _max_stable_gain(delay_periods: float) -> float:
    m = int(math.floor(delay_periods + 1e-12))
    if delay_periods - m < 1e-9:  # whole periods: the closed form 2 sin(pi / (2 (2m + 1)))
        return 2.0 * math.sin(math.pi / (2.0 * (2 * m + 1)))
    lo, hi = 0.0, 2.0
    while spectral_radius(hi, delay_periods) < 1.0 and hi < 64.0:  # part-period delays can allow g > 2
        lo, hi = hi, 2.0 * hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if spectral_radius(mid, delay_periods) < 1.0:
            lo = mid
        else:
            hi = mid
    return lo


def max_stable_gain(delay_periods: float) -> float:
    """Largest g = (a / delta) h for which the sampled boundary-layer loop is stable (2 without delay)."""
    return _max_stable_gain(round(delay_periods, 4))


# The two searches are pure functions of their arguments and cost hundreds of microseconds; the autopilot asks
# again on every arming attempt (its pre-arm warnings), so they are kept.
@lru_cache(maxsize=1024)
def min_stable_rate(a_over_delta: float, delay_s: float, f_max: float = MAX_RATE_HZ) -> float:
    """Lowest controller rate f [Hz] with (a / delta) / f below the stability limit for delay D (inf: none)."""
    def stable(f: float) -> bool:
        return a_over_delta / f < max_stable_gain(delay_s * f)
    if not stable(f_max):
        return math.inf
    if stable(1.0):
        return 1.0
    return _lowest_stable_rate(stable, 1.0, f_max, 30)


def _lowest_stable_rate(stable, lo: float, hi: float, steps: int) -> float:
    """Bisection in log f between an unstable rate ``lo`` and a stable rate ``hi``: the lowest stable rate found."""
    for _ in range(steps):
        mid = math.sqrt(lo * hi)
        if stable(mid):
            hi = mid
        else:
            lo = mid
    return hi


def smc_a_over_delta(axis: str, gains: SmcAxis, airframe: Airframe) -> float:
    """The boundary layer's rate a / delta [1/s] of one channel."""
    return channel_authority(axis, airframe) * gains.k_d / gains.delta


# --- PID: the discretised loop -----------------------------------------------------------------------------

def _pid_feedback(g: PidAxis) -> tuple[list[float], bool]:
    """u as a row over the state (y, v, I, x_f), and whether the integrator is part of the loop."""
    return [-(g.kp + g.kd * g.n), 0.0, g.ki, -g.kd * g.n], g.ki > 0.0


def pid_discrete_matrix(gains: PidAxis, b: float, rate_hz: float) -> np.ndarray:
    """The closed loop's state matrix per controller tick (module docstring), states (y, v, [I,] x_f)."""
    h = 1.0 / rate_hz
    c = 1.0 - math.exp(-gains.n * h)
    k, integrating = _pid_feedback(gains)
    a = np.array([[1.0, h, 0.0, 0.0],
                  [0.0, 1.0, 0.0, 0.0],
                  [-h, 0.0, 1.0, 0.0],
                  [-c, 0.0, 0.0, 1.0 - c]])
    a += np.outer([b * h * h / 2.0, b * h, 0.0, 0.0], k)
    keep = [0, 1, 2, 3] if integrating else [0, 1, 3]
    return a[np.ix_(keep, keep)]


def pid_continuous_matrix(gains: PidAxis, b: float) -> np.ndarray:
    """The same loop in continuous time (the paper's Simulink PID on the channel)."""
    k, integrating = _pid_feedback(gains)
    a = np.array([[0.0, 1.0, 0.0, 0.0],
                  [0.0, 0.0, 0.0, 0.0],
                  [-1.0, 0.0, 0.0, 0.0],
                  [-gains.n, 0.0, 0.0, -gains.n]])
    a[1] += b * np.array(k)
    keep = [0, 1, 2, 3] if integrating else [0, 1, 3]
    return a[np.ix_(keep, keep)]


def pid_spectral_radius(gains: PidAxis, b: float, rate_hz: float) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(pid_discrete_matrix(gains, b, rate_hz)))))


def pid_stable_in_continuous_time(gains: PidAxis, b: float) -> bool:
    return bool(np.max(np.linalg.eigvals(pid_continuous_matrix(gains, b)).real) < 0.0)


@lru_cache(maxsize=1024)
def pid_min_stable_rate(gains: PidAxis, b: float, f_max: float = MAX_RATE_HZ) -> float:
    """The lowest rate [Hz] from which every higher rate (on a 2 % grid, refined by bisection) is stable; inf when
    the loop is unstable even in continuous time or still at ``f_max``."""
    def stable(f: float) -> bool:
        return pid_spectral_radius(gains, b, f) < PID_STABLE_BELOW
    if not pid_stable_in_continuous_time(gains, b) or not stable(f_max):
        return math.inf
    hi = f_max
    while hi > 1.0:
        lo = max(1.0, hi / 1.02)
        if not stable(lo):
            break
        hi = lo
    else:
        return 1.0
    return _lowest_stable_rate(stable, lo, hi, 20)


# --- the verdicts ------------------------------------------------------------------------------------------

def _num(x: float) -> str:
    return f"{x:.3g}" if abs(x) < 1000 else f"{x:.0f}"


@dataclass(frozen=True)
class ChannelLimit:
    """One channel of one controller at one rate: ``value`` against ``limit`` ((a / delta) h against the largest
    stable g for the SMC, the spectral radius against 1 for the PID) and the lowest rate it is stable at."""

    controller: str          # "smc" | "pid"
    axis: str
    rate_hz: float
    value: float
    limit: float
    min_rate_hz: float       # inf: at no rate up to MAX_RATE_HZ; nan: not searched (PID, stable here)

    @property
    def stable(self) -> bool:
        if self.controller == "pid":
            return self.value < PID_STABLE_BELOW
        return self.value < self.limit

    def summary(self) -> str:
        """Which limit, by how much, at which rate: ``SMC roll (a/delta)h=5.21>=2 @400Hz``, ``PID yaw
        rho=1.0142>=1 @100Hz`` (rho: the spectral radius; 37 characters at most below 10 kHz)."""
        op = "<" if self.stable else ">="
        if self.controller == "smc":
            return f"SMC {self.axis} (a/delta)h={_num(self.value)}{op}{_num(self.limit)} @{self.rate_hz:g}Hz"
        rho = f"{self.value:.4f}" if self.value < 10 else _num(self.value)
        return f"PID {self.axis} rho={rho}{op}1 @{self.rate_hz:g}Hz"

    def message(self) -> str:
        """The warning on a parameter write: the summary and the lowest rate that would be stable."""
        if math.isnan(self.min_rate_hz):
            return self.summary()
        fix = "no rate helps" if math.isinf(self.min_rate_hz) else f"needs {math.ceil(self.min_rate_hz)}Hz"
        text = f"{self.summary()}, {fix}"
        return text if len(text) <= STATUSTEXT_CHARS else self.summary()[:STATUSTEXT_CHARS]

    def prearm_message(self) -> str:
        return f"PreArm warn: {self.summary()}"[:STATUSTEXT_CHARS]


def smc_limit(axis: str, gains: SmcAxis, airframe: Airframe, rate_hz: float, delay_s: float = 0.0) -> ChannelLimit:
    a_over_delta = smc_a_over_delta(axis, gains, airframe)
    return ChannelLimit("smc", axis, rate_hz, a_over_delta / rate_hz, max_stable_gain(delay_s * rate_hz),
                        min_stable_rate(a_over_delta, delay_s))


def pid_limit(axis: str, gains: PidAxis, airframe: Airframe, rate_hz: float) -> ChannelLimit:
    b = channel_authority(axis, airframe)
    rho = pid_spectral_radius(gains, b, rate_hz)
    # the lowest stable rate only when it is news: a search costs about a hundred 4 x 4 eigenvalue problems
    f_min = pid_min_stable_rate(gains, b) if rho >= PID_STABLE_BELOW else math.nan
    return ChannelLimit("pid", axis, rate_hz, rho, 1.0, f_min)


def channel_limit(controller: str, axis: str, smc: SmcGains, pid: PidGains, airframe: Airframe,
                  rate_hz: float) -> ChannelLimit:
    if controller == "smc":
        return smc_limit(axis, smc.axis(axis), airframe, rate_hz)
    if controller == "pid":
        return pid_limit(axis, pid.axis(axis), airframe, rate_hz)
    raise ValueError(f"no sampling limit for controller {controller!r}")


def broken_limits(controller: str, smc: SmcGains, pid: PidGains, airframe: Airframe, rate_hz: float,
                  axes: tuple[str, ...] = AXES) -> list[ChannelLimit]:
    """The channels of ``controller`` (smc | pid) that break their sampled-control limit at ``rate_hz``."""
    limits = (channel_limit(controller, axis, smc, pid, airframe, rate_hz) for axis in axes)
    return [lim for lim in limits if not lim.stable]
