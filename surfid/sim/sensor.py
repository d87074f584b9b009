"""The JR3 wrist sensor in simulation: true wrench, gravity, zeroing, noise, drift.

What the simulated sensor reports, in the right-handed frame S [N, N·m],
moments about S's origin (the conventions of :mod:`surfid.wrench.gravity`):

.. math::

    w = w_{contact} + w_{gravity}(q) - w_{gravity}(q_{reset}) + b(t) + e(t)

- ``w_contact``: the contact forces on the ball with their moments about S
  (:mod:`surfid.sim.physics`);
- ``w_gravity(q) = [m R^T g; cog x m R^T g]``: the payload (7 kg, COG 139 mm
  out on z_S) at its centre of gravity; the true payload may differ from the
  robot file's (calibration tests);
- ``w_gravity(q_reset)``: the reading at the reset pose, subtracted when the
  sensor was zeroed (thesis 3.4);
- ``b(t)``: a slow bias drift per component, starting at zero when the
  sensor is reset: an Ornstein-Uhlenbeck process (correlation time
  ``drift_time``) seen through the strain gauges' thermal lag (first order,
  time constant ``drift_smoothing``), so the offset wanders smoothly, like a
  temperature drift, rather than as a random walk from sample to sample;
  stationary standard deviation ``drift_*_sigma``;
- ``e(t)``: white noise per sample (``force_sigma``, ``moment_sigma``) at the
  sensor's output rate.

The result is clipped to the measuring range. The raw left-handed axes and
N·dm are applied by the log writers, not here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.robot.model import Payload, RobotModel


@dataclass(frozen=True, slots=True, kw_only=True)
class SensorNoise:
    """Noise of the simulated JR3 (defaults resemble the thesis' "very big" noise).

    Attributes
    ----------
    force_sigma : float
        White noise per force component and sample [N]. The default 0.7 N
        gives peaks of 2–3 N at 1 kHz; after the controller's 0.1 s filter
        about ±0.3 N remain (the thesis saw ±0.7 N around 4 N, which also
        holds the control error).
    moment_sigma : float
        White noise per moment component [N·m].
    drift_force_sigma, drift_moment_sigma : float
        Stationary standard deviation of the bias drift [N], [N·m].
    drift_time : float
        Correlation time of the drift's driving process [s].
    drift_smoothing : float
        Time constant of the thermal lag the drift is seen through [s]; over
        times much shorter the offset changes about linearly, over longer ones
        (but shorter than ``drift_time``) like a random walk with
        ``sigma * sqrt(2 t / drift_time)``. 0: no lag (a plain
        Ornstein-Uhlenbeck offset, rough from sample to sample).
    """

    force_sigma: float = 0.7
    moment_sigma: float = 0.02
    drift_force_sigma: float = 0.5
    drift_moment_sigma: float = 0.02
    drift_time: float = 300.0
    drift_smoothing: float = 30.0

    def __post_init__(self) -> None:
        for name in ("force_sigma", "moment_sigma", "drift_force_sigma", "drift_moment_sigma"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a non-negative number, got {v!r}")
            object.__setattr__(self, name, v)
        if not float(self.drift_time) > 0:
            raise ValueError(
                f"drift_time: expected a positive number [s], got {self.drift_time!r}")
        object.__setattr__(self, "drift_time", float(self.drift_time))
        smooth = float(self.drift_smoothing)
        if not (math.isfinite(smooth) and smooth >= 0):
            raise ValueError(f"drift_smoothing: expected a non-negative number [s], "
                             f"got {self.drift_smoothing!r}")
        object.__setattr__(self, "drift_smoothing", smooth)

    @classmethod
    def none(cls) -> SensorNoise:
        """A noise-free sensor."""
        return cls(force_sigma=0.0, moment_sigma=0.0, drift_force_sigma=0.0,
                   drift_moment_sigma=0.0)

    def drift_covariance(self, times: ArrayLike, dt: float = 1e-3,
                         sigma: float | None = None) -> NDArray[np.float64]:
        """Covariance [N²] of one force component of the drift ``b(t)`` at ``times``.

        Exact for the process :class:`NoiseStream` draws at the sensor
        period ``dt``: an Ornstein-Uhlenbeck state ``x_k = phi x_{k-1} + u_k``
        (``phi = exp(-dt / drift_time)``) seen through the lag
        ``y_k = psi y_{k-1} + (1 - psi) x_k`` (``psi = exp(-dt /
        drift_smoothing)``), both zero at the reset (t = 0, sample 0), with
        the innovation scaled as the stream scales it. The state covariance
        is propagated sample by sample; between two times the cross
        covariance is ``M^(k_b - k_a) P(k_a)`` (M the 2 x 2 transition).
        Used by the small-cap Cramér-Rao bound as the prior of the drift
        (``benchmarks/bench_smallcap.py``).

        Parameters
        ----------
        times : array-like, shape (m,)
            [s] since the reset, non-negative.
        dt : float
            Sensor period [s] (1 ms for the 1 kHz JR3).
        sigma : float, optional
            Stationary standard deviation [N]; default ``drift_force_sigma``.

        Returns
        -------
        ndarray, shape (m, m)
        """
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        sig = self.drift_force_sigma if sigma is None else float(sigma)
        phi = math.exp(-dt / self.drift_time)
        psi = math.exp(-dt / self.drift_smoothing) if self.drift_smoothing > 0 else 0.0
        tau, lag = self.drift_time, self.drift_smoothing
        isig = sig * math.sqrt(1.0 - phi * phi) * math.sqrt((tau + lag) / tau)
        m_tr = np.array([[phi, 0.0], [(1.0 - psi) * phi, psi]])
        g = np.array([1.0, 1.0 - psi]) * isig
        q = np.outer(g, g)
        steps = np.maximum(np.round(t / dt).astype(np.int64), 0)
        order = np.argsort(steps)
        pstate = np.zeros((len(t), 2, 2))
        p = np.zeros((2, 2))
        k = 0  # sample 0: zero state (the innovation of sample 0 is zero)
        for i in order:
            while k < steps[i]:
                p = m_tr @ p @ m_tr.T + q
                k += 1
            pstate[i] = p
        out = np.zeros((len(t), len(t)))
        for a in range(len(t)):
            for b in range(len(t)):
                if steps[b] >= steps[a]:
                    c = np.linalg.matrix_power(m_tr, int(steps[b] - steps[a])) @ pstate[a]
                    out[a, b] = out[b, a] = c[1, 1]
        return out

    def to_dict(self) -> dict[str, float]:
        """JSON-ready SI values."""
        return {name: getattr(self, name) for name in self.__slots__}


def draw_noise(noise: SensorNoise, n: int, dt: float, rng: np.random.Generator):
    """White noise and bias drift for ``n`` samples ``dt`` apart.

    Two child generators are spawned from ``rng`` (white, drift), so the
    first samples do not depend on ``n``.

    Returns
    -------
    white : ndarray, shape (n, 6)
    drift : ndarray, shape (n, 6)
        [N, N·m]; ``drift[0] = 0`` (freshly zeroed sensor).

    Examples
    --------
    >>> white, drift = draw_noise(SensorNoise(), 1000, 1e-3, np.random.default_rng(1))
    >>> white.shape, bool(np.all(drift[0] == 0))
    ((1000, 6), True)
    """
    return NoiseStream(noise, dt, rng).next_arrays(n)


class NoiseStream:
    """White noise plus drift drawn in chunks, identical to one long :func:`draw_noise`.

    Parameters
    ----------
    noise : SensorNoise
    dt : float
        Sample spacing [s].
    rng : numpy.random.Generator
    chunk : int
        Samples per chunk.
    """

    def __init__(self, noise: SensorNoise, dt: float, rng: np.random.Generator,
                 chunk: int = 20000) -> None:
        self.white_rng, self.drift_rng = rng.spawn(2)
        self.sig = np.array([noise.force_sigma] * 3 + [noise.moment_sigma] * 3)
        dsig = np.array([noise.drift_force_sigma] * 3 + [noise.drift_moment_sigma] * 3)
        self.phi = math.exp(-dt / noise.drift_time)
        tau, lag = noise.drift_time, noise.drift_smoothing
        # the lag lowers the stationary variance by tau / (tau + lag) (continuous
        # time); the driving process is scaled up by the inverse
        self.psi = math.exp(-dt / lag) if lag > 0 else 0.0
        self.isig = dsig * math.sqrt(1.0 - self.phi * self.phi) * math.sqrt((tau + lag) / tau)
        self.state = np.zeros(6)
        self.lag_state = np.zeros(6)
        self.first = True
        self.chunk = chunk
        self.drifts: list[NDArray[np.float64]] = []

    def next_chunk(self) -> list[tuple[float, ...]]:
        """The next ``chunk`` samples of white + drift, as 6-tuples [N, N·m]."""
        white, drift = self.next_arrays(self.chunk)
        self.drifts.append(drift)
        return [tuple(r) for r in (white + drift).tolist()]

    def drift_history(self, n: int) -> NDArray[np.float64]:
        """The drift of the first ``n`` samples handed out by :meth:`next_chunk`, (n, 6)."""
        if not self.drifts:
            return np.zeros((n, 6))
        return np.concatenate(self.drifts)[:n]

    def next_arrays(self, n: int):
        """The next ``n`` samples as arrays ``(white, drift)``, each (n, 6)."""
        from scipy.signal import lfilter

        white = self.white_rng.standard_normal((n, 6)) * self.sig
        innov = self.drift_rng.standard_normal((n, 6)) * self.isig
        if self.first:
            innov[0] = 0.0
            self.first = False
        ou, _ = lfilter([1.0], [1.0, -self.phi], innov, axis=0,
                        zi=(self.phi * self.state)[None, :])
        self.state = ou[-1].copy()
        if self.psi == 0.0:
            return white, ou
        # first-order lag y[k] = psi y[k-1] + (1 - psi) x[k], from y = 0 at the reset
        drift, _ = lfilter([1.0 - self.psi], [1.0, -self.psi], ou, axis=0,
                           zi=(self.psi * self.lag_state)[None, :])
        self.lag_state = drift[-1].copy()
        return white, drift


class SensorModel:
    """Scalar per-sample sensor model (see the module docstring).

    Parameters
    ----------
    robot : RobotModel
        Sensor range and reset pose.
    payload : Payload
        The true payload.
    reset_rotation_row3 : 3 floats
        Third row of R_S at the reset pose (base z in S's axes).
    """

    def __init__(self, robot: RobotModel, payload: Payload, reset_rotation_row3) -> None:
        self.mg = payload.mass * payload.gravity
        self.cog = tuple(float(v) for v in payload.cog)
        self.reset = self.gravity(*reset_rotation_row3)
        self.force_range = robot.sensor.force_range
        self.moment_range = 0.1 * robot.sensor.force_range

    def gravity(self, r20: float, r21: float, r22: float):
        """Payload wrench in S from the third row of R_S, as a 6-tuple."""
        fx, fy, fz = -self.mg * r20, -self.mg * r21, -self.mg * r22
        cx, cy, cz = self.cog
        return (fx, fy, fz, cy * fz - cz * fy, cz * fx - cx * fz, cx * fy - cy * fx)

    def true_reading(self, contact_s, r20: float, r21: float, r22: float):
        """Noise-free reading: contact + gravity - reset (6-tuple, S)."""
        g = self.gravity(r20, r21, r22)
        rs = self.reset
        return (contact_s[0] + g[0] - rs[0], contact_s[1] + g[1] - rs[1],
                contact_s[2] + g[2] - rs[2], contact_s[3] + g[3] - rs[3],
                contact_s[4] + g[4] - rs[4], contact_s[5] + g[5] - rs[5])

    def clip(self, w):
        """Clip to the measuring range (forces to ±range, moments to ±0.1 m × range)."""
        fr, mr = self.force_range, self.moment_range
        if (-fr < w[0] < fr and -fr < w[1] < fr and -fr < w[2] < fr and -mr < w[3] < mr
                and -mr < w[4] < mr and -mr < w[5] < mr):
            return w
        return tuple(min(max(w[i], -fr), fr) if i < 3 else min(max(w[i], -mr), mr)
                     for i in range(6))


def sensor_readings(
    robot: RobotModel,
    q: ArrayLike,
    contact_sensor: ArrayLike,
    payload: Payload | None = None,
) -> NDArray[np.float64]:
    """Vectorised noise-free reading: contact + gravity(q) - gravity(reset), in S.

    Same as the loop's :class:`SensorModel` (without clipping), written with
    :mod:`surfid.wrench.gravity`; used to check the loop and for offline studies.

    Parameters
    ----------
    q : array-like, shape (..., 6)
        Joint angles [rad].
    contact_sensor : array-like, shape (..., 6)
        Contact wrench in S [N, N·m].
    payload : Payload, optional
        True payload (default: the robot file's).

    Returns
    -------
    ndarray, shape (..., 6)
    """
    from surfid.wrench.gravity import gravity_wrench, reset_wrench

    return (np.asarray(contact_sensor, dtype=np.float64) + gravity_wrench(robot, q, payload)
            - reset_wrench(robot, payload))


__all__ = ["NoiseStream", "SensorModel", "SensorNoise", "draw_noise", "sensor_readings"]
