"""The operator's visual feedback (paper Sec. VI-B, Fig. 5): the pan compensator on the
measured yaw rate and the compensated operator view, optionally written to a video.

    omega_m, phi_theta_hat --------------------------> PanCompensator --px--> OperatorView --view--> VideoWriter
    psi_dot_d --> lag (the yaw loop's response) ------^                        ^
    color_image, phi_theta_hat, map cell_nearest -------------------------------+

The compensator runs at the IMU rate; the view just after each camera frame (one IMU
tick after the frame instant, when the colour image is the new one) and the writer one
tick later (Drake publishes before the updates of the same instant).
"""

import math

import numpy as np
from dataclasses import dataclass
from pathlib import Path

from pydrake.systems.framework import OutputPort
from pydrake.systems.primitives import LinearSystem

from systems.operator_view import OperatorView
from systems.pan_compensator import PanCompensator, k_px_from_camera
from systems.video_writer import VideoWriter
from uavdiagram.camera import CameraFrames
from uavdiagram.config import VisualFeedbackConfig
from uavdiagram.wiring import Wiring

VIDEO_NAME = "operator_view.mp4"


@dataclass
class VisualFeedback:
    """What :func:`add_visual_feedback` made."""

    compensator: PanCompensator
    view: OperatorView
    video: VideoWriter | None
    """The operator video's writer (to close after the simulation), if one is written."""


def add_visual_feedback(w: Wiring, settings: VisualFeedbackConfig, camera: CameraFrames,
                        tick_s: float, vehicle, onboard,
                        psi_dot_operator: OutputPort, map_cells: OutputPort | None,
                        failsafe: OutputPort, video_dir: Path | None) -> VisualFeedback:
    """Wires the pan compensator (at its ``period_s``; fed the operator's yaw-rate
    command psi_dot_d too, through a lag stepped at the IMU period ``tick_s``, as the yaw
    loop follows it: ``yaw_response_time_constant_s``; ``systems/pan_compensator.py``)
    and the operator view (one tick after each frame, with the supervisor's ``failsafe``
    banner), both with the onboard camera calibration (its tilt below the horizontal
    sets k_px); with ``video_dir``, the video writer (``operator_view.mp4`` and the
    configured snapshots)."""
    builder, tick, K = w.builder, tick_s, camera.K
    hfov = 2.0 * math.atan(camera.width / (2.0 * K[0, 0]))
    tilt_down = math.asin(float(np.clip(vehicle.onboard_R_QC[2, 2], -1.0, 1.0)))  # z_C's down component
    k_px = k_px_from_camera(camera.width, hfov, tilt_down)
    compensator = w.add("pan_compensator", PanCompensator(k_px, settings.compensator))
    builder.Connect(onboard.omega_m, compensator.GetInputPort("omega_m"))
    builder.Connect(onboard.attitude.GetOutputPort("phi_theta"), compensator.GetInputPort("phi_theta_hat"))
    # psi_dot_d as the yaw loop follows it: x <- a x + (1 - a) psi_dot_d at the IMU rate
    a = math.exp(-tick / settings.yaw_response_time_constant_s)
    followed = w.add("psi_dot_d_followed", LinearSystem([[a]], [[1.0 - a]], [[1.0]], [[0.0]], tick))
    builder.Connect(psi_dot_operator, followed.get_input_port())
    builder.Connect(followed.get_output_port(), compensator.GetInputPort("psi_dot_operator"))

    n_particles = 0 if map_cells is None else map_cells.size() // 5
    period = camera.period_s
    view = w.add("operator_view", OperatorView(settings.view, K, camera.width, camera.height,
                                               vehicle.onboard_R_QC, vehicle.onboard_p_QC, period, tick, n_particles))
    builder.Connect(camera.color_image, view.GetInputPort("color_image"))
    builder.Connect(compensator.GetOutputPort("px"), view.GetInputPort("px"))
    builder.Connect(onboard.attitude.GetOutputPort("phi_theta"), view.GetInputPort("phi_theta_hat"))
    builder.Connect(failsafe, view.GetInputPort("failsafe"))
    if map_cells is not None:
        builder.Connect(map_cells, view.GetInputPort("obstacle_particles"))
    writer = None
    if video_dir is not None:
        writer = w.add("operator_video", VideoWriter(
            Path(video_dir) / VIDEO_NAME, period, 2 * tick, settings.snapshot_times_s, video_dir,
            time_caption=True))
        builder.Connect(view.GetOutputPort("view"), writer.GetInputPort("image"))

    w.log("psi_hat_s", compensator.GetOutputPort("psi_hat_s"), ["psi_hat_s"], "rad")
    w.log("px", compensator.GetOutputPort("px"), ["px"], "px")
    w.log("pan_omega_hat", compensator.GetOutputPort("omega_hat"), ["omega_hat"], "rad/s")
    w.log("pan_locked", compensator.GetOutputPort("locked"), ["locked"], "1")
    w.log("pan_bad_samples", compensator.GetOutputPort("bad_samples"), ["count"], "1")
    w.log("view_bad_inputs", view.GetOutputPort("bad_inputs"), ["count"], "1")
    return VisualFeedback(compensator, view, writer)
