"""What the estimator says about itself: ArduPilot's EKF_STATUS_REPORT (the flag bits of EKF_STATUS_FLAGS and its
five "variances"), the raw innovation test ratios, the state's standard deviations, convergence and the pre-arm
text.

The report's "variances" are ArduPilot's: the square root of a source's innovation test ratio, so 1.0 is a
measurement at its gate. hexlink adds the spread the filter expects of a source it is not fusing (the state's
own variance over gate^2 x the measurement's nominal noise) and reports the larger of the two: a dead-reckoning
filter's growing uncertainty then reaches FS_EKF_THRESH, as a failing innovation would.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

ATTITUDE = mavlink.EKF_ATTITUDE
VELOCITY_HORIZ = mavlink.EKF_VELOCITY_HORIZ
VELOCITY_VERT = mavlink.EKF_VELOCITY_VERT
POS_HORIZ_REL = mavlink.EKF_POS_HORIZ_REL
POS_HORIZ_ABS = mavlink.EKF_POS_HORIZ_ABS
POS_VERT_ABS = mavlink.EKF_POS_VERT_ABS
POS_VERT_AGL = mavlink.EKF_POS_VERT_AGL
CONST_POS_MODE = mavlink.EKF_CONST_POS_MODE
PRED_POS_HORIZ_REL = mavlink.EKF_PRED_POS_HORIZ_REL
PRED_POS_HORIZ_ABS = mavlink.EKF_PRED_POS_HORIZ_ABS
UNINITIALIZED = mavlink.EKF_UNINITIALIZED
GPS_GLITCHING = mavlink.EKF_GPS_GLITCHING

NAVIGATING = ATTITUDE | VELOCITY_HORIZ | VELOCITY_VERT | POS_HORIZ_REL | POS_HORIZ_ABS | POS_VERT_ABS
COMMON_BITS = 0x3FF          # bits 1..512 mean the same in ESTIMATOR_STATUS_FLAGS (common.xml)

# the pre-arm texts (ArduCopter's wording where it has one)
NOT_STARTED = "PreArm: AHRS: EKF3 not started"
WAITING_FOR_GPS = "PreArm: EKF3 waiting for GPS"
NOT_READY = "PreArm: EKF3 not ready"
ATTITUDE_BAD = "PreArm: EKF attitude is bad"
NEED_POSITION = "PreArm: Need Position Estimate"
VARIANCE = "PreArm: EKF variance"


@dataclass(frozen=True, slots=True)
class Ratios:
    """Innovation test ratios per source (y' S^-1 y / gate^2; above 1: rejected)."""

    velocity: float = 0.0
    position: float = 0.0
    height: float = 0.0
    heading: float = 0.0


@dataclass(frozen=True, slots=True)
class Health:
    flags: int                           # EKF_STATUS_FLAGS bits (ardupilotmega.xml)
    velocity_variance: float             # EKF_STATUS_REPORT's fields
    pos_horiz_variance: float
    pos_vert_variance: float
    compass_variance: float
    terrain_alt_variance: float          # 0: no terrain estimate (no rangefinder)
    ratios: Ratios                       # the last test ratio of each source
    sigma: tuple[float, ...]             # 1-sigma of the 15 error states: pos, vel, att (body), gyro bias, accel bias
    aiding: str                          # "none" (constant position) or "gps"
    gps_glitching: bool
    mag_healthy: bool
    converged: bool
    prearm: str | None                   # why a mode needing a position cannot arm (None: it can)
    prearm_attitude: str | None          # why a mode needing only the attitude cannot arm
    rejected: tuple[int, int, int, int]  # readings rejected by their gate: velocity, position, height, heading

    @property
    def estimator_status_flags(self) -> int:
        """The same state as common.xml's ESTIMATOR_STATUS_FLAGS (for ESTIMATOR_STATUS)."""
        return (self.flags & COMMON_BITS & ~UNINITIALIZED) | (mavlink.ESTIMATOR_GPS_GLITCH if self.gps_glitching
                                                               else 0)

    def report(self) -> tuple[int, float, float, float, float, float]:
        """EKF_STATUS_REPORT's fields: flags, velocity, pos_horiz, pos_vert, compass, terrain_alt variances."""
        return (self.flags, self.velocity_variance, self.pos_horiz_variance, self.pos_vert_variance,
                self.compass_variance, self.terrain_alt_variance)
