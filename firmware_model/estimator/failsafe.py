"""The EKF failsafe as ArduCopter runs it (its ekf_check, 10 Hz): armed, the check fails when two of the compass,
velocity and horizontal position variances reach FS_EKF_THRESH (a velocity variance of twice the threshold counts
as two), or when there is no position estimate. Ten failing checks in a row (1 s) set the failsafe ("EKF
variance"); as many passing ones, counted down, clear it. FS_EKF_THRESH 0 turns it off."""

from __future__ import annotations

from firmware_model.estimator.health import POS_HORIZ_ABS, POS_HORIZ_REL, Health

CHECK_PERIOD_S = 0.1
CHECK_ITERATIONS = 10
LAND, ALT_HOLD, LAND_EVEN_STABILIZE = 1, 2, 3         # FS_EKF_ACTION


def over_threshold(h: Health, thresh: float) -> bool:
    """The variances' part of the check."""
    if thresh <= 0:
        return False
    count = int(h.compass_variance >= thresh)
    if h.velocity_variance >= 2.0 * thresh:
        count += 2
    elif h.velocity_variance >= thresh:
        count += 1
    return count >= 2 or (h.pos_horiz_variance >= thresh and count >= 1)


def has_position(h: Health) -> bool:
    return bool(h.flags & (POS_HORIZ_ABS | POS_HORIZ_REL))


class EkfCheck:
    """Run ``update`` as often as convenient; it checks every CHECK_PERIOD_S of ``t_s``."""

    def __init__(self) -> None:
        self.fail_count = 0
        self.failsafe = False
        self._next_t: float | None = None

    def update(self, t_s: float, health: Health, armed: bool, thresh: float) -> bool:
        """Whether the EKF failsafe is in force after this check."""
        if self._next_t is not None and t_s < self._next_t - 1e-3:       # 1 ms: callers on a float clock
            return self.failsafe
        self._next_t = t_s + CHECK_PERIOD_S
        if not armed or thresh <= 0:
            self.fail_count, self.failsafe = 0, False
            return False
        if over_threshold(health, thresh) or not has_position(health):
            self.fail_count = min(self.fail_count + 1, CHECK_ITERATIONS)
            if self.fail_count >= CHECK_ITERATIONS:
                self.failsafe = True
        elif self.fail_count > 0:
            self.fail_count -= 1
            if self.fail_count == 0:
                self.failsafe = False
        return self.failsafe


def failsafe_mode(action: int, mode_needs_position: bool) -> str | None:
    """The mode FS_EKF_ACTION switches to when the failsafe sets in (None: the mode carries on, as a mode without
    a position does unless the action is 3)."""
    if not mode_needs_position and action != LAND_EVEN_STABILIZE:
        return None
    return "ALT_HOLD" if action == ALT_HOLD else "LAND"
