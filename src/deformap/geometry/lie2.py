"""SE(2) Lie-group calculus on arrays, in gtsam's ``Pose2`` conventions, for the chain solver.

Poses are ``(x, y, theta)`` (metres, radians); tangent vectors ``xi = (v_x, v_y, omega)``.
gtsam's ``Pose2`` retracts by the exponential map on the right (``retract(T, xi) = T ⊕ Exp(xi)``)
and measures a factor's error with the logarithm (``Local(z, h) = Log(z⁻¹ ⊕ h)``), so these are
the maps and derivatives the chain solver needs to reproduce gtsam's Gauss-Newton exactly:

- :func:`exp` and :func:`log`, ``Exp(xi) = (V(omega) v, omega)`` with
  ``V = [[a, -b], [b, a]]``, ``a = sin(omega)/omega``, ``b = (1 - cos(omega))/omega``;
- :func:`adjoint`: ``T ⊕ Exp(xi) = Exp(Ad_T xi) ⊕ T``;
- :func:`right_jacobian` ``J_r(xi)``: ``Exp(xi + d) ≈ Exp(xi) ⊕ Exp(J_r(xi) d)``, and its inverse
  :func:`right_jacobian_inverse`, the derivative of ``Log(T ⊕ Exp(d))`` in ``d`` at 0
  (gtsam's ``LogmapDerivative``).

Every function takes ``(n, 3)`` arrays and returns ``(n, 3)`` or ``(n, 3, 3)``; near ``omega = 0``
series replace the quotients (both forms agree to about 1e-14 at the switch).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

SERIES_BELOW_RAD = 0.02
"""Below this |omega| the quotients of omega are evaluated by their Taylor series (the closed
forms lose digits to cancellation there; the series' truncation error is below 1e-17)."""


def wrap(theta: FloatArray) -> FloatArray:
    """Angles (radians) wrapped to [-pi, pi)."""
    return (theta + np.pi) % (2.0 * np.pi) - np.pi


def exp_coefficients(w: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``a = sin(w)/w`` and ``b = (1 - cos(w))/w`` (``V(w) = [[a, -b], [b, a]]``).

    The series is evaluated everywhere (odometry residual angles are nearly all tiny) and the
    closed form only where ``|w| >= SERIES_BELOW_RAD``.
    """
    w2 = w * w
    a = 1.0 - w2 / 6.0 * (1.0 - w2 / 20.0)
    b = w / 2.0 * (1.0 - w2 / 12.0 * (1.0 - w2 / 30.0))
    big = np.flatnonzero(np.abs(w) >= SERIES_BELOW_RAD)
    if big.size:
        wb = w[big]
        a[big] = np.sin(wb) / wb
        b[big] = (1.0 - np.cos(wb)) / wb
    return a, b


def jacobian_coefficients(w: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``f = (w - sin(w))/w²`` and ``g = (1 - cos(w))/w²``, the third column of :func:`right_jacobian`."""
    w2 = w * w
    f = w / 6.0 * (1.0 - w2 / 20.0 * (1.0 - w2 / 42.0))
    g = 0.5 * (1.0 - w2 / 12.0 * (1.0 - w2 / 30.0))
    big = np.flatnonzero(np.abs(w) >= SERIES_BELOW_RAD)
    if big.size:
        wb = w[big]
        f[big] = (wb - np.sin(wb)) / (wb * wb)
        g[big] = (1.0 - np.cos(wb)) / (wb * wb)
    return f, g


def between(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a⁻¹ ⊕ b`` for (n, 3) poses (angle not wrapped: :func:`log` wraps)."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, b[:, 2] - a[:, 2]], axis=1)


def compose(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a ⊕ b`` for (n, 3) poses (angle not wrapped)."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    return np.stack([a[:, 0] + c * b[:, 0] - s * b[:, 1], a[:, 1] + s * b[:, 0] + c * b[:, 1], a[:, 2] + b[:, 2]],
                    axis=1)


def exp(xi: FloatArray) -> FloatArray:
    """``Exp(xi)`` as (n, 3) poses."""
    w = xi[:, 2]
    a, b = exp_coefficients(w)
    return np.stack([a * xi[:, 0] - b * xi[:, 1], b * xi[:, 0] + a * xi[:, 1], w], axis=1)


def log(poses: FloatArray) -> FloatArray:
    """``Log(T)`` (n, 3), omega wrapped to [-pi, pi)."""
    return log_with_coefficients(poses)[0]


def log_with_coefficients(poses: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``Log(T)`` and the :func:`exp_coefficients` ``a, b`` of its angle (reused by the Jacobians)."""
    w = wrap(poses[:, 2])
    a, b = exp_coefficients(w)
    det = a * a + b * b
    x, y = poses[:, 0], poses[:, 1]
    out = np.empty_like(poses)
    out[:, 0] = (a * x + b * y) / det
    out[:, 1] = (-b * x + a * y) / det
    out[:, 2] = w
    return out, a, b


def adjoint(poses: FloatArray) -> FloatArray:
    """``Ad_T = [[R, (y, -x)ᵀ], [0, 0, 1]]``, (n, 3, 3)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    out = np.zeros((poses.shape[0], 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 0, 2] = c, -s, poses[:, 1]
    out[:, 1, 0], out[:, 1, 1], out[:, 1, 2] = s, c, -poses[:, 0]
    out[:, 2, 2] = 1.0
    return out


def right_jacobian(xi: FloatArray) -> FloatArray:
    """``J_r(xi) = [[a, b, v_x f - v_y g], [-b, a, v_x g + v_y f], [0, 0, 1]]``, (n, 3, 3)."""
    w = xi[:, 2]
    a, b = exp_coefficients(w)
    f, g = jacobian_coefficients(w)
    out = np.zeros((xi.shape[0], 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 0, 2] = a, b, xi[:, 0] * f - xi[:, 1] * g
    out[:, 1, 0], out[:, 1, 1], out[:, 1, 2] = -b, a, xi[:, 0] * g + xi[:, 1] * f
    out[:, 2, 2] = 1.0
    return out


def right_jacobian_inverse(xi: FloatArray, coefficients: tuple[FloatArray, ...] | None = None) -> FloatArray:
    """``J_r(xi)⁻¹``, (n, 3, 3): the block inverse ``[[A⁻¹, -A⁻¹ c], [0, 1]]`` of
    :func:`right_jacobian`, with ``A⁻¹ = [[a, -b], [b, a]] / (a² + b²)``. ``coefficients``:
    ``(a, b, f, g)`` of ``xi``'s angles when already known."""
    w = xi[:, 2]
    if coefficients is None:
        a, b = exp_coefficients(w)
        f, g = jacobian_coefficients(w)
    else:
        a, b, f, g = coefficients
    c0, c1 = xi[:, 0] * f - xi[:, 1] * g, xi[:, 0] * g + xi[:, 1] * f
    det = a * a + b * b
    ia, ib = a / det, b / det
    out = np.zeros((xi.shape[0], 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 0, 2] = ia, -ib, -(ia * c0 - ib * c1)
    out[:, 1, 0], out[:, 1, 1], out[:, 1, 2] = ib, ia, -(ib * c0 + ia * c1)
    out[:, 2, 2] = 1.0
    return out
