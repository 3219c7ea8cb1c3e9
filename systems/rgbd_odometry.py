"""RGB-D visual odometry velocity estimate in the loop (paper Sec. IV, Fig. 4, eqs. 9-13),
with the health of the estimate and a checked recovery after a gap.

At every camera frame k:

1. dense RGB-D odometry (Kerl, Sturm, Cremers, ref. [19]; ``dense_odometry``), with its
   photometric and geometric residuals together (Kerl et al. 2013, ``rgbd_alignment``),
   gives the motion T_{C_k C_{k-1}} of the camera between frames, started from the
   motion predicted by the gyro rotation and the IMU-propagated velocity (an initial
   guess beyond what DVO does);
2. the motions are chained into the pose of C_k in C_0 (^{C_0} p_{C_k}, R_{C_k}^{C_0});
3. position and orientation are 1-euro filtered (ref. [20]; orientation on SO(3));
4. eq. 10 differentiates the filtered poses into ^{C_k} v_hat_{C_k}, eq. 12 removes the
   lever arm omega_hat x ^Q p_C and rotates into Q, eq. 13 rotates into H with
   phi_hat, theta_hat.

Where the colour image has no texture, the depth term alone aligns the frames (with the
photometric alignment alone, ``depth_weight_dn_per_m: null``, the fallback does:
``systems/depth_alignment.py``, point-to-plane, ``depth_fallback``); such a frame must
also pass the recovery gate below against the IMU-propagated velocity, and a frame is a
reference when its texture or its depth structure can align the next one.

IMU propagation (between accepted frames), from the 500 Hz preintegration
(``systems/imu_preintegration.py``: the yaw psi of H and the summed acceleration V in a
frame that does not turn). H yaws with the vehicle, so the velocity in H turns by the
yaw change between frames, and gains the summed acceleration R_Q^H a_m + g z_H
(specific force plus gravity) of the interval:

    ^H v_k = R_z(-(psi_k - psi_{k-1})) ^H v_{k-1} + R_z(-psi_k) (V_k - V_{k-1}) - dT b_hat

with b_hat the acceleration bias in H (the accelerometer's bias and the attitude
estimate's error times g), learnt while frames are accepted: the innovation
e = v_odometry - v_predicted of consecutive accepted frames is -dT (b - b_hat), and
b_hat <- b_hat - e / tau_b (``bias_time_constant_s``), from innovations that pass the
recovery gate only (a jump of the odometry is no bias).

Yaw-rate bias (what the accelerometer cannot correct in the attitude filter): between
consecutive accepted frames the camera's rotation gives the yaw change of H,
Delta psi_vision (``camera_velocity.yaw_change_from_camera_poses``), and the
preintegration the gyro's, Delta psi_imu, integrated from omega_hat after the bias
already removed. Their difference is the residual bias over the interval:

    b_psi <- b_psi + (Delta psi_imu - Delta psi_vision) / tau_psi      (bounded, gated)

output as ``psi_dot_bias_hat`` for the attitude filter's ``psi_dot_bias`` input, so the
yaw rate the map's eq. 14, the feedback and the tracker use is corrected where the
gyro alone drifts.

Aiding the failed frames (``systems/inertial_aiding.py``): in a sustained acceleration
the attitude filter takes the thrust axis for "up", and the acceleration vanishes from
the IMU propagation. Two measurements that need no texture bound the drift: the rotor
drag in the specific force's x and y in Q (ref. [18], Martin and Salaun; from the
preintegrated sum S), which pulls ^Q v_xy with ``drag_time_constant_s``, its offset
b_drag learnt like b_hat while frames are accepted; and the floor's depth below O_Q
(the optional ``floor_point`` input: the floor where it is seen, ``systems/floor_below.py``), which corrects v_z in
a third-order complementary filter (``floor_aiding_rad_per_s``) from the first failed
frame until a frame is accepted.

Health. The outputs say how good v_hat is: ``valid`` (this frame was tracked and
accepted), ``time_since_frame`` (since the last trusted frame) and ``sigma_v``, the 1-sigma
error of each component, grown from ``sigma_odometry_mps`` while on the IMU alone by the
accelerometer's white noise summed at the IMU rate T_imu and a residual bias:

    sigma_v(s)^2 = sigma_0^2 + sigma_a^2 T_imu s + (beta s)^2,   s = time since the last trusted frame.

An untrusted estimate is flagged through sigma_v (the supervisor acts on it), never
decayed or faked.

Checked recovery. A frame whose reference is older than ``max_reference_age_s`` is not
aligned to it: it becomes the new reference at the IMU-predicted pose (a
re-initialisation). After a failed frame, each tracked frame's unfiltered velocity (eq. 9) is
gated against the IMU-propagated one: the squared Mahalanobis distance
|v_odometry - v_imu|^2 / (sigma_v^2 + sigma_0^2) must stay below ``recovery_gate_chi2``
(a wrong re-lock is rejected, counted as a failure and the pose predicted instead); the estimate is trusted again
after ``recovery_frames`` consecutive accepted frames. No output is ever NaN.
"""

