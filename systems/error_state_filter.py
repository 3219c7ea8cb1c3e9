"""Error-state Kalman filter of the whole state from the IMU and the odometry's relative
poses (the "filtering strategies ... for the whole state" of the paper's Sec. VIII, in
place of the 1-euro filter and eqs. 10-13 of Sec. IV).

Nominal state, in N (North-East-Down, z along gravity; the yaw of its x axis is the
filter's start): the position p and velocity v of O_Q, the attitude R = R_Q^N, the
accelerometer bias b_a and the gyro bias b_g. The error state (15) is
dx = (dp, dv, dtheta, db_a, db_g) with R = R_hat Exp(dtheta) (dtheta in Q).

Propagation at the IMU rate with each sample (a_m, omega_m) held over its interval dT
(Sola, "Quaternion kinematics for the error-state Kalman filter", 2017, Sec. 5.4;
NED, so gravity is +g z_N):

    a = R (a_m - b_a) + g z_N,   p <- p + v dT + a dT^2 / 2,   v <- v + a dT,
    R <- R Exp((omega_m - b_g) dT),

    Phi = I + dT [dp/dv: I; dv/dtheta: -R [a_m - b_a]x; dv/db_a: -R; dtheta/db_g: -I]
    with dtheta/dtheta = Exp((omega_m - b_g) dT)^T, and Q the samples' white noise
    (sigma_a dT)^2, (sigma_g dT)^2 on dv, dtheta and the biases' random walks.

Measurement: the odometry's alignment of frame k to its reference r, T_{C_k C_r}
(points of C_r in C_k), with the camera's pose T_N^C = T_N^Q T_Q^C on the onboard
calibration R_C^Q, ^Q p_C:

    R_{C_k C_r} = (R_k R_QC)^T R_r R_QC,
    p_{C_k C_r} = (R_k R_QC)^T (p_r + R_r p_QC - p_k - R_k p_QC).

The residual y = (p_meas - p_pred, Log(R_pred^T R_meas)) involves the states at two
capture times. At the reference's capture time the position and attitude are cloned
(stochastic cloning, Roumeliotis and Burdick, ICRA 2002), the augmented covariance
propagated to the frame's capture time, updated there, and the clone dropped. Its
Jacobian in the 12 errors of both poses is taken by central differences.

Latency. A result arrives after the frame's processing and link delay
(``systems/frame_pipeline.py``). The filter keeps a lagged copy of itself at the
capture time of the last measurement and the IMU samples since: a measurement is
applied to the lagged copy (propagated to its reference and frame capture times), and
the result re-propagated over the buffered samples to now. The lagged copy trails at
most ``max_delay_s``: older samples are folded into it, a measurement whose reference is
older than the lagged copy is skipped and counted.

A measurement whose squared Mahalanobis distance y^T S^-1 y exceeds ``gate_chi2`` is
rejected and counted (a wrong alignment is no measurement). Several rejected in a row
say the filter is wrong instead (a shock the IMU did not sample): it relocks, applying
the measurement again with the velocity's covariance reset. Between measurements the
filter runs on the IMU alone, its covariance growing, and ``sigma_v`` (the largest
1-sigma velocity error, sqrt of the largest eigenvalue of P_vv) says so.
"""

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from systems.frames import R_HQ, R_z, so3_exp, so3_log
from systems.imu_preintegration import GRAVITY
from systems.one_euro_filter import project_to_rotation
from systems.scalar_math import require_finite_numbers

#: the error state's blocks
DP, DV, DTHETA, DBA, DBG = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
N_ERROR = 15
#: the pose's (dp, dtheta) rows in the error state (what the clone copies)
POSE_ROWS = np.r_[0:3, 6:9]
#: the relative_motion input: (t_r, t_k capture times, p (3), Log R (3) of T_{C_k C_r},
#: aligned by depth alone); t_k < 0 before any
MOTION_SIZE = 9
#: chi-square, 6 degrees of freedom, p = 0.999
CHI2_6_999 = 22.46


