"""Colour-image noise and auto exposure of a consumer RGB-D camera (paper Sec. II: the
Asus Xtion's colour sensor).

Drake's RgbdSensor renders a noise-free image I_r (grey levels, 0-255) at a fixed
exposure. This block gives each frame k the exposure E_k the camera's auto exposure
chose, and the sensor's noise (the photon-transfer model of an image sensor, EMVA 1288):

    S   = E_k I_r                                   (signal [DN], per channel)
    I   = clip(round(S + n), 0, 255),  n ~ N(0, sigma_read^2 + K S)

with the read noise sigma_read [DN] and the conversion gain K [DN per electron] (the
shot noise's variance is K S), drawn independently per pixel and channel from a
generator seeded with (seed, k, 1) (the depth noise's is (seed, k)): reproducible,
independent of the simulation step and of the depth noise.

Auto exposure meters the frame's mean grey level m_k = mean(E_k I_r) and, when it lies
outside the dead band |log2(m_k / m*)| <= ``dead_band_ev`` around the target m*, moves
the exposure of the next frame towards the target by the fraction ``rate`` of the error
(in EV), in whole steps of ``step_ev`` (at least one), within [E_min, E_max]:

    Delta_k = round(rate log2(m* / m_k) / step) step,  E_{k+1} = clip(E_k 2^Delta_k)

so the image's brightness jumps by a step (9 % for 1/8 EV) between two frames when the
view gets brighter or darker, as a consumer camera's does; the photometric odometry must
tolerate it (``DenseOdometryParams.exposure_compensation``). Saturated pixels clip at 255.
"""

from dataclasses import dataclass

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import ImageRgba8U


@dataclass
class ColorNoiseParams:
    """Noise and auto exposure of the colour camera (module docstring)."""

    read_noise_dn: float = 2.0
    """sigma_read: read noise [DN of 255] (small-pixel consumer sensors at indoor gain: 1.5-3)."""
    conversion_gain_dn_per_e: float = 0.2
    """K: grey levels per photo-electron [DN/e-] (a ~5000 e- full well at 4-8x analogue
    gain on 8 bits); the shot noise at mid grey (128 DN) is 5.1 DN, with the read noise
    5.4 DN: a signal-to-noise ratio of ~24, typical of a webcam indoors."""
    target_grey_dn: float = 110.0
    """m*: the mean grey level auto exposure aims at [DN]."""
    dead_band_ev: float = 0.25
    """Auto exposure acts only when the metered mean is more than this off the target [EV]."""
    rate: float = 0.5
    """Fraction of the error (in EV) corrected per frame [1]."""
    step_ev: float = 0.125
    """Exposure changes in whole steps of this [EV] (1/8 EV: 9 % brightness)."""
    min_exposure: float = 0.25
    """E_min: shortest exposure relative to the renderer's [1]."""
    max_exposure: float = 4.0
    """E_max: longest exposure relative to the renderer's [1]."""
    seed: int = 0
    """Seed of the per-frame noise generators."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        for name, lowest, included in (("read_noise_dn", 0.0, True), ("conversion_gain_dn_per_e", 0.0, True),
                                       ("target_grey_dn", 0.0, False), ("dead_band_ev", 0.0, True),
                                       ("rate", 0.0, True), ("step_ev", 0.0, False),
                                       ("min_exposure", 0.0, False)):
            value = getattr(self, name)
            if not (np.isfinite(value) and (value >= lowest if included else value > lowest)):
                raise ValueError(f"realism.color_noise.{name} must be a finite number "
                                 f"{'>=' if included else '>'} {lowest:g}, got {value!r}")
        if not self.target_grey_dn < 255:
            raise ValueError(f"realism.color_noise.target_grey_dn must be below 255, got {self.target_grey_dn!r}")
        if not self.rate <= 1:
            raise ValueError(f"realism.color_noise.rate must lie in [0, 1], got {self.rate!r}")
        if not (self.min_exposure <= 1.0 and np.isfinite(self.max_exposure) and self.max_exposure >= 1.0):
            raise ValueError("realism.color_noise: need min_exposure <= 1 <= max_exposure (the camera "
                             f"starts at the renderer's exposure), got {self.min_exposure!r}, {self.max_exposure!r}")


def noisy_color(rgb: np.ndarray, exposure: float, params: ColorNoiseParams,
                rng: np.random.Generator) -> np.ndarray:
    """The uint8 image (h, w, 3) the sensor reads from the rendered ``rgb`` (h, w, 3) at
    ``exposure`` (module docstring)."""
    signal = np.asarray(rgb, dtype=np.float32) * np.float32(exposure)
    std = np.sqrt(np.float32(params.read_noise_dn ** 2) + np.float32(params.conversion_gain_dn_per_e) * signal)
    signal += std * rng.standard_normal(signal.shape, dtype=np.float32)
    return np.clip(np.rint(signal), 0, 255).astype(np.uint8)


def next_exposure(exposure: float, metered_dn: float, params: ColorNoiseParams) -> float:
    """E_{k+1} from E_k and the metered mean m_k (module docstring)."""
    error_ev = float(np.log2(params.target_grey_dn / max(metered_dn, 1e-3)))
    if abs(error_ev) <= params.dead_band_ev:
        return exposure
    steps = round(params.rate * error_ev / params.step_ev)
    steps = steps if steps != 0 else int(np.sign(error_ev))
    return float(np.clip(exposure * 2.0 ** (steps * params.step_ev), params.min_exposure, params.max_exposure))


class ColorNoiseModel(LeafSystem):
    """Samples the rendered colour image at the camera rate; outputs what the sensor reads.

    .. pydrake_system::

        name: ColorNoiseModel
        input_ports:
        - color_image
        output_ports:
        - color_image
        - exposure

    ``color_image`` in: ImageRgba8U from a Drake ``RgbdSensor``; out: the noisy image at
    the auto exposure's E_k (alpha 255), held between frames (sampled at the same instants
    as the depth, ``DepthNoiseModel``). ``exposure`` (2): E_k [1] and the metered mean
    grey level m_k [DN] of the current frame (NaN before the first).
    """

    def __init__(self, params: ColorNoiseParams, width: int, height: int, period_s: float):
        super().__init__()
        params.validate()
        self.params, self.period_s = params, period_s
        self._color_in = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self._color = self.DeclareAbstractState(AbstractValue.Make(ImageRgba8U(width, height)))
        self._exposure = self.DeclareDiscreteState(BasicVector([1.0, np.nan]))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, 0.0, self._sample)
        self.DeclareStateOutputPort("color_image", self._color)
        self.DeclareStateOutputPort("exposure", self._exposure)

    def _sample(self, context, state):
        k = int(round(context.get_time() / self.period_s))
        rgb = self._color_in.Eval(context).data[:, :, :3]
        held = state.get_mutable_discrete_state(int(self._exposure))
        exposure, metered = held.GetAtIndex(0), held.GetAtIndex(1)
        if np.isfinite(metered):  # the first frame keeps the initial exposure
            exposure = next_exposure(exposure, metered, self.params)
        out = state.get_mutable_abstract_state(int(self._color)).get_mutable_value()
        out.mutable_data[:, :, :3] = noisy_color(rgb, exposure, self.params,
                                                 np.random.default_rng([self.params.seed, k, 1]))
        out.mutable_data[:, :, 3] = 255
        held.SetFromVector([exposure, float(np.mean(rgb, dtype=np.float64)) * exposure])
