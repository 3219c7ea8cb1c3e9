"""Fault injection: replaces a vector signal or an image by a fixed value inside a
time window (or adds the value to a vector signal: a bias step).

Used by scenarios and tests to exercise the defined fallbacks of the estimators and
the tracker (e.g. NaN from the IMU, a frozen velocity estimate, a depth outage).
"""


import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem


class SignalFault(LeafSystem):
    """y = value (with ``offset``: y = u + value) for start_s <= t < end_s, else y = u.

    .. pydrake_system::

        name: SignalFault
        input_ports:
        - u
        output_ports:
        - y
    """

    def __init__(self, size: int, start_s: float, end_s: float, value: float, offset: bool = False):
        super().__init__()
        if end_s <= start_s:
            raise ValueError("fault: end_s must be after start_s")
        self.start_s, self.end_s, self.value, self.offset = start_s, end_s, value, offset
        self._u = self.DeclareVectorInputPort("u", size)
        self.DeclareVectorOutputPort("y", size, self._calc)

    def _calc(self, context, output):
        u = self._u.Eval(context)
        if not self.start_s <= context.get_time() < self.end_s:
            output.SetFromVector(u)
        else:
            output.SetFromVector(u + self.value if self.offset else np.full(u.shape, self.value))


class ImageFault(LeafSystem):
    """Image y = u with every pixel set to ``value`` for start_s <= t < end_s; with
    ``pixel`` = (u, v) only that pixel; with ``missing`` an empty (0 x 0) image instead.

    Models a sensor outage: depth NaN = no valid pixel; a uniform colour = a
    textureless view; one depth pixel at 0.05 m = an outlier; an empty image = frames
    that never arrived (a USB/driver drop-out). Alpha of a colour image stays opaque.

    .. pydrake_system::

        name: ImageFault
        input_ports:
        - u
        output_ports:
        - y
    """

    def __init__(self, image_model, start_s: float, end_s: float, value: float,
                 pixel=None, missing: bool = False):
        super().__init__()
        if end_s <= start_s:
            raise ValueError("fault: end_s must be after start_s")
        if pixel is not None and not (len(pixel) == 2 and 0 <= pixel[0] < image_model.width()
                                      and 0 <= pixel[1] < image_model.height()):
            raise ValueError(f"fault: pixel {list(pixel)} is not (u, v) inside the "
                             f"{image_model.width()} x {image_model.height()} image")
        self.start_s, self.end_s, self.value = start_s, end_s, value
        self.pixel, self.missing = (None if pixel is None else tuple(int(i) for i in pixel)), missing
        self._u = self.DeclareAbstractInputPort("u", AbstractValue.Make(image_model))
        self.DeclareAbstractOutputPort("y", lambda: AbstractValue.Make(image_model), self._calc)

    def _calc(self, context, output):
        image = output.get_mutable_value()
        active = self.start_s <= context.get_time() < self.end_s
        if active and self.missing:
            image.resize(0, 0)
            return
        image.resize(*self._u.Eval(context).data.shape[1::-1])
        image.mutable_data[:] = self._u.Eval(context).data
        if active:
            channels = min(image.data.shape[2], 3)
            if self.pixel is None:
                image.mutable_data[:, :, :channels] = self.value
            else:
                u, v = self.pixel
                image.mutable_data[v, u, :channels] = self.value