@dataclass
class ErrorStateFilterParams:
    """Noise model and gates of the error-state filter (module docstring)."""

    sigma_translation_m: float = 0.0015
    """1-sigma error of each component of a frame pair's translation [m] (the odometry
    bench: per-pair median 0.3-0.4 mm, the in-loop pairs larger)."""
    sigma_rotation_rad: float = 0.0015
    """1-sigma error of each component of a frame pair's rotation [rad]."""
    depth_only_scale: float = 3.0
    """A pair aligned by depth alone (no texture) has this many times both sigmas."""
    accel_bias_walk: float = 0.002
    """Random walk of the accelerometer bias [m/s^2 / sqrt(s)]."""
    gyro_bias_walk: float = 0.0002
    """Random walk of the gyro bias [rad/s / sqrt(s)]."""
    initial_sigma_velocity_mps: float = 0.05
    """P_0: 1-sigma of each velocity component at the start (at rest) [m/s]."""
    initial_sigma_attitude_rad: float = 0.035
    """P_0: of each attitude error component [rad] (roll and pitch from gravity, 2 deg)."""
    initial_sigma_accel_bias_mps2: float = 0.1
    """P_0: of each accelerometer bias component [m/s^2] (10 mg: the LIS344ALH's zero-g
    offset after calibration is 5-8 mg)."""
    initial_sigma_gyro_bias_radps: float = 0.01
    """P_0: of each gyro bias component [rad/s] (0.6 deg/s; the ADXRS610's null offset
    after calibration is 0.3-0.5 deg/s)."""
    gate_chi2: float = CHI2_6_999
    """Gate on the squared Mahalanobis distance of a relative pose (6 degrees of freedom)."""
    max_delay_s: float = 0.5
    """The lagged copy trails now by at most this [s]: a measurement with an older
    reference is skipped."""
    relock_after_rejections: int = 3
    """After this many rejections in a row the filter, not the odometry, is taken to be
    wrong (an unsampled shock, e.g. a touch-down: the IMU at 500 Hz and +-2 g misses
    it): the velocity's covariance at the reference is reset to
    ``relock_sigma_velocity_mps`` and the measurement applied again."""
    relock_sigma_velocity_mps: float = 1.0
    """The velocity's 1-sigma at a relock [m/s] (a filter further off than about 4.5 of
    it per frame interval stays rejected: its sigma_v then says so)."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        section = "velocity_source.error_state_filter"
        names = [name for name in self.__dataclass_fields__]
        require_finite_numbers(section, self, names)
        for name in names:
            if getattr(self, name) <= 0:
                raise ValueError(f"{section}.{name} must be positive, got {getattr(self, name)!r}")
        if not isinstance(self.relock_after_rejections, int):
            raise ValueError(f"{section}.relock_after_rejections must be an integer, "
                             f"got {self.relock_after_rejections!r}")

    def relocked(self, P: np.ndarray) -> np.ndarray:
        """``P`` with the velocity's error uncorrelated and ``relock_sigma_velocity_mps``."""
        P = P.copy()
        P[DV, :] = 0.0
        P[:, DV] = 0.0
        P[DV, DV] = np.eye(3) * self.relock_sigma_velocity_mps ** 2
        return P

    def initial_covariance(self) -> np.ndarray:
        """P_0: position known (the start defines N), the rest from the initial sigmas."""
        sigmas = np.concatenate([np.zeros(3), np.full(3, self.initial_sigma_velocity_mps),
                                 np.full(3, self.initial_sigma_attitude_rad),
                                 np.full(3, self.initial_sigma_accel_bias_mps2),
                                 np.full(3, self.initial_sigma_gyro_bias_radps)])
        return np.diag(sigmas ** 2)

    def motion_noise_std(self, by_depth: bool) -> np.ndarray:
        """The sigmas of a relative pose's (translation, rotation) residual."""
        scale = self.depth_only_scale if by_depth else 1.0
        return scale * np.repeat([self.sigma_translation_m, self.sigma_rotation_rad], 3)


