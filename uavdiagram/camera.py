"""The onboard RGB-D camera in the diagram (paper Sec. II: an Asus Xtion): Drake's
RgbdSensor on the vehicle's camera link (frame C) and the structured-light depth model,
with the configured faults on both images."""

from dataclasses import dataclass

import numpy as np

from pydrake.math import RigidTransform
from pydrake.systems.framework import OutputPort
from pydrake.systems.sensors import RgbdSensor

from systems.color_noise import ColorNoiseModel, ColorNoiseParams
from systems.depth_noise import DepthNoiseModel
from uavdiagram.config import CameraSettings
from uavdiagram.rendering import add_render_engine
from uavdiagram.wiring import Wiring


@dataclass
class CameraFrames:
    """The RGB-D frames as the onboard software receives them (faults applied), their
    intrinsics K, size [px] and period [s]."""

    color_image: OutputPort
    depth_image: OutputPort
    K: np.ndarray
    width: int
    height: int
    period_s: float


def add_camera(w: Wiring, settings: CameraSettings, scene_graph, plant, model,
               color_noise: ColorNoiseParams | None = None) -> CameraFrames:
    """RgbdSensor on the camera link of ``model`` + the depth model (+ the colour noise
    and auto exposure, sampled at the same instants)."""
    rgbd = settings.rgbd
    add_render_engine(scene_graph, rgbd.renderer_name)
    color_camera, depth_camera = rgbd.MakeCameras()
    camera_frame = plant.GetBodyFrameIdOrThrow(plant.GetBodyByName("camera", model).index())
    sensor = w.add("rgbd_sensor", RgbdSensor(camera_frame, RigidTransform(), color_camera, depth_camera))
    w.builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    depth_noise = w.add("depth_noise", DepthNoiseModel(
        settings.depth_noise, rgbd.width, rgbd.height, 1.0 / rgbd.fps))
    w.builder.Connect(sensor.color_image_output_port(), depth_noise.GetInputPort("color_image"))
    w.builder.Connect(sensor.depth_image_32F_output_port(), depth_noise.GetInputPort("depth_image"))
    color_image = depth_noise.GetOutputPort("color_image")
    if color_noise is not None:
        noisy = w.add("color_noise", ColorNoiseModel(color_noise, rgbd.width, rgbd.height, 1.0 / rgbd.fps))
        w.builder.Connect(sensor.color_image_output_port(), noisy.GetInputPort("color_image"))
        color_image = noisy.GetOutputPort("color_image")
        w.log("camera_exposure", noisy.GetOutputPort("exposure"), ["exposure", "metered_dn"], "1, DN",
              period=1.0 / rgbd.fps)
    intrinsics = color_camera.core().intrinsics()
    K = np.array([[intrinsics.focal_x(), 0.0, intrinsics.center_x()],
                  [0.0, intrinsics.focal_y(), intrinsics.center_y()],
                  [0.0, 0.0, 1.0]])
    return CameraFrames(w.source("camera.color_image", color_image),
                        w.source("camera.depth_image", depth_noise.GetOutputPort("depth_image")),
                        K, rgbd.width, rgbd.height, 1.0 / rgbd.fps)
