"""RGB-D visual odometry velocity estimate in the loop (paper Sec. IV, Fig. 4, eqs. 9-13).

At every camera frame k:

1. dense photometric odometry (Kerl, Sturm, Cremers, ref. [19]; ``dense_odometry``)
   gives the motion T_{C_k C_{k-1}} of the camera between frames, started from the
   rotation the gyro measured (an initial guess beyond what DVO does);
2. the motions are chained into the pose of C_k in C_0 (^{C_0} p_{C_k}, R_{C_k}^{C_0});
3. position and orientation are 1-euro filtered (ref. [20]; orientation on SO(3));
4. eq. 10 differentiates the filtered poses into ^{C_k} v_hat_{C_k}, eq. 12 removes the
   lever arm omega_hat x ^Q p_C and rotates into Q, eq. 13 rotates into H with
   phi_hat, theta_hat.

Degraded sensing: when a frame fails (too few valid pixels, no texture, error rising,
implausible motion) the pose is propagated with the gyro rotation and the last camera
velocity, and the velocity output is propagated with the IMU, ^H v += dT (R_Q^H a_m +
g z_H) (specific force plus gravity is the acceleration), for at most
``max_fallback_s``; after that it decays towards zero with ``fallback_decay_s``. The
output is flagged invalid meanwhile, every failure is counted, and no output is NaN.
"""

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from systems.camera_velocity import v_Ck_from_camera_poses, v_H_from_v_Q, v_Q_from_v_C
from systems.dense_odometry import DenseOdometryParams, estimate_motion_prepared, prepare_frame
from systems.frames import so3_exp
from systems.one_euro_filter import OneEuroParams, one_euro_rotation, one_euro_vector
from systems.shared_value import SharedValue

GRAVITY = 9.81  # m/s^2


