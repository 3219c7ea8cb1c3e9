"""Fault injection on vector signals: replacement inside the window, or an added offset
(a bias step); outside the window the signal passes unchanged."""

import numpy as np
import pytest

from systems.signal_fault import SignalFault
from uavdiagram.config import load_scenario

U = np.array([1.0, -2.0, 0.5])


def _output(fault: SignalFault, t: float) -> np.ndarray:
    context = fault.CreateDefaultContext()
    context.SetTime(t)
    fault.get_input_port().FixValue(context, U)
    return fault.get_output_port().Eval(context)


@pytest.mark.parametrize("t, expected", [(0.99, U), (1.0, [0.05] * 3), (1.99, [0.05] * 3), (2.0, U)])
def test_replacement_inside_the_window(t, expected):
    np.testing.assert_array_equal(_output(SignalFault(3, 1.0, 2.0, 0.05), t), expected)


@pytest.mark.parametrize("t, expected", [(0.5, U), (1.5, U + 0.05), (2.5, U)])
def test_an_offset_adds_to_the_signal(t, expected):
    np.testing.assert_array_equal(_output(SignalFault(3, 1.0, 2.0, 0.05, offset=True), t), expected)


def test_an_empty_window_is_refused():
    with pytest.raises(ValueError, match="end_s"):
        SignalFault(3, 1.0, 1.0, 0.0)


def test_offset_on_an_image_is_refused_naming_the_signal():
    with pytest.raises(ValueError, match="offset.*camera.color_image"):
        load_scenario(None, ("faults=[{signal: camera.color_image, start_s: 1, end_s: 2, "
                             "value: 5, offset: true}]",))
