"""Fixed-step classical Runge-Kutta (RK4) on plain Python lists: the integrator of every loop.

scipy's solve_ivp is used only in the tests, as an oracle.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

Derivative = Callable[[float, Sequence[float]], Sequence[float]]


def rk4_step(f: Derivative, t: float, x: Sequence[float], h: float) -> list[float]:
    """One RK4 step of x' = f(t, x) from t to t + h."""
    hh = 0.5 * h
    k1 = f(t, x)
    k2 = f(t + hh, [a + hh * b for a, b in zip(x, k1)])
    k3 = f(t + hh, [a + hh * b for a, b in zip(x, k2)])
    k4 = f(t + h, [a + h * b for a, b in zip(x, k3)])
    h6 = h / 6.0
    return [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