@dataclass
class RgbdOdometryParams:
    """Parameters of the odometry velocity estimate (Sec. IV)."""

    dense: DenseOdometryParams = field(default_factory=DenseOdometryParams)
    position_filter: OneEuroParams = field(
        default_factory=lambda: OneEuroParams(min_cutoff_hz=4.0, beta=2.0, d_cutoff_hz=4.0))
    """1-euro filter of ^{C_0} p_{C_k} (ref. [20]); a higher cut-off than the 1 Hz default
    keeps the lag of the velocity small enough for the velocity loop."""
    rotation_filter: OneEuroParams = field(
        default_factory=lambda: OneEuroParams(min_cutoff_hz=4.0, beta=1.0, d_cutoff_hz=4.0))
    """1-euro filter of R_{C_k}^{C_0} on SO(3)."""
    gyro_initial_guess: bool = True
    """Start the alignment from the motion predicted by the gyro rotation and the last
    camera velocity (False: from the last estimated pose, i.e. no motion)."""
    max_fallback_s: float = 1.0
    """How long the velocity is propagated with the IMU while frames fail [s]."""
    fallback_decay_s: float = 0.5
    """After that, time constant of the decay of the velocity output to zero [s]."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        self.dense.validate()
        self.position_filter.validate()
        self.rotation_filter.validate()
        for name in ("fallback_decay_s", "max_fallback_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"velocity_source.odometry.{name} must be positive")


@dataclass(frozen=True)
class _OdometryMemory:
    """What the odometry remembers between frames (kept in the Context's abstract state).

    Immutable: each frame builds a new memory with ``dataclasses.replace`` and sets it
    into the state; no field, array or frame of an existing memory is ever changed
    (the reference ``PreparedFrame`` only fills its caches, which depend on the frame
    alone). Sharing one memory between copies of a State is therefore safe: it is held
    in a ``SharedValue``, so Drake's copies of the State (twice per frame) do not copy
    the reference frame's pyramid.
    """

    reference: object = None  # PreparedFrame the next frame is aligned to
    T_C0_Cref: np.ndarray = field(default_factory=lambda: np.eye(4))  # pose of that reference
    T_C0_Ck: np.ndarray = field(default_factory=lambda: np.eye(4))  # raw chained pose of C_k
    p_hat: np.ndarray = None  # filtered ^{C_0} p_{C_k}
    dp_hat: np.ndarray = None
    R_hat: np.ndarray = None  # filtered R_{C_k}^{C_0}
    w_hat: np.ndarray = None
    t_last: float = 0.0  # time of the previous frame [s]
    t_valid: float = 0.0  # time of the last valid frame [s]
    v_C_valid: np.ndarray = field(default_factory=lambda: np.zeros(3))  # last valid ^{C_k} v_hat_{C_k}


# discrete state layout: ^H v_hat_Q (3), valid flag, failure count
_V, _VALID, _FAILURES = slice(0, 3), 3, 4


class RgbdOdometry(LeafSystem):
    """Velocity ^H v_hat_Q from RGB-D frames, gyro and attitude estimates (Sec. IV).

    .. pydrake_system::

        name: RgbdOdometry
        input_ports:
        - color_image
        - depth_image
        - omega_hat
        - phi_theta_hat
        - a_m
        output_ports:
        - v_hat
        - valid
        - odometry_failures

    ``depth_image`` in metres with NaN for invalid pixels (``DepthNoiseModel``);
    ``omega_hat``: ^Q omega_hat_Q [rad/s]; ``phi_theta_hat`` [rad]; ``a_m``: the IMU's
    specific force in Q [m/s^2] (used only to bridge failed frames). Outputs are held
    between frames: ``v_hat`` [m/s, H], ``valid`` (1 when the last frame was tracked),
    ``odometry_failures`` (count; frames that did not arrive — images of the wrong size,
    e.g. empty — count as failed).
    """

    def __init__(self, params: RgbdOdometryParams, K: np.ndarray, width: int, height: int,
                 period_s: float, offset_s: float, R_QC: np.ndarray, p_QC: np.ndarray):
        super().__init__()
        params.validate()
        self.params, self.period_s = params, period_s
        self._K = np.asarray(K, dtype=float)
        self._R_QC, self._p_QC = np.asarray(R_QC, dtype=float), np.asarray(p_QC, dtype=float)
        self._image_shape = (height, width)
        self._color = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(width, height)))
        self._omega = self.DeclareVectorInputPort("omega_hat", 3)
        self._attitude = self.DeclareVectorInputPort("phi_theta_hat", 2)
        self._a_m = self.DeclareVectorInputPort("a_m", 3)
        self._memory = self.DeclareAbstractState(AbstractValue.Make(SharedValue(_OdometryMemory())))
        self._estimate = self.DeclareDiscreteState(5)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, offset_s, self._on_frame)
        for name, rows in (("v_hat", _V), ("valid", slice(_VALID, _VALID + 1)),
                           ("odometry_failures", slice(_FAILURES, _FAILURES + 1))):
            self.DeclareVectorOutputPort(name, rows.stop - rows.start, self._slice_output(rows),
                                         prerequisites_of_calc={self.xd_ticket()})

    @staticmethod
    def _slice_output(rows):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state_vector().value()[rows])
        return calc

    def _gyro_guess(self, omega_Q: np.ndarray, dt: float) -> np.ndarray:
        """T_{C_k C_{k-1}} from the body rotation Exp(omega dt) measured by the gyro."""
        R_Ckm1_Ck = self._R_QC.T @ so3_exp(omega_Q * dt) @ self._R_QC
        T = np.eye(4)
        T[:3, :3] = R_Ckm1_Ck.T
        return T

    def _on_frame(self, context, state):
        memory = context.get_abstract_state(int(self._memory)).get_value().value
        estimate = state.get_mutable_discrete_state(int(self._estimate)).get_mutable_value()
        next_memory = self._next_memory(context, memory, estimate)
        state.get_mutable_abstract_state(int(self._memory)).set_value(SharedValue(next_memory))

    def _next_memory(self, context, memory: _OdometryMemory, estimate: np.ndarray) -> _OdometryMemory:
        """The memory after this frame, a new object (``memory`` is left unchanged);
        ``estimate``, the discrete state vector, is updated in place."""
        t = context.get_time()
        omega, phi, theta = self._imu_estimates(context)
        frame = self._frame(context)
        if memory.reference is None:
            return memory if frame is None else replace(memory, reference=frame, t_last=t, t_valid=t)
        dt = t - memory.t_last
        memory, valid = self._track(memory, frame, omega, dt)
        if not valid:
            estimate[_FAILURES] += 1
        p_prev = memory.p_hat
        memory = replace(self._filter_pose(memory, dt), t_last=t)
        if p_prev is None:  # first motion: no filtered previous pose to differentiate yet
            return memory
        if valid:
            v_C = v_Ck_from_camera_poses(memory.R_hat, memory.p_hat, p_prev, dt)  # eq. 10
            v_Q = v_Q_from_v_C(v_C, omega, self._R_QC, self._p_QC)  # eq. 12
            estimate[_V] = v_H_from_v_Q(v_Q, phi, theta)  # eq. 13
            memory = replace(memory, v_C_valid=v_C, t_valid=t)
        else:
            estimate[_V] = self._bridged_velocity(context, estimate[_V], t - memory.t_valid, dt,
                                                  phi, theta)
        estimate[_VALID] = 1.0 if valid else 0.0
        return memory

    def _frame(self, context):
        """The prepared frame, or None when no frame arrived (an image of the wrong size,
        e.g. empty): then the step is a failed one (pose predicted, velocity bridged)."""
        color, depth = self._color.Eval(context).data, self._depth.Eval(context).data
        if color.shape[:2] != self._image_shape or depth.shape[:2] != self._image_shape:
            return None
        return prepare_frame(cv2.cvtColor(color, cv2.COLOR_RGBA2GRAY), depth[:, :, 0], self._K,
                             self.params.dense)

    def _imu_estimates(self, context):
        """omega_hat, phi_hat, theta_hat, with neutral values if any is not finite."""
        omega = self._omega.Eval(context)
        phi, theta = self._attitude.Eval(context)
        if not (np.all(np.isfinite(omega)) and np.isfinite(phi) and np.isfinite(theta)):
            return np.zeros(3), 0.0, 0.0
        return omega, phi, theta

    def _track(self, memory: _OdometryMemory, frame, omega: np.ndarray,
               dt: float) -> tuple[_OdometryMemory, bool]:
        """Aligns ``frame`` to the reference and advances the chained pose ^{C_0}T_{C_k}
        (predicted from the gyro and the last velocity when the alignment fails).
        Returns (the new memory, whether the alignment is valid)."""
        T_C0_pred = memory.T_C0_Ck @ np.linalg.inv(self._propagated_step(memory, omega, dt))
        if not self.params.gyro_initial_guess:
            T_C0_pred = memory.T_C0_Ck
        if frame is None:
            return replace(memory, T_C0_Ck=T_C0_pred), False
        guess = np.linalg.inv(T_C0_pred) @ memory.T_C0_Cref
        result = estimate_motion_prepared(memory.reference, frame, self.params.dense, guess)
        T_C0_Ck = memory.T_C0_Cref @ np.linalg.inv(result.T_cur_ref) if result.valid else T_C0_pred
        if result.valid or frame.usable_as_reference():
            # a frame without depth or texture is no reference: keep aligning to the last one
            return replace(memory, T_C0_Ck=T_C0_Ck, reference=frame, T_C0_Cref=T_C0_Ck), result.valid
        return replace(memory, T_C0_Ck=T_C0_Ck), result.valid

    def _bridged_velocity(self, context, v_H: np.ndarray, since: float, dt: float, phi, theta):
        """The velocity output while frames fail: IMU-propagated, then decaying."""
        if since > self.params.max_fallback_s:
            return v_H * np.exp(-dt / self.params.fallback_decay_s)
        a_m = self._a_m.Eval(context)
        if not np.all(np.isfinite(a_m)):
            return v_H
        return v_H + dt * (v_H_from_v_Q(a_m, phi, theta) + np.array([0.0, 0.0, GRAVITY]))

    def _propagated_step(self, memory: _OdometryMemory, omega: np.ndarray, dt: float) -> np.ndarray:
        """T_{C_k C_{k-1}} predicted from the gyro rotation and the last valid camera
        velocity (the camera origin moves by v_C dt in C_{k-1})."""
        T = self._gyro_guess(omega, dt)
        T[:3, 3] = -T[:3, :3] @ (memory.v_C_valid * dt)
        return T

    def _filter_pose(self, memory: _OdometryMemory, dt: float) -> _OdometryMemory:
        """1-euro filtering of the chained pose (position on R^3, orientation on SO(3))."""
        p, R = memory.T_C0_Ck[:3, 3], memory.T_C0_Ck[:3, :3]
        p_hat, dp_hat = one_euro_vector(p, memory.p_hat, memory.dp_hat, dt, self.params.position_filter)
        R_hat, w_hat = one_euro_rotation(R, memory.R_hat, memory.w_hat, dt, self.params.rotation_filter)
        return replace(memory, p_hat=p_hat, dp_hat=dp_hat, R_hat=R_hat, w_hat=w_hat)
