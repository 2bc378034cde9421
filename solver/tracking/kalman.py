"""Kalman filters for the online solve: 2D landmarks and the head pose (paper, "Online Facial
Feature Smoothing").

Every coordinate follows the same independent polynomial motion model (constant velocity or
constant acceleration, driven by white noise in the highest derivative) and all coordinates are
observed together. The 3×3 (or 2×2) covariance therefore evolves identically for every coordinate,
so :class:`PolyKalman` keeps ONE covariance ``P`` shared by all coordinates and a state array
``x`` of shape (D, order+1): an exact Kalman filter for all D coordinates at the cost of one.
This is hand-written because filterpy/OpenCV would run a (3D × 3D) filter, ~1000× more work for
the 136 landmark coordinates, and neither does the quaternion sign handling.

>>> kf = LandmarkKalman()
>>> pts = np.zeros((68, 2))
>>> kf.update(pts).shape
(68, 2)
"""

from __future__ import annotations

import math

import numpy as np


def _transition(order: int, dt: float) -> np.ndarray:
    """State transition for [x, x', x'', ...] (order = number of derivatives kept)."""
    n = order + 1
    F = np.eye(n)
    for i in range(n):
        for j in range(i + 1, n):
            F[i, j] = dt ** (j - i) / math.factorial(j - i)
    return F


def _process_noise(order: int, dt: float, q: float) -> np.ndarray:
    """Continuous white-noise model of the highest derivative, spectral density ``q``."""
    n = order + 1
    Q = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            a, b = order - i, order - j  # powers of dt of the two integrations
            Q[i, j] = q * dt ** (a + b + 1) / ((a + b + 1) * math.factorial(a) * math.factorial(b))
    return Q