@dataclass(frozen=True)
class ImuSpec:
    """What the filter knows of the IMU: its white noise per sample (``imu``: the
    sensors' noise with the assumed rotor vibration), its sample period and its ranges
    (a sample outside them cannot come from the sensor)."""

    accel_std_mps2: float
    gyro_std_radps: float
    period_s: float
    accel_range_mps2: float = math.inf
    gyro_range_radps: float = math.inf

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ValueError(f"ErrorStateFilter: the IMU period must be positive, got {self.period_s!r}")
        for name in ("accel_std_mps2", "gyro_std_radps", "accel_range_mps2", "gyro_range_radps"):
            value = getattr(self, name)
            if not value >= 0:
                raise ValueError(f"ErrorStateFilter: the IMU's {name} must be >= 0, got {value!r}")

    def plausible(self, sample: np.ndarray) -> bool:
        """The sample (a_m, omega_m) is finite and within the sensors' ranges."""
        return bool(np.all(np.isfinite(sample)) and np.all(np.abs(sample[0:3]) <= self.accel_range_mps2)
                    and np.all(np.abs(sample[3:6]) <= self.gyro_range_radps))


def initial_attitude(a_m: np.ndarray) -> np.ndarray:
    """R_Q^N at rest from the specific force a_m = -R^T g z_N: roll and pitch from it,
    yaw 0 (N starts along the vehicle's heading), so R_Q^N = R_Q^H (Sec. II)."""
    phi = np.arctan2(-a_m[1], -a_m[2])
    theta = np.arctan2(a_m[0], np.hypot(a_m[1], a_m[2]))
    return R_HQ(phi, theta)


def noise_rates(params: ErrorStateFilterParams, imu: ImuSpec) -> np.ndarray:
    """The diagonal of Q per second of the error state: the samples' white noise sigma
    per sample of length T has variance sigma^2 T^2 per sample, sigma^2 T per second;
    the biases' walks theirs squared."""
    return np.repeat([0.0, imu.accel_std_mps2 ** 2 * imu.period_s, imu.gyro_std_radps ** 2 * imu.period_s,
                      params.accel_bias_walk ** 2, params.gyro_bias_walk ** 2], 3)


def _rotation_step(wx: float, wy: float, wz: float) -> np.ndarray:
    """Exp(w) for floats (Rodrigues, ``frames.so3_exp`` written out for the IMU rate)."""
    t2 = wx * wx + wy * wy + wz * wz
    if t2 < 1e-8:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    return np.array([[1.0 - b * (wy * wy + wz * wz), b * wx * wy - a * wz, b * wx * wz + a * wy],
                     [b * wx * wy + a * wz, 1.0 - b * (wx * wx + wz * wz), b * wy * wz - a * wx],
                     [b * wx * wz - a * wy, b * wy * wz + a * wx, 1.0 - b * (wx * wx + wy * wy)]])


_IDENTITY = {n: np.eye(n) for n in (N_ERROR, N_ERROR + 6)}
_DIAGONAL = np.arange(N_ERROR)


