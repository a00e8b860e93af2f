"""Fixed-step explicit integrators; the input is held (zero-order hold) over the step.

``f(x, *args) -> list`` is the state derivative, ``args`` the held inputs. States are plain
lists of floats (scalar math is much faster than small numpy arrays here). The reference
truth runs use classical RK4 at h = 0.1 s with the same input in all four stages
(docs/containership.md sec. 5.1); the thesis used RK2 at 0.2 s (sec. II.E).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

Deriv = Callable[..., list]


def euler(f: Deriv, x: Sequence[float], h: float, args: tuple = ()) -> list[float]:
    """Forward Euler: x + h f(x)."""
    k1 = f(x, *args)
    return [xi + h * a for xi, a in zip(x, k1)]


def rk2(f: Deriv, x: Sequence[float], h: float, args: tuple = ()) -> list[float]:
    """Heun's second-order method (explicit trapezoid): predictor Euler, corrector average."""
    k1 = f(x, *args)
    x1 = [xi + h * a for xi, a in zip(x, k1)]
    k2 = f(x1, *args)
    h2 = 0.5 * h
    return [xi + h2 * (a + b) for xi, a, b in zip(x, k1, k2)]


def rk4(f: Deriv, x: Sequence[float], h: float, args: tuple = ()) -> list[float]:
    """Classical 4-stage Runge-Kutta."""
    h2 = 0.5 * h
    k1 = f(x, *args)
    k2 = f([xi + h2 * a for xi, a in zip(x, k1)], *args)
    k3 = f([xi + h2 * a for xi, a in zip(x, k2)], *args)
    k4 = f([xi + h * a for xi, a in zip(x, k3)], *args)
    h6 = h / 6.0
    return [xi + h6 * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]


INTEGRATORS: dict[str, Callable[..., list]] = {"rk4": rk4, "rk2": rk2, "euler": euler}


def get_integrator(name: str):
    try:
        return INTEGRATORS[name]
    except KeyError:
        raise ValueError(f"unknown integrator {name!r}; use one of: {', '.join(INTEGRATORS)}") from None