class PolyKalman:
    """Independent polynomial-motion Kalman filters for D coordinates with a shared covariance.

    Parameters
    ----------
    dim: number of coordinates D.
    order: 1 = constant velocity, 2 = constant acceleration.
    process_noise: spectral density q of the white noise driving the highest derivative
        (units²/s^(2·order+1)); larger follows faster, smaller smooths more.
    measurement_noise: standard deviation of one observed coordinate (units).
    dt: default time step (s) when ``update``/``predict`` get no time.
    initial_derivative_std: prior standard deviation of each derivative at the first observation.

    State (plain arrays): ``x`` (D, order+1), ``P`` (order+1, order+1), ``initialized``.
    """

    def __init__(self, dim: int, order: int = 2, process_noise: float = 1.0,
                 measurement_noise: float = 1.0, dt: float = 1 / 30,
                 initial_derivative_std: tuple[float, ...] | None = None) -> None:
        self.dim, self.order = int(dim), int(order)
        self.process_noise, self.measurement_noise, self.dt = float(process_noise), float(measurement_noise), float(dt)
        self.initial_derivative_std = initial_derivative_std
        self.reset()

    def reset(self) -> None:
        """Forget the state; the next update re-initialises from its observation."""
        self.x = np.zeros((self.dim, self.order + 1))
        self.P = np.eye(self.order + 1)
        self.initialized = False
        self.last_time: float | None = None

    def _model(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(F, Q) for a step dt, cached for the last dt (steps are nearly always equal)."""
        key = (dt, self.process_noise, self.order)
        if getattr(self, "_model_key", None) != key:
            self._model_key = key
            self._model_FQ = (_transition(self.order, dt), _process_noise(self.order, dt, self.process_noise))
        return self._model_FQ

    def _step_dt(self, time: float | None) -> float:
        if time is None or self.last_time is None:
            dt = self.dt
        else:
            dt = float(time) - self.last_time
            if not dt > 0:  # repeated or backwards time stamps: fall back to the nominal step
                dt = self.dt
        if time is not None:
            self.last_time = float(time)
        elif self.last_time is not None:
            self.last_time += dt
        return dt

    def _init_state(self, z: np.ndarray) -> None:
        self.x[:] = 0.0
        self.x[:, 0] = z
        stds = self.initial_derivative_std
        if stds is None:  # derivative uncertainty implied by the noise: a fast start
            stds = tuple(self.measurement_noise / self.dt ** k * 10 for k in range(1, self.order + 1))
        self.P = np.diag([self.measurement_noise ** 2, *[s ** 2 for s in stds]])
        self.initialized = True

    def predict(self, time: float | None = None) -> np.ndarray:
        """Advance the state by one step (or to ``time``); returns the predicted positions (D,)."""
        dt = self._step_dt(time)
        if self.initialized:
            F, Q = self._model(dt)
            self.x = self.x @ F.T
            self.P = F @ self.P @ F.T + Q
        return self.x[:, 0].copy()

    def update(self, z: np.ndarray, time: float | None = None) -> np.ndarray:
        """Predict to this observation's time, then fuse the observation ``z`` (D,); returns positions."""
        z = np.asarray(z, dtype=np.float64).ravel()
        if not self.initialized:
            self._step_dt(time)
            self._init_state(z)
            return self.x[:, 0].copy()
        self.predict(time)
        return self._correct(z)

    def _correct(self, z: np.ndarray) -> np.ndarray:
        S = self.P[0, 0] + self.measurement_noise ** 2
        gain = self.P[:, 0] / S  # (order+1,), the same for every coordinate
        self.x += np.outer(z - self.x[:, 0], gain)
        self.P = self.P - np.outer(gain, self.P[0, :])
        self.P = 0.5 * (self.P + self.P.T)
        return self.x[:, 0].copy()


class LandmarkKalman(PolyKalman):
    """Constant-acceleration smoothing of the 68 (or any number of) 2D landmarks, in pixels.

    Defaults (σ_meas = 1.5 px, q = 5·10⁴ px²/s⁵) follow a ramp that starts from rest with at most
    ~0.75 frame of lag at 30 fps (none once settled) while cutting white detector jitter by about a
    third; see ``tests/solver/tracking/test_kalman.py``.
    """

    def __init__(self, n_landmarks: int = 68, process_noise: float = 5e4, measurement_noise: float = 1.5,
                 dt: float = 1 / 30) -> None:
        self.n_landmarks = int(n_landmarks)
        super().__init__(2 * self.n_landmarks, 2, process_noise, measurement_noise, dt)

    def update(self, points: np.ndarray, time: float | None = None) -> np.ndarray:  # type: ignore[override]
        """Fuse one frame's landmarks (n, 2); returns the filtered landmarks (n, 2)."""
        return super().update(np.asarray(points).reshape(-1), time).reshape(self.n_landmarks, 2)

    def predict(self, time: float | None = None) -> np.ndarray:  # type: ignore[override]
        """Predict only (a lost frame); returns the predicted landmarks (n, 2)."""
        return super().predict(time).reshape(self.n_landmarks, 2)


# ----------------------------------------------------------------------------- quaternions


class PoseKalman:
    """Head-pose smoothing: translation (constant acceleration) + rotation quaternion (constant velocity).

    The quaternion is filtered as 4 coordinates; each measurement is sign-aligned with the current
    estimate (q and −q are the same rotation) so the filter never averages across the double cover,
    and the output is renormalised. Translation noise is in scene units (cm for ICT), rotation
    noise in quaternion units (≈ half-radians).

    State: ``translation`` and ``rotation`` :class:`PolyKalman` filters (plain arrays).
    """

    def __init__(self, translation_process_noise: float = 5e3, translation_measurement_noise: float = 0.5,
                 rotation_process_noise: float = 2.0, rotation_measurement_noise: float = 0.01,
                 dt: float = 1 / 30) -> None:
        self.translation = PolyKalman(3, 2, translation_process_noise, translation_measurement_noise, dt)
        self.rotation = PolyKalman(4, 1, rotation_process_noise, rotation_measurement_noise, dt)

    @property
    def initialized(self) -> bool:
        return self.translation.initialized

    def reset(self) -> None:
        self.translation.reset()
        self.rotation.reset()

    def _quat_out(self) -> np.ndarray:
        q = self.rotation.x[:, 0]
        n = np.linalg.norm(q)
        return q / n if n > 0 else np.array([1.0, 0, 0, 0])

    def update(self, quaternion: np.ndarray, translation: np.ndarray,
               time: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Fuse a measured pose; returns the filtered ``(quaternion (4,) wxyz, translation (3,))``."""
        q = np.asarray(quaternion, dtype=np.float64).ravel()
        q = q / np.linalg.norm(q)
        if self.rotation.initialized:
            self.rotation.predict(time)
            if q @ self.rotation.x[:, 0] < 0:  # sign continuity across the double cover
                q = -q
            self.rotation._correct(q)
        else:
            self.rotation.update(q, time)
        # renormalise the position part and remove its radial velocity component
        x = self.rotation.x
        n = np.linalg.norm(x[:, 0])
        x[:, 0] /= n
        x[:, 1] -= x[:, 0] * (x[:, 0] @ x[:, 1])
        t = self.translation.update(translation, time)
        return self._quat_out(), t

    def predict(self, time: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Predict only (a lost frame)."""
        self.rotation.predict(time)
        if self.rotation.initialized:
            self.rotation.x[:, 0] /= np.linalg.norm(self.rotation.x[:, 0])
        t = self.translation.predict(time)
        return self._quat_out(), t


# ----------------------------------------------------------------------------- fixed-interval smoothing
def rts_smooth(values: np.ndarray, times: np.ndarray | None = None, observed: np.ndarray | None = None,
               order: int = 2, process_noise: float = 5e4, measurement_noise: float = 1.5,
               dt: float = 1 / 30) -> np.ndarray:
    """Zero-lag fixed-interval smoothing of a whole sequence: the :class:`PolyKalman` forward pass,
    then the Rauch–Tung–Striebel backward pass (Rauch, Tung & Striebel 1965).

    ``values`` (T, D) with rows where ``observed`` is False (default: rows with NaN) predicted
    through, not fused; ``times`` (T,) in s (default ``dt`` steps). Same motion model and noise as
    the causal filter, so the forward pass is exactly what :class:`PolyKalman` outputs online; the
    backward pass adds what later frames know, so a peak (a blink) is not delayed. Every coordinate
    shares one covariance (see :class:`PolyKalman`), so the cost is O(T·D·(order+1)) plus T tiny
    (order+1)² matrix products. Rows before the first observation stay NaN; rows after the last
    observation hold the filter's prediction only until callers mask them.

    >>> t = np.arange(40) / 30.0
    >>> z = np.where(np.abs(t - 0.66) < 0.05, 1.0, 0.0)[:, None]           # a 3-frame pulse
    >>> int(np.argmax(rts_smooth(z, t)[:, 0])), int(np.argmax(_causal(z, t)[:, 0]) > 20)
    (20, 1)
    """
    Z = np.asarray(values, dtype=np.float64)
    T, D = Z.shape
    obs = np.isfinite(Z).all(axis=1)
    if observed is not None:
        obs &= np.asarray(observed, bool)
    out = np.full((T, D), np.nan)
    if not obs.any():
        return out
    n, r2 = order + 1, float(measurement_noise) ** 2
    steps = np.full(max(T - 1, 0), float(dt))
    if times is not None:  # repeated or backwards time stamps: the nominal step (as PolyKalman does)
        d = np.diff(np.asarray(times, np.float64))
        steps = np.where(np.isfinite(d) & (d > 0), d, float(dt))
    models: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    first = int(np.argmax(obs))
    init = PolyKalman(D, order, process_noise, measurement_noise, dt)
    init._init_state(Z[first])                         # the causal filter's own initialisation
    x, P = init.x, init.P
    xf = np.empty((T, D, n))
    Pf, Pp, Fs = (np.zeros((T, n, n)) for _ in range(3))
    xf[first], Pf[first], Pp[first], Fs[first] = x, P, P, np.eye(n)
    # Forward: the filter. Python loops over frames with (n × n) and (D × n) products only: the
    # covariance is shared by all D coordinates, which is what makes this cheap.
    steady = None  # (step, predicted P, gain, filtered P) once the covariance has converged
    for k in range(first + 1, T):
        h = float(steps[k - 1])
        if h not in models:
            models[h] = (_transition(order, h), _process_noise(order, h, process_noise))
        F, Q = models[h]
        x = x @ F.T
        if steady is not None and steady[0] == h and obs[k]:
            _, Pk, g, P = steady               # converged: the same covariances every frame
            x += (Z[k] - x[:, 0])[:, None] * g
            Pp[k], Fs[k], xf[k], Pf[k] = Pk, F, x, P
            continue
        P_prev = P
        P = F @ P @ F.T + Q
        Pp[k], Fs[k] = P, F
        if obs[k]:
            g = P[:, 0] / (P[0, 0] + r2)
            Pk = P
            x = x + (Z[k] - x[:, 0])[:, None] * g
            P = P - g[:, None] * P[0]
            if np.abs(P - P_prev).max() <= 1e-9 * np.abs(P).max():
                steady = (h, Pk, g, P)
        else:
            steady = None
        xf[k], Pf[k] = x, P
    # Backward (RTS): x_s[k] = x_f[k] + C_k (x_s[k+1] − F x_f[k]),  C_k = P_f[k] Fᵀ P_p[k+1]⁻¹
    C = Pf[first:T - 1] @ Fs[first + 1:].transpose(0, 2, 1) @ np.linalg.inv(Pp[first + 1:])
    # x_s[k] = x_f[k] (I − Fᵀ Cᵀ) + x_s[k+1] Cᵀ in row form: both matrices precomputed per frame
    A = np.eye(n) - Fs[first + 1:].transpose(0, 2, 1) @ C.transpose(0, 2, 1)
    Ct = C.transpose(0, 2, 1)
    xs = xf[T - 1]
    out[T - 1] = xs[:, 0]
    for k in range(T - 2, first - 1, -1):
        j = k - first
        xs = xf[k] @ A[j] + xs @ Ct[j]
        out[k] = xs[:, 0]
    return out


def _causal(values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The causal filter's output over a sequence (for comparison with :func:`rts_smooth`)."""
    kf = PolyKalman(values.shape[1], 2, 5e4, 1.5)
    return np.array([kf.update(z, t) for z, t in zip(values, times)])


def rts_smooth_pose(quaternions: np.ndarray, translations: np.ndarray, times: np.ndarray | None = None,
                    observed: np.ndarray | None = None, filt: "PoseKalman | None" = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Zero-lag smoothing of a head-pose sequence with :class:`PoseKalman`'s motion models:
    quaternions (T, 4) wxyz sign-aligned to a continuous path first (q ≡ −q), smoothed and
    renormalised; translations (T, 3) smoothed as :func:`rts_smooth` does."""
    filt = filt or PoseKalman()
    Q = np.array(quaternions, dtype=np.float64)
    ok = np.isfinite(Q).all(1) & np.isfinite(np.asarray(translations, np.float64)).all(1)
    ok = ok if observed is None else ok & np.asarray(observed, bool)
    idx = np.flatnonzero(ok)
    if idx.size:  # each observed quaternion on the side of the previous observed one
        q = Q[idx] / np.linalg.norm(Q[idx], axis=1, keepdims=True)
        flips = np.r_[1.0, np.where(np.einsum("ij,ij->i", q[1:], q[:-1]) < 0, -1.0, 1.0)]
        Q[idx] = q * np.cumprod(flips)[:, None]
    r, t = filt.rotation, filt.translation
    qs = rts_smooth(Q, times, ok, r.order, r.process_noise, r.measurement_noise, r.dt)
    qs /= np.maximum(np.linalg.norm(qs, axis=1, keepdims=True), 1e-12)
    ts = rts_smooth(np.asarray(translations, np.float64), times, ok, t.order, t.process_noise,
                    t.measurement_noise, t.dt)
    return qs, ts
