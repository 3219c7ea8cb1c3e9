"""Colour noise and auto exposure (systems/color_noise.py)."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageRgba8U

from systems.color_noise import ColorNoiseModel, ColorNoiseParams, next_exposure, noisy_color


def test_the_noise_of_a_flat_grey_is_read_plus_shot_noise():
    params = ColorNoiseParams()
    grey = np.full((200, 200, 3), 100, np.uint8)
    image = noisy_color(grey, 1.2, params, np.random.default_rng(0)).astype(float)
    # S = 1.2 x 100 = 120 DN: sigma = sqrt(2^2 + 0.2 x 120) = sqrt(28) = 5.29 DN
    assert image.mean() == pytest.approx(120.0, abs=0.1)
    assert image.std() == pytest.approx(math.sqrt(28.0), rel=0.02)


def test_noise_is_seeded_and_saturates_at_255():
    params = ColorNoiseParams()
    bright = np.full((50, 50, 3), 240, np.uint8)
    a = noisy_color(bright, 2.0, params, np.random.default_rng([0, 3]))
    assert np.array_equal(a, noisy_color(bright, 2.0, params, np.random.default_rng([0, 3])))
    assert a.dtype == np.uint8 and (a == 255).all()


def test_auto_exposure_holds_in_the_dead_band_and_steps_towards_the_target():
    params = ColorNoiseParams()  # target 110 DN, dead band 1/4 EV, rate 1/2, steps of 1/8 EV
    assert next_exposure(1.0, 110.0 * 2 ** 0.2, params) == 1.0
    # 1 EV too bright: half the error is 1/2 EV = 4 steps down
    assert next_exposure(1.0, 220.0, params) == pytest.approx(2 ** -0.5)
    # 0.3 EV too dark: half is 0.15 EV, rounded to one step up
    assert next_exposure(1.0, 110.0 * 2 ** -0.3, params) == pytest.approx(2 ** 0.125)
    assert next_exposure(3.9, 1.0, params) == params.max_exposure


def test_the_camera_steps_its_exposure_when_the_view_darkens():
    params = ColorNoiseParams()
    model = ColorNoiseModel(params, 40, 30, 1 / 30)
    simulator = Simulator(model)
    context = simulator.get_mutable_context()
    frame = ImageRgba8U(40, 30)
    frame.mutable_data[:] = 110
    model.get_input_port().FixValue(context, frame)
    simulator.AdvanceTo(0.05)  # frames at 0 and 1/30 s: on target, exposure 1
    assert model.GetOutputPort("exposure").Eval(context)[0] == 1.0
    frame.mutable_data[:, :, :3] = 55  # one EV darker
    model.get_input_port().FixValue(context, frame)
    simulator.AdvanceTo(0.08)  # frame 2 metered 55 DN at exposure 1
    exposure, metered = model.GetOutputPort("exposure").Eval(context)
    assert exposure == 1.0 and metered == pytest.approx(55.0)
    simulator.AdvanceTo(0.11)  # frame 3: half the 1 EV error, 4 steps of 1/8 EV
    assert model.GetOutputPort("exposure").Eval(context)[0] == pytest.approx(2 ** 0.5)
    image = model.get_output_port(0).Eval(context).data
    assert image[:, :, :3].mean() == pytest.approx(55 * 2 ** 0.5, abs=1.0) and (image[:, :, 3] == 255).all()


@pytest.mark.parametrize("field, value", [("read_noise_dn", -1.0), ("step_ev", 0.0), ("rate", 1.5),
                                          ("target_grey_dn", 300.0), ("max_exposure", 0.1), ("min_exposure", 2.0)])
def test_invalid_noise_parameters_are_named(field, value):
    with pytest.raises(ValueError, match=f"color_noise.*{field}"):
        ColorNoiseParams(**{field: value}).validate()