from dataclasses import dataclass, field, replace
from typing import Optional

import cv2
import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from systems.camera_velocity import (v_C_from_v_Q, v_Ck_from_camera_poses, v_H_from_camera_poses,
                                     v_Q_from_v_C, yaw_change_from_camera_poses)
from systems.dense_odometry import DenseOdometryParams, prepare_frame
from systems.depth_alignment import DepthAlignmentParams, depth_usable
from systems.frame_pipeline import ProcessingLatencyParams, ReleaseQueue, pipeline_step, released_output
from systems.error_state_filter import MOTION_SIZE, ErrorStateFilterParams
from systems.frames import rotate_z, so3_exp, so3_log, v_H_from_v_Q, v_Q_from_v_H
from systems.inertial_aiding import drag_aided, drag_offset, drag_velocity, floor_aided
from systems.one_euro_filter import OneEuroParams, one_euro_rotation, one_euro_vector
from systems.rgbd_alignment import align_frames
from systems.shared_value import SharedValue



@dataclass
class RgbdOdometryParams:
    """Parameters of the odometry velocity estimate (Sec. IV) and of its health."""

    dense: DenseOdometryParams = field(default_factory=DenseOdometryParams)
    depth_fallback: bool = True
    """With the photometric alignment alone (``depth_weight_dn_per_m: null``): where the
    colour image has no texture (it fails with 'no texture'), align the frames by their
    depths instead (``systems/depth_alignment.py``):
    the room's shape keeps the estimate while the view is blank. Such a frame must also
    pass the recovery gate against the IMU-propagated velocity (a depth alignment that
    slides along a weakly constrained direction is rejected)."""
    depth: DepthAlignmentParams = field(default_factory=DepthAlignmentParams)
    """The depth alignment (of the joint alignment's geometric term, or of the fallback)."""
    depth_weight_dn_per_m: float | None = 2000.0
    """lambda: align by the photometric and the geometric (point-to-plane) residuals
    together, the depth residual weighted by this [grey levels per m]
    (``systems/rgbd_alignment.py``; Kerl et al., IROS 2013); None: photometric alone,
    with the depth fallback where it finds no texture."""
    position_filter: OneEuroParams = field(
        default_factory=lambda: OneEuroParams(min_cutoff_hz=4.0, beta=2.0, d_cutoff_hz=4.0))
    """1-euro filter of ^{C_0} p_{C_k} (ref. [20]); a higher cut-off than the 1 Hz default
    keeps the lag of the velocity small enough for the velocity loop."""
    rotation_filter: OneEuroParams = field(
        default_factory=lambda: OneEuroParams(min_cutoff_hz=4.0, beta=1.0, d_cutoff_hz=4.0))
    """1-euro filter of R_{C_k}^{C_0} on SO(3)."""
    gyro_initial_guess: bool = True
    """Start the alignment from the motion predicted by the gyro rotation and the
    IMU-propagated velocity (False: from the last estimated pose, i.e. no motion)."""
    sigma_odometry_mps: float = 0.015
    """sigma_0: 1-sigma error of each component of an accepted frame's velocity [m/s]
    (the arena and office runs measure an RMS error of 0.013 m/s over the three)."""
    accel_noise_std_mps2: float = 0.2
    """sigma_a: the accelerometer's white noise per sample [m/s^2] (the IMU's datasheet
    value, ``imu.accel_noise_std``), summed at the IMU rate by the preintegration."""
    accel_bias_uncertainty_mps2: float = 0.06
    """beta: the acceleration bias left after the online estimate [m/s^2]: mostly the
    attitude estimate's error (0.2-0.9 deg in the arena) times g, which varies faster
    than the estimate follows (measured: 0.03-0.08 m/s^2 horizontally)."""
    bias_time_constant_s: float = 3.0
    """tau_b: time constant of the online acceleration-bias estimates (b_hat, b_drag) [s]."""
    drag_time_constant_s: float | None = 1.0
    """tau_drag: time constant of the drag aiding of failed frames [s] (module
    docstring); None: the velocity is propagated by the IMU alone."""
    floor_aiding_rad_per_s: float | None = 1.5
    """w: bandwidth of the floor aiding of failed frames' vertical velocity [rad/s]
    (module docstring: a triple pole at -w; against a 0.1 m/s^2 bias the error peaks at
    0.05 m/s after 1 s and is gone by 5 s, 0.08 m/s with w = 1); None: off."""
    floor_innovation_gate_m: float = 0.1
    """A floor depth that differs by more than this from the prediction [m] re-references
    the floor aiding instead of correcting the velocity."""
    max_bias_mps2: float = 0.5
    """Bound on each component of the bias estimate [m/s^2]."""
    yaw_rate_bias_time_constant_s: float | None = 2.0
    """tau_psi: time constant of the vision's yaw-rate bias estimate [s] (module
    docstring); None: not learnt (the output stays 0)."""
    max_yaw_rate_bias_radps: float = 0.1
    """Bound on the yaw-rate bias estimate [rad/s] (as the attitude filter's default
    bias_limit)."""
    yaw_innovation_gate_rad: float = 0.02
    """A frame pair whose gyro and vision yaw changes differ by more than this [rad]
    does not teach the bias (a mis-aligned frame, not a bias: 0.02 rad in 33 ms would
    be a 0.6 rad/s bias)."""
    max_reference_age_s: float = 0.25
    """A frame is not aligned to a reference older than this [s]: it re-initialises the
    reference at the IMU-predicted pose instead."""
    recovery_frames: int = 3
    """Consecutive accepted frames after a failure before the estimate is trusted."""
    recovery_gate_chi2: float = 16.27
    """Gate on the squared Mahalanobis distance of a recovering frame's velocity from the
    IMU-propagated one (chi-square, 3 degrees of freedom, p = 0.999)."""
    error_state_filter: Optional[ErrorStateFilterParams] = field(default_factory=ErrorStateFilterParams)
    """The whole-state estimate instead of steps 3-4 (``systems/error_state_filter.py``):
    v_hat and sigma_v of the loop from an error-state Kalman filter of the IMU and the
    alignments' relative poses at their capture times (the default: it measured better,
    README "The velocity estimators compared"); null: the 1-euro filter and eqs. 10-13
    (the rest of this block runs either way: its yaw-rate bias, the initial guesses,
    its own v_hat)."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        self.dense.validate()
        self.depth.validate()
        if self.error_state_filter is not None:
            self.error_state_filter.validate()
        self.position_filter.validate()
        self.rotation_filter.validate()
        for name in ("sigma_odometry_mps", "accel_noise_std_mps2", "bias_time_constant_s",
                     "max_reference_age_s", "recovery_gate_chi2"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"velocity_source.{name} must be positive, "
                                 f"got {getattr(self, name)!r}")
        for name in ("yaw_rate_bias_time_constant_s", "drag_time_constant_s", "floor_aiding_rad_per_s",
                     "depth_weight_dn_per_m"):
            tau = getattr(self, name)
            if tau is not None and not (np.isfinite(tau) and tau > 0):
                raise ValueError(f"velocity_source.{name} must be positive or null, got {tau!r}")
        if not (np.isfinite(self.floor_innovation_gate_m) and self.floor_innovation_gate_m > 0):
            raise ValueError("velocity_source.floor_innovation_gate_m must be positive, "
                             f"got {self.floor_innovation_gate_m!r}")
        for name in ("accel_bias_uncertainty_mps2", "max_bias_mps2", "max_yaw_rate_bias_radps",
                     "yaw_innovation_gate_rad"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"velocity_source.{name} must be >= 0, "
                                 f"got {getattr(self, name)!r}")
        if not (isinstance(self.recovery_frames, int) and self.recovery_frames >= 1):
            raise ValueError("velocity_source.recovery_frames must be an integer >= 1, "
                             f"got {self.recovery_frames!r}")

    def sigma_v(self, since_s: float, imu_period_s: float) -> float:
        """1-sigma error of each velocity component ``since_s`` after the last trusted
        frame (module docstring)."""
        return float(np.sqrt(self.sigma_odometry_mps ** 2
                             + self.accel_noise_std_mps2 ** 2 * imu_period_s * since_s
                             + (self.accel_bias_uncertainty_mps2 * since_s) ** 2))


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
    t_reference: float = 0.0  # time of the reference frame [s]
    T_C0_Ck: np.ndarray = field(default_factory=lambda: np.eye(4))  # raw chained pose of C_k
    p_hat: np.ndarray = None  # filtered ^{C_0} p_{C_k}
    dp_hat: np.ndarray = None
    R_hat: np.ndarray = None  # filtered R_{C_k}^{C_0}
    w_hat: np.ndarray = None
    t_last: float = 0.0  # time of the previous frame [s]
    t_trusted: float = 0.0  # time of the last trusted frame [s]
    accepted_in_a_row: int = 0  # accepted frames since the last failure
    recovering: bool = False  # a frame failed since the estimate was last trusted
    v_C: np.ndarray = field(default_factory=lambda: np.zeros(3))  # ^{C_k} v of the last frame
    imu_last: np.ndarray = None  # the preintegration's (psi, V, skipped) at the last frame
    tilt_last: tuple = (0.0, 0.0)  # (phi_hat, theta_hat) at the last frame [rad]
    busy_until: float = -np.inf  # with processing latency: the worker's end of processing [s]


# discrete state layout: ^H v_hat_Q, valid flag, failure count, sigma_v, time since the
# last trusted frame, acceleration-bias estimate b_hat (H), yaw-rate bias b_psi, offset
# b_drag of the specific force's x, y in Q
_V, _VALID, _FAILURES, _SIGMA, _SINCE, _BIAS, _YAW_BIAS = slice(0, 3), 3, 4, 5, 6, slice(7, 10), 10
# + the latest alignment (``relative_motion``: capture times t_r, t_k, p, Log R of
# T_{C_k C_r}, aligned by depth alone), then the unpublished: the floor aiding's d_hat
# (NaN: not referenced) and b_f, the count of dropped frames
_MOTION = slice(11, 11 + MOTION_SIZE)
_DRAG_BIAS, _FLOOR, _FLOOR_BIAS, _DROPPED = slice(20, 22), 22, 23, 24
#: the part of the state a frame's result publishes (released after the latency)
_PUBLISHED = slice(0, _MOTION.stop)
_OUTPUTS = (("v_hat", _V), ("valid", slice(_VALID, _VALID + 1)),
            ("odometry_failures", slice(_FAILURES, _FAILURES + 1)),
            ("sigma_v", slice(_SIGMA, _SIGMA + 1)), ("time_since_frame", slice(_SINCE, _SINCE + 1)),
            ("accel_bias_hat", _BIAS), ("psi_dot_bias_hat", slice(_YAW_BIAS, _YAW_BIAS + 1)),
            ("relative_motion", _MOTION))


class RgbdOdometry(LeafSystem):
    """Velocity ^H v_hat_Q and its health from RGB-D frames and the IMU (Sec. IV).

    .. pydrake_system::

        name: RgbdOdometry
        input_ports:
        - color_image
        - depth_image
        - omega_hat
        - phi_theta_hat
        - imu_integral
        - floor_point (optional)
        output_ports:
        - v_hat
        - valid
        - odometry_failures
        - sigma_v
        - time_since_frame
        - accel_bias_hat
        - psi_dot_bias_hat
        - relative_motion
        - dropped_frames

    ``depth_image`` in metres with NaN for invalid pixels (``DepthNoiseModel``);
    ``omega_hat``: ^Q omega_hat_Q [rad/s]; ``phi_theta_hat`` [rad]; ``imu_integral``:
    the ``ImuPreintegration`` output (psi, V, skipped, S) for the propagation between
    accepted frames; ``floor_point`` (optional): the ``FloorBelow`` output
    ``seen_floor_point`` for the floor aiding. ``imu_period_s``: the IMU's sample period (sigma_v). Outputs are
    held between frames: ``v_hat`` [m/s, H]; ``valid`` (1 when this frame was tracked
    and accepted); ``odometry_failures`` (count; frames that did not arrive — images of
    the wrong size, e.g. empty — count as failed); ``sigma_v`` [m/s] and
    ``time_since_frame`` [s] (module docstring); ``accel_bias_hat``: b_hat [m/s^2, H];
    ``psi_dot_bias_hat``: b_psi [rad/s] (module docstring); ``relative_motion``: the
    latest successful alignment of a frame that became the reference, before the
    recovery gate (t_r, t_k capture times [s], p [m] and
    Log R [rad] of T_{C_k C_r}, 1 when by depth alone; t_k = -1 before the first), the
    ``ErrorStateFilter``'s measurement. ``dropped_frames``: frames
    the busy pipeline dropped (``systems/frame_pipeline.py``; 0 without ``latency``).

    With ``latency`` (``ProcessingLatencyParams``), a frame is processed at its capture
    (the event, ``offset_s`` after it, with the onboard data of that instant) unless the
    pipeline is busy, and its outputs appear at its release time: until then the
    previous frame's are held. A dropped frame changes nothing but ``dropped_frames``;
    the next processed one is differentiated over the capture interval between the two.
    """

    def __init__(self, params: RgbdOdometryParams, K: np.ndarray, width: int, height: int,
                 period_s: float, offset_s: float, R_QC: np.ndarray, p_QC: np.ndarray,
                 imu_period_s: float, drag_per_mass_1ps: float | None = None,
                 latency: ProcessingLatencyParams | None = None):
        super().__init__()
        params.validate()
        if latency is not None:
            latency.validate()
        self.params, self.period_s, self.imu_period_s = params, period_s, imu_period_s
        self._offset_s, self._latency = offset_s, latency
        self._K = np.asarray(K, dtype=float)
        self._R_QC, self._p_QC = np.asarray(R_QC, dtype=float), np.asarray(p_QC, dtype=float)
        self._image_shape = (height, width)
        self._color = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(width, height)))
        self._omega = self.DeclareVectorInputPort("omega_hat", 3)
        self._attitude = self.DeclareVectorInputPort("phi_theta_hat", 2)
        self._imu = self.DeclareVectorInputPort("imu_integral", 7)
        if drag_per_mass_1ps is not None and not (np.isfinite(drag_per_mass_1ps) and drag_per_mass_1ps > 0):
            raise ValueError(f"RgbdOdometry: drag_per_mass_1ps must be positive or None, got {drag_per_mass_1ps!r}")
        self._drag = drag_per_mass_1ps if params.drag_time_constant_s is not None else None
        self._memory = self.DeclareAbstractState(AbstractValue.Make(SharedValue(_OdometryMemory())))
        self._floor = self.DeclareVectorInputPort("floor_point", 4)
        initial = np.zeros(_DROPPED + 1)
        initial[_FLOOR] = np.nan
        initial[_MOTION.start:_MOTION.start + 2] = -1.0  # no alignment yet
        initial[_SIGMA] = params.sigma_odometry_mps
        self._estimate = self.DeclareDiscreteState(initial)
        if latency is not None:
            self._released = self.DeclareAbstractState(AbstractValue.Make(
                SharedValue(ReleaseQueue.start(initial[_PUBLISHED]))))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, offset_s, self._on_frame)
        for name, rows in _OUTPUTS:
            self.DeclareVectorOutputPort(name, rows.stop - rows.start, self._output(rows),
                                         prerequisites_of_calc=self._output_tickets())
        self.DeclareVectorOutputPort("dropped_frames", 1, self._state_output(slice(_DROPPED, _DROPPED + 1)),
                                     prerequisites_of_calc={self.xd_ticket()})

    def _output_tickets(self) -> set:
        """What the published outputs depend on: the state, or the release queue and time."""
        if self._latency is None:
            return {self.xd_ticket()}
        return {self.time_ticket(), self.abstract_state_ticket(self._released)}

    def _output(self, rows):
        """An output's calc: from the state, or the latest released result (latency)."""
        if self._latency is None:
            return self._state_output(rows)
        return released_output(self._released, rows)

    @staticmethod
    def _state_output(rows):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state_vector().value()[rows])
        return calc

    def _on_frame(self, context, state):
        memory = context.get_abstract_state(int(self._memory)).get_value().value
        estimate = state.get_mutable_discrete_state(int(self._estimate)).get_mutable_value()
        release = None
        if self._latency is not None:
            processed, busy_until, release = self._pipeline(context, memory)
            if not processed:
                estimate[_DROPPED] += 1
                return
            memory = replace(memory, busy_until=busy_until)
        integral = self._imu.Eval(context).copy()
        imu = self._imu_estimates(context)
        next_memory = replace(self._next_memory(context, memory, estimate, integral, imu),
                              imu_last=integral, tilt_last=imu[1:])
        state.get_mutable_abstract_state(int(self._memory)).set_value(SharedValue(next_memory))
        if release is not None:
            queue = context.get_abstract_state(int(self._released)).get_value().value
            state.get_mutable_abstract_state(int(self._released)).set_value(SharedValue(
                queue.push(release, estimate[_PUBLISHED], context.get_time())))

    def _pipeline(self, context, memory: _OdometryMemory) -> tuple[bool, float, float]:
        """(processed, busy until, release time) of this frame (``frame_pipeline``)."""
        lat = self._latency
        t_capture = context.get_time() - self._offset_s
        frame = int(round(t_capture / self.period_s))
        return pipeline_step(memory.busy_until, t_capture, lat.odometry_compute_s(frame),
                             lat.transfer_s, lat.link_s)

    def _next_memory(self, context, memory: _OdometryMemory, estimate: np.ndarray,
                     integral: np.ndarray, imu: tuple) -> _OdometryMemory:
        """The memory after this frame, a new object (``memory`` is left unchanged);
        ``estimate``, the discrete state vector, is updated in place; ``imu``: this
        frame's (omega_hat, phi_hat, theta_hat)."""
        t = context.get_time()
        omega, phi, theta = imu
        frame = self._frame(context)
        if memory.reference is None:
            return memory if frame is None else replace(
                memory, reference=frame, t_reference=t, t_last=t, t_trusted=t)
        dt = t - memory.t_last
        v_imu = self._propagated_velocity(estimate, memory.imu_last, integral, dt)

        def consistent(T_C0_prev: np.ndarray, T_C0_Ck: np.ndarray, by_depth: bool) -> bool:
            """The recovery gate, on the unfiltered motion of this frame (eq. 9); a frame
            aligned by depth alone is always checked by it."""
            if not (memory.recovering or by_depth):
                return True
            v_raw = v_H_from_camera_poses(T_C0_Ck[:3, :3], T_C0_Ck[:3, 3], T_C0_prev[:3, 3], dt,
                                          omega, phi, theta, self._R_QC, self._p_QC)
            return self._consistent(v_raw, v_imu, t - memory.t_trusted)

        T_C0_prev = memory.T_C0_Ck
        t_reference = memory.t_reference
        memory, tracked, by_depth, aligned = self._track(memory, frame, omega, dt, t, consistent)
        if aligned is not None:
            self._publish_motion(estimate, t_reference, t, aligned, by_depth)
        p_prev = memory.p_hat
        memory = replace(self._filter_pose(memory, dt), t_last=t)
        if p_prev is None:  # first motion: no filtered previous pose to differentiate yet
            if not tracked:
                estimate[_FAILURES] += 1
            return memory
        v_H = None
        if tracked:
            v_C = v_Ck_from_camera_poses(memory.R_hat, memory.p_hat, p_prev, dt)  # eq. 10
            v_Q = v_Q_from_v_C(v_C, omega, self._R_QC, self._p_QC)  # eq. 12
            v_H = v_H_from_v_Q(v_Q, phi, theta)  # eq. 13
        accepted = v_H is not None
        if not accepted:
            estimate[_FAILURES] += 1
        if accepted:
            if memory.accepted_in_a_row > 0 and self._consistent(v_H, v_imu, 0.0):
                self._learn_bias(estimate, v_H - v_imu)
                self._learn_drag_bias(estimate, memory.imu_last, integral, dt, v_Q)
                if not by_depth:  # a depth alignment's rotation is too coarse (up to 0.5 deg)
                    d_psi_vision = yaw_change_from_camera_poses(
                        T_C0_prev[:3, :3], memory.T_C0_Ck[:3, :3], self._R_QC, memory.tilt_last, (phi, theta))
                    self._learn_yaw_rate_bias(estimate, integral[0] - memory.imu_last[0] - d_psi_vision)
            in_a_row = memory.accepted_in_a_row + 1
            memory = replace(memory, accepted_in_a_row=in_a_row, v_C=v_C)
            if in_a_row >= self.params.recovery_frames:
                memory = replace(memory, t_trusted=t, recovering=False)
            estimate[_V] = v_H
            estimate[_FLOOR], estimate[_FLOOR_BIAS] = np.nan, 0.0
        else:
            v_H_aided = self._aided_velocity(context, v_imu, memory.imu_last, integral, dt, phi, theta,
                                             estimate)
            memory = replace(memory, accepted_in_a_row=0, recovering=True,
                             v_C=v_C_from_v_Q(v_Q_from_v_H(v_H_aided, phi, theta), omega,
                                              self._R_QC, self._p_QC))  # eq. 11
            estimate[_V] = v_H_aided
        since = t - memory.t_trusted
        estimate[_VALID] = 1.0 if accepted else 0.0
        estimate[_SINCE] = since
        estimate[_SIGMA] = self.params.sigma_v(since, self.imu_period_s)
        return memory

    def _publish_motion(self, estimate: np.ndarray, t_reference: float, t: float, T_cur_ref: np.ndarray,
                        by_depth: bool) -> None:
        """``relative_motion``: the alignment T_{C_k C_r} with the capture times of both
        frames (the whole-state filter's measurement, ``systems/error_state_filter.py``)."""
        estimate[_MOTION] = np.concatenate([[t_reference - self._offset_s, t - self._offset_s],
                                            T_cur_ref[:3, 3], so3_log(T_cur_ref[:3, :3]),
                                            [1.0 if by_depth else 0.0]])

    def _frame(self, context):
        """The prepared frame, or None when no frame arrived (an image of the wrong size,
        e.g. empty): then the step is a failed one (pose predicted, velocity propagated)."""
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

    @staticmethod
    def _propagated_velocity(estimate: np.ndarray, last: np.ndarray, integral: np.ndarray,
                             dt: float) -> np.ndarray:
        """^H v at this frame from the last output and the preintegrated IMU between the
        last frame's ``last`` and this frame's ``integral`` (module docstring)."""
        if last is None:
            return estimate[_V].copy()
        turned = rotate_z(estimate[_V], last[0] - integral[0])
        return turned + rotate_z(integral[1:4] - last[1:4], -integral[0]) - dt * estimate[_BIAS]

    def _consistent(self, v_H: np.ndarray, v_imu: np.ndarray, since: float) -> bool:
        """The recovery gate: v_H within the chi-square bound of the IMU-propagated v_imu."""
        p = self.params
        variance = p.sigma_v(since, self.imu_period_s) ** 2 + p.sigma_odometry_mps ** 2
        return float(np.sum((v_H - v_imu) ** 2)) / variance < p.recovery_gate_chi2

    def _learn_bias(self, estimate: np.ndarray, innovation: np.ndarray) -> None:
        """b_hat <- b_hat - e / tau_b, bounded (module docstring)."""
        p = self.params
        estimate[_BIAS] = np.clip(estimate[_BIAS] - innovation / p.bias_time_constant_s,
                                  -p.max_bias_mps2, p.max_bias_mps2)

    def _aided_velocity(self, context, v_imu: np.ndarray, last, integral, dt: float, phi: float,
                        theta: float, estimate: np.ndarray) -> np.ndarray:
        """^H v of a failed frame: the IMU-propagated one, x and y of Q pulled by the drag,
        then v_z corrected by the floor's depth (module docstring)."""
        v_H = v_H_from_v_Q(self._drag_aided(v_Q_from_v_H(v_imu, phi, theta), last, integral, dt, estimate),
                           phi, theta)
        v_H[2] = self._floor_aided_v_z(v_H[2], dt, estimate, self._floor_depth(context))
        return v_H

    def _floor_depth(self, context) -> float:
        """d of the ``floor_point`` input [m]; NaN when unconnected or not valid."""
        if not self._floor.HasValue(context):
            return float("nan")
        point = self._floor.Eval(context)
        return float(point[2]) if point[3] > 0.5 and np.isfinite(point[2]) else float("nan")

    def _floor_aided_v_z(self, v_z: float, dt: float, estimate: np.ndarray, d: float) -> float:
        """^H v_z of a failed frame corrected by the floor's depth d (``inertial_aiding``)."""
        p = self.params
        if p.floor_aiding_rad_per_s is None:
            return v_z
        v_z, estimate[_FLOOR], estimate[_FLOOR_BIAS] = floor_aided(
            v_z, d, estimate[_FLOOR], estimate[_FLOOR_BIAS], dt, p.floor_aiding_rad_per_s,
            p.floor_innovation_gate_m)
        return v_z

    def _mean_drag_force(self, last: np.ndarray, integral: np.ndarray, dt: float):
        """Mean x, y specific force in Q over the interval [m/s^2], or None without the
        aiding or the interval."""
        if self._drag is None or last is None or not dt > 0:
            return None
        return (integral[5:7] - last[5:7]) / dt

    def _drag_aided(self, v_Q: np.ndarray, last, integral, dt: float, estimate: np.ndarray) -> np.ndarray:
        """^Q v with x, y pulled towards the drag's velocity (``inertial_aiding``)."""
        mean = self._mean_drag_force(last, integral, dt)
        if mean is None:
            return v_Q
        v_drag = drag_velocity(mean, estimate[_DRAG_BIAS], self._drag)
        return drag_aided(v_Q, v_drag, dt, self.params.drag_time_constant_s)

    def _learn_drag_bias(self, estimate: np.ndarray, last, integral, dt: float, v_Q: np.ndarray) -> None:
        """b_drag <- b_drag + (f + (k/m) ^Q v_xy - b_drag) dT / tau_b, bounded."""
        mean = self._mean_drag_force(last, integral, dt)
        if mean is None:
            return
        p = self.params
        offset = drag_offset(mean, v_Q, self._drag)
        step = min(1.0, dt / p.bias_time_constant_s)
        estimate[_DRAG_BIAS] = np.clip(estimate[_DRAG_BIAS] + step * (offset - estimate[_DRAG_BIAS]),
                                       -p.max_bias_mps2, p.max_bias_mps2)

    def _learn_yaw_rate_bias(self, estimate: np.ndarray, d_psi_error: float) -> None:
        """b_psi <- b_psi + (Delta psi_imu - Delta psi_vision) / tau_psi, bounded; a pair
        beyond the innovation gate teaches nothing (module docstring)."""
        p = self.params
        if p.yaw_rate_bias_time_constant_s is None or abs(d_psi_error) > p.yaw_innovation_gate_rad:
            return
        b_psi = estimate[_YAW_BIAS] + d_psi_error / p.yaw_rate_bias_time_constant_s
        estimate[_YAW_BIAS] = min(max(b_psi, -p.max_yaw_rate_bias_radps), p.max_yaw_rate_bias_radps)

    def _track(self, memory: _OdometryMemory, frame, omega: np.ndarray, dt: float, t: float,
               consistent) -> tuple[_OdometryMemory, bool, bool]:
        """Aligns ``frame`` to the reference and advances the chained pose ^{C_0}T_{C_k}
        (predicted from the gyro and the last velocity when the alignment fails, is not
        ``consistent(previous pose, new pose, aligned by depth)`` or the reference is too
        old). Returns (the new memory, whether the frame is tracked, whether by depth, the
        alignment T_cur_ref where it succeeded, before the consistency gate, and the frame
        becomes the next reference, else None: the whole-state filter's measurements
        then chain, each reference the frame of the one before or newer)."""
        T_C0_pred = memory.T_C0_Ck @ np.linalg.inv(self._propagated_step(memory, omega, dt))
        if not self.params.gyro_initial_guess:
            T_C0_pred = memory.T_C0_Ck
        if frame is None:
            return replace(memory, T_C0_Ck=T_C0_pred), False, False, None
        if t - memory.t_reference > self.params.max_reference_age_s:
            # re-initialisation: too much has moved since the reference to align to it
            memory = replace(memory, T_C0_Ck=T_C0_pred)
            if self._usable_as_reference(frame):
                memory = replace(memory, reference=frame, T_C0_Cref=T_C0_pred, t_reference=t)
            return memory, False, False, None
        guess = np.linalg.inv(T_C0_pred) @ memory.T_C0_Cref
        result, by_depth = self._align(memory.reference, frame, guess)
        tracked = result.valid
        T_C0_Ck = T_C0_pred
        if tracked:
            T_C0_Ck = memory.T_C0_Cref @ np.linalg.inv(result.T_cur_ref)
            tracked = consistent(memory.T_C0_Ck, T_C0_Ck, by_depth)
            T_C0_Ck = T_C0_Ck if tracked else T_C0_pred
        if tracked or self._usable_as_reference(frame):
            # a frame without depth or texture is no reference: keep aligning to the last one
            return replace(memory, T_C0_Ck=T_C0_Ck, reference=frame, T_C0_Cref=T_C0_Ck, t_reference=t), \
                tracked, by_depth, result.T_cur_ref if result.valid else None
        return replace(memory, T_C0_Ck=T_C0_Ck), tracked, by_depth, None

    def _align(self, reference, frame, guess: np.ndarray):
        """(result, aligned by depth alone): T_cur_ref of ``frame`` (``align_frames``)."""
        p = self.params
        return align_frames(reference, frame, p.dense, p.depth, p.depth_fallback, p.depth_weight_dn_per_m, guess)

    def _usable_as_reference(self, frame) -> bool:
        """Frames are aligned to ``frame`` by texture, or by depth (jointly or as the fallback)."""
        p = self.params
        by_depth = p.depth_fallback or p.depth_weight_dn_per_m is not None
        return frame.usable_as_reference() or (by_depth and depth_usable(frame, p.dense, p.depth))

    def _propagated_step(self, memory: _OdometryMemory, omega: np.ndarray, dt: float) -> np.ndarray:
        """T_{C_k C_{k-1}} predicted from the gyro rotation Exp(omega dt) and the last
        camera velocity (accepted or IMU-propagated; the camera origin moves by v_C dt in
        C_{k-1})."""
        R_Ckm1_Ck = self._R_QC.T @ so3_exp(omega * dt) @ self._R_QC
        T = np.eye(4)
        T[:3, :3] = R_Ckm1_Ck.T
        T[:3, 3] = -T[:3, :3] @ (memory.v_C * dt)
        return T

    def _filter_pose(self, memory: _OdometryMemory, dt: float) -> _OdometryMemory:
        """1-euro filtering of the chained pose (position on R^3, orientation on SO(3))."""
        p, R = memory.T_C0_Ck[:3, 3], memory.T_C0_Ck[:3, :3]
        p_hat, dp_hat = one_euro_vector(p, memory.p_hat, memory.dp_hat, dt, self.params.position_filter)
        R_hat, w_hat = one_euro_rotation(R, memory.R_hat, memory.w_hat, dt, self.params.rotation_filter)
        return replace(memory, p_hat=p_hat, dp_hat=dp_hat, R_hat=R_hat, w_hat=w_hat)
