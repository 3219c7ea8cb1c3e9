"""Structured-light depth noise and the synchronised RGB-D frame (paper Sec. II, Asus Xtion).

Drake's RgbdSensor renders ideal depth. This block samples colour and depth together
at the camera rate and corrupts the depth the way a Kinect-v1 / Xtion-class sensor does:

* axial noise sigma_z(z) = sigma_0 + sigma_2 (z - z_0)^2 (Nguyen, Izadi, Lovell 2012);
* disparity quantisation: d = f b / z pixels rounded to 1/``subpixel`` pixel;
* pixels outside [z_min, z_max] (and Drake's 0 / inf markers) become NaN = invalid.

The noise of frame k is drawn from a generator seeded with (seed, k): reproducible,
independent of the simulation step.
"""


from dataclasses import dataclass

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U


@dataclass
class DepthNoiseParams:
    """Depth-noise model of a structured-light RGB-D sensor."""

    enabled: bool = True
    """False: pass depth through unchanged apart from marking invalid pixels."""
    sigma_0_m: float = 0.0012
    """Constant part of the axial noise std [m] (Nguyen et al. 2012)."""
    sigma_2_per_m: float = 0.0019
    """Quadratic part of the axial noise std [1/m]: sigma_z = sigma_0 + sigma_2 (z - z_0)^2."""
    z_0_m: float = 0.4
    """Offset of the quadratic term [m]."""
    focal_baseline_px_m: float = 42.75
    """Focal length x baseline of the projector-camera pair [px m] (580 px x 0.075 m at 640x480)."""
    subpixel: int = 8
    """Disparity is quantised to 1/subpixel pixel; 0 disables quantisation."""
    z_min_m: float = 0.5
    """Nearest valid depth [m] (Xtion: ~0.5-0.8 m)."""
    z_max_m: float = 4.0
    """Farthest valid depth [m] (Xtion: ~3.5-4.5 m)."""
    seed: int = 0
    """Seed of the per-frame noise generators."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        if not 0 < self.z_min_m < self.z_max_m:
            raise ValueError("camera.depth_noise: need 0 < z_min_m < z_max_m")
        for name in ("sigma_0_m", "sigma_2_per_m", "focal_baseline_px_m", "subpixel"):
            if getattr(self, name) < 0:
                raise ValueError(f"camera.depth_noise.{name} must be non-negative")


def corrupt_depth(depth: np.ndarray, params: DepthNoiseParams, rng: np.random.Generator) -> np.ndarray:
    """Noisy, quantised depth [m] with NaN for every invalid pixel (float32).

    Only the valid pixels are corrupted (one pass over the image to find them; NaN, inf
    and Drake's 0 fail the range test), in float64 like the noise samples.
    """
    z = np.asarray(depth, dtype=np.float32).ravel()
    index = np.flatnonzero((z >= params.z_min_m) & (z <= params.z_max_m))
    zv = z[index].astype(np.float64)
    if params.enabled:
        sigma = params.sigma_0_m + params.sigma_2_per_m * (zv - params.z_0_m) ** 2
        zv += sigma * rng.standard_normal(zv.shape)
        if params.subpixel:
            fb, s = params.focal_baseline_px_m, params.subpixel
            zv = fb / (np.round(fb / zv * s) / s)
    keep = (zv >= params.z_min_m) & (zv <= params.z_max_m)
    out = np.full(z.shape, np.nan, dtype=np.float32)
    out[index[keep]] = zv[keep]
    return out.reshape(np.shape(depth))


class DepthNoiseModel(LeafSystem):
    """Samples colour + depth at the camera rate; outputs the corrupted RGB-D frame.

    .. pydrake_system::

        name: DepthNoiseModel
        input_ports:
        - color_image
        - depth_image
        output_ports:
        - color_image
        - depth_image

    Inputs from a Drake ``RgbdSensor`` (ImageRgba8U, ImageDepth32F). Outputs hold the
    last sampled frame (no feedthrough): colour unchanged, depth in metres with NaN
    marking invalid pixels.
    """

    def __init__(self, params: DepthNoiseParams, width: int, height: int, period_s: float):
        super().__init__()
        params.validate()
        self.params, self.period_s = params, period_s
        self._color_in = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self._depth_in = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(width, height)))
        self._color = self.DeclareAbstractState(AbstractValue.Make(ImageRgba8U(width, height)))
        blank = ImageDepth32F(width, height)
        blank.mutable_data[:] = np.nan
        self._depth = self.DeclareAbstractState(AbstractValue.Make(blank))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, 0.0, self._sample)
        self.DeclareStateOutputPort("color_image", self._color)
        self.DeclareStateOutputPort("depth_image", self._depth)

    def _sample(self, context, state):
        k = int(round(context.get_time() / self.period_s))
        rng = np.random.default_rng([self.params.seed, k])
        depth = self._depth_in.Eval(context)
        noisy = state.get_mutable_abstract_state(int(self._depth)).get_mutable_value()
        noisy.mutable_data[:, :, 0] = corrupt_depth(depth.data[:, :, 0], self.params, rng)
        color = state.get_mutable_abstract_state(int(self._color)).get_mutable_value()
        color.mutable_data[:] = self._color_in.Eval(context).data