def propagate(x: np.ndarray, P: np.ndarray, a_m, omega_m, dT: float,
              q_rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, P) after ``dT`` with the sample (a_m, omega_m) (module docstring). ``x`` is the
    nominal vector (p, v, R row by row, b_a, b_g); ``P`` the 15x15 covariance or, with a
    clone appended, the augmented one (the clone does not move); ``q_rate``: the
    diagonal of Q per second (``noise_rates``)."""
    R = x[6:15].reshape(3, 3)
    f = np.asarray(a_m, dtype=float) - x[15:18]
    a = R @ f
    a[2] += GRAVITY
    w = (np.asarray(omega_m, dtype=float) - x[18:21]) * dT
    R_step = _rotation_step(w[0], w[1], w[2])
    x_next = x.copy()
    x_next[0:3] += x[3:6] * dT + 0.5 * dT * dT * a
    x_next[3:6] += a * dT
    x_next[6:15] = (R @ R_step).ravel()
    Phi = _IDENTITY[P.shape[0]].copy()
    Phi[0, 3] = Phi[1, 4] = Phi[2, 5] = dT
    f_x = np.array([[0.0, -f[2], f[1]], [f[2], 0.0, -f[0]], [-f[1], f[0], 0.0]])
    Phi[DV, DTHETA] = -(R @ f_x) * dT
    Phi[DV, DBA] = -R * dT
    Phi[DTHETA, DTHETA] = R_step.T
    Phi[6, 12] = Phi[7, 13] = Phi[8, 14] = -dT
    P_next = Phi @ P @ Phi.T
    P_next[_DIAGONAL, _DIAGONAL] += q_rate * dT
    return x_next, P_next


def camera_motion(x_r: np.ndarray, x_k: np.ndarray, R_QC: np.ndarray, p_QC: np.ndarray):
    """(R, p) of T_{C_k C_r} predicted from the poses in ``x_r`` and ``x_k`` (the first 15
    entries of a nominal vector: p, v, R)."""
    R_r, R_k = x_r[6:15].reshape(3, 3), x_k[6:15].reshape(3, 3)
    R_NCr, R_NCk = R_r @ R_QC, R_k @ R_QC
    p_NCr, p_NCk = x_r[0:3] + R_r @ p_QC, x_k[0:3] + R_k @ p_QC
    return R_NCk.T @ R_NCr, R_NCk.T @ (p_NCr - p_NCk)


def motion_residual(x_r, x_k, R_meas, p_meas, R_QC, p_QC) -> np.ndarray:
    """y = (p_meas - p_pred, Log(R_pred^T R_meas)) (module docstring)."""
    R_pred, p_pred = camera_motion(x_r, x_k, R_QC, p_QC)
    return np.concatenate([p_meas - p_pred, so3_log(R_pred.T @ R_meas)])


def _perturbed(x: np.ndarray, d_p: np.ndarray, d_theta: np.ndarray) -> np.ndarray:
    out = x.copy()
    out[0:3] += d_p
    out[6:15] = (x[6:15].reshape(3, 3) @ so3_exp(d_theta)).ravel()
    return out


def motion_jacobian(x_r, x_k, R_meas, p_meas, R_QC, p_QC, step: float = 1e-6) -> np.ndarray:
    """dy/d(dp_r, dtheta_r, dp_k, dtheta_k), 6x12, by central differences."""
    J = np.empty((6, 12))
    for col in range(12):
        e = np.zeros(12)
        e[col] = step
        ys = []
        for sign in (1.0, -1.0):
            d = sign * e
            ys.append(motion_residual(_perturbed(x_r, d[0:3], d[3:6]), _perturbed(x_k, d[6:9], d[9:12]),
                                      R_meas, p_meas, R_QC, p_QC))
        J[:, col] = (ys[0] - ys[1]) / (2 * step)
    return J


def inject(x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """The nominal state corrected by the error estimate ``dx`` (15), its attitude
    projected back onto SO(3) (the 500 Hz products' rounding)."""
    out = _perturbed(x, dx[DP], dx[DTHETA])
    out[6:15] = project_to_rotation(out[6:15].reshape(3, 3), tolerance=1e-3).ravel()
    out[3:6] += dx[DV]
    out[15:18] += dx[DBA]
    out[18:21] += dx[DBG]
    return out


def motion_update(x_r: np.ndarray, x_k: np.ndarray, P_aug: np.ndarray, R_meas: np.ndarray,
                  p_meas: np.ndarray, noise_std: np.ndarray, gate_chi2: float, R_QC, p_QC):
    """(x_k, P (15x15), accepted, chi2) after the relative pose (R_meas, p_meas) of the
    frame at x_k to its reference at x_r; ``P_aug`` (21x21) is the covariance of x_k's
    error with the clone of x_r's (dp, dtheta) appended; ``noise_std`` (6) the
    measurement's sigmas. Joseph form."""
    y = motion_residual(x_r, x_k, R_meas, p_meas, R_QC, p_QC)
    J = motion_jacobian(x_r, x_k, R_meas, p_meas, R_QC, p_QC)
    H = np.zeros((6, N_ERROR + 6))
    H[:, N_ERROR:] = -J[:, 0:6]  # the clone (dp_r, dtheta_r)
    H[:, POSE_ROWS] = -J[:, 6:12]  # the frame's (dp_k, dtheta_k)
    S = H @ P_aug @ H.T + np.diag(noise_std ** 2)
    S_inv_y = np.linalg.solve(S, y)
    chi2 = float(y @ S_inv_y)
    if not (np.isfinite(chi2) and chi2 <= gate_chi2):
        return x_k, P_aug[:N_ERROR, :N_ERROR], False, chi2
    K = np.linalg.solve(S, H @ P_aug).T
    I_KH = np.eye(N_ERROR + 6) - K @ H
    P = I_KH @ P_aug @ I_KH.T + K @ np.diag(noise_std ** 2) @ K.T
    return inject(x_k, (K @ y)[:N_ERROR]), 0.5 * (P + P.T)[:N_ERROR, :N_ERROR], True, chi2


def with_clone(P: np.ndarray) -> np.ndarray:
    """The 21x21 covariance of the error state and a clone of its (dp, dtheta)."""
    J = np.zeros((6, N_ERROR))
    J[np.arange(6), POSE_ROWS] = 1.0
    top = np.hstack([P, P @ J.T])
    return np.vstack([top, np.hstack([J @ P, J @ P @ J.T])])


def propagate_over(x: np.ndarray, P: np.ndarray, t0: float, t1: float, samples: np.ndarray,
                   period_s: float, q_rate: np.ndarray):
    """(x, P) propagated from ``t0`` to ``t1`` over the buffered ``samples`` (rows
    (t_end, a_m, omega_m), each held over (t_end - T, t_end])."""
    for row in samples:
        start, end = max(t0, row[0] - period_s), min(t1, row[0])
        if end - start > 1e-12:
            x, P = propagate(x, P, row[1:4], row[4:7], end - start, q_rate)
    return x, P


def _reads_gravity(a_m: np.ndarray) -> bool:
    """|a_m| within g/2 of g (each component checked first: no overflow)."""
    return bool(np.all(np.abs(a_m) < 2 * GRAVITY) and abs(np.linalg.norm(a_m) - GRAVITY) < 0.5 * GRAVITY)


#: layout of the filter's state vector: flags, times and counters, the last plausible
#: IMU sample, the lagged and current (nominal, covariance), then the buffered samples
_X, _P = 21, N_ERROR * N_ERROR
(_STARTED, _T_LAG, _T_LAST_MOTION, _T_ACCEPTED, _ACCEPTED, _REJECTED, _SKIPPED, _HELD, _RELOCKS,
 _RESTARTS, _IN_A_ROW, _COUNT) = range(12)
_LAST_SAMPLE = slice(12, 18)
_LAG_X = slice(18, 18 + _X)
_LAG_P = slice(_LAG_X.stop, _LAG_X.stop + _P)
_CUR_X = slice(_LAG_P.stop, _LAG_P.stop + _X)
_CUR_P = slice(_CUR_X.stop, _CUR_X.stop + _P)
_BUFFER = _CUR_P.stop
_ROW = 7
#: the ``health`` output
HEALTH = ("time_since_accepted", "accepted", "rejected", "skipped", "imu_held", "relocks", "restarts")


class ErrorStateFilter(LeafSystem):
    """^H v_hat_Q and sigma_v from the IMU and the odometry's relative poses (module
    docstring), updated at the IMU rate.

    .. pydrake_system::

        name: ErrorStateFilter
        input_ports:
        - a_m
        - omega_m
        - relative_motion
        output_ports:
        - v_hat
        - sigma_v
        - health
        - biases

    ``a_m`` [m/s^2], ``omega_m`` [rad/s]: the IMU's samples in Q; ``relative_motion``:
    the odometry's latest alignment (``RgbdOdometry`` output of that name: capture
    times t_r, t_k [s], p [m] and Log R [rad] of T_{C_k C_r}, 1 when aligned by depth
    alone). Outputs, from the state: ``v_hat`` [m/s, H: the velocity in N turned by the
    filter's yaw]; ``sigma_v`` [m/s]; ``health`` (``HEALTH``): the time since the capture
    of the last accepted measurement [s], the measurements accepted, rejected by the
    gate, and skipped (a reference older than the lagged copy, or times out of order),
    the IMU samples held, the relocks and the restarts; ``biases``: (b_a [m/s^2], b_g
    [rad/s]) in Q.

    Bad input: an IMU sample that is not finite or outside the sensors' ranges is
    replaced by the last plausible one (counted as held). The filter starts at the first
    plausible sample that reads gravity (|a_m| within g/2 of g: at rest; the IMU's
    output is 0 before its first sample), level from it; until then v_hat is 0 and
    sigma_v infinite (untrusted). Should its state ever stop being finite, it restarts
    the same way (counted) instead of publishing NaN.
    """

    def __init__(self, params: ErrorStateFilterParams, imu: ImuSpec, R_QC: np.ndarray, p_QC: np.ndarray):
        super().__init__()
        params.validate()
        imu.validate()
        self.params, self._imu = params, imu
        self._q_rate = noise_rates(params, imu)
        self._R_QC, self._p_QC = np.asarray(R_QC, dtype=float), np.asarray(p_QC, dtype=float)
        self._rows = int(np.ceil(params.max_delay_s / imu.period_s))
        self._a_m = self.DeclareVectorInputPort("a_m", 3)
        self._omega_m = self.DeclareVectorInputPort("omega_m", 3)
        motion = np.zeros(MOTION_SIZE)
        motion[0:2] = -1.0
        self._motion = self.DeclareVectorInputPort("relative_motion", BasicVector(motion))
        self._state = self.DeclareDiscreteState(_BUFFER + self._rows * _ROW)
        self._v_hat = self.DeclareDiscreteState(3)
        self._sigma_v = self.DeclareDiscreteState([np.inf])
        self._health = self.DeclareDiscreteState(len(HEALTH))
        self._biases = self.DeclareDiscreteState(6)
        for name, group in (("v_hat", self._v_hat), ("sigma_v", self._sigma_v), ("health", self._health),
                            ("biases", self._biases)):
            self.DeclareStateOutputPort(name, group)
        self.DeclarePeriodicDiscreteUpdateEvent(imu.period_s, 0.0, self._update)

    def _update(self, context, discrete_state):
        s = context.get_discrete_state(self._state).get_value().copy()
        t = context.get_time()
        sample = np.concatenate([self._a_m.Eval(context), self._omega_m.Eval(context)])
        if not s[_STARTED]:
            if self._imu.plausible(sample) and _reads_gravity(sample[0:3]):
                self._start(s, t, sample)
        else:
            self._step(s, t, sample)
            self._measure(s, t, self._motion.Eval(context))
            if not np.all(np.isfinite(s[_LAG_X.start:_CUR_P.stop])):
                s[_STARTED], s[_COUNT] = 0.0, 0.0
                s[_RESTARTS] += 1
        discrete_state.get_mutable_vector(self._state).SetFromVector(s)
        self._publish(s, t, discrete_state)

    def _start(self, s: np.ndarray, t: float, sample: np.ndarray) -> None:
        x = np.zeros(_X)
        x[6:15] = initial_attitude(sample[0:3]).ravel()
        P = self.params.initial_covariance().ravel()
        s[_STARTED], s[_T_LAG], s[_T_LAST_MOTION], s[_T_ACCEPTED], s[_IN_A_ROW], s[_COUNT] = 1.0, t, -1.0, t, 0, 0
        s[_LAST_SAMPLE], s[_LAG_X], s[_CUR_X], s[_LAG_P], s[_CUR_P] = sample, x, x, P, P

    def _samples(self, s: np.ndarray) -> np.ndarray:
        return s[_BUFFER:_BUFFER + int(s[_COUNT]) * _ROW].reshape(-1, _ROW)

    def _step(self, s: np.ndarray, t: float, sample: np.ndarray) -> None:
        """Propagates the current state over the sample just held; buffers the sample."""
        if self._imu.plausible(sample):
            s[_LAST_SAMPLE] = sample
        else:
            s[_HELD] += 1
            sample = s[_LAST_SAMPLE].copy()
        T = self._imu.period_s
        x, P = propagate(s[_CUR_X], s[_CUR_P].reshape(N_ERROR, N_ERROR), sample[0:3], sample[3:6], T,
                         self._q_rate)
        s[_CUR_X], s[_CUR_P] = x, P.ravel()
        rows = np.vstack([self._samples(s), np.concatenate([[t], sample])])
        if len(rows) > self._rows:  # fold the oldest into the lagged copy
            x, P = propagate_over(s[_LAG_X], s[_LAG_P].reshape(N_ERROR, N_ERROR), s[_T_LAG], rows[0, 0],
                                  rows[:1], T, self._q_rate)
            s[_LAG_X], s[_LAG_P], s[_T_LAG] = x, P.ravel(), rows[0, 0]
            rows = rows[1:]
        self._set_samples(s, rows)

    def _set_samples(self, s: np.ndarray, rows: np.ndarray) -> None:
        s[_COUNT] = len(rows)
        s[_BUFFER:_BUFFER + rows.size] = rows.ravel()

    def _measure(self, s: np.ndarray, t: float, motion: np.ndarray) -> None:
        """Applies a new relative pose at its capture times and re-propagates to ``t``."""
        t_r, t_k = motion[0], motion[1]
        if not (t_k > s[_T_LAST_MOTION] + 1e-9 and np.all(np.isfinite(motion))):
            return
        s[_T_LAST_MOTION] = t_k
        if t_r < s[_T_LAG] - 1e-9 or not t_r < t_k <= t + 1e-9:
            s[_SKIPPED] += 1
            return
        p, T = self.params, self._imu.period_s
        samples = self._samples(s)
        x_r, P_r = propagate_over(s[_LAG_X], s[_LAG_P].reshape(N_ERROR, N_ERROR), s[_T_LAG], t_r, samples,
                                  T, self._q_rate)

        def update(P_r):
            x_k, P_aug = propagate_over(x_r, with_clone(P_r), t_r, t_k, samples, T, self._q_rate)
            return motion_update(x_r, x_k, P_aug, so3_exp(motion[5:8]), motion[2:5],
                                 p.motion_noise_std(bool(motion[8])), p.gate_chi2, self._R_QC, self._p_QC)

        x_k, P_k, accepted, _ = update(P_r)
        if not accepted:
            s[_REJECTED] += 1
            s[_IN_A_ROW] += 1
            if s[_IN_A_ROW] >= p.relock_after_rejections:
                x_k, P_k, accepted, _ = update(p.relocked(P_r))
                s[_RELOCKS] += 1
        if accepted:
            s[_ACCEPTED] += 1
            s[_IN_A_ROW] = 0
            s[_T_ACCEPTED] = t_k
        s[_LAG_X], s[_LAG_P], s[_T_LAG] = x_k, P_k.ravel(), t_k
        kept = samples[samples[:, 0] > t_k + 1e-12]
        x, P = propagate_over(x_k, P_k, t_k, t, kept, T, self._q_rate)
        s[_CUR_X], s[_CUR_P] = x, P.ravel()
        self._set_samples(s, kept)

    def _publish(self, s: np.ndarray, t: float, discrete_state) -> None:
        v_H, sigma = np.zeros(3), np.inf
        if s[_STARTED]:
            x = s[_CUR_X]
            R = x[6:15].reshape(3, 3)
            v_H = R_z(np.arctan2(R[1, 0], R[0, 0])).T @ x[3:6]
            sigma = np.sqrt(max(np.linalg.eigvalsh(s[_CUR_P].reshape(N_ERROR, N_ERROR)[DV, DV])[-1], 0.0))
            discrete_state.get_mutable_vector(self._biases).SetFromVector(x[15:21])
        discrete_state.get_mutable_vector(self._v_hat).SetFromVector(v_H)
        discrete_state.get_mutable_vector(self._sigma_v).SetFromVector([sigma])
        discrete_state.get_mutable_vector(self._health).SetFromVector(
            [t - s[_T_ACCEPTED], s[_ACCEPTED], s[_REJECTED], s[_SKIPPED], s[_HELD], s[_RELOCKS], s[_RESTARTS]])
