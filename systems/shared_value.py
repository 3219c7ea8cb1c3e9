"""A Python value kept in Drake abstract state that is shared, not deep-copied.

Drake clones every abstract value of a Context whenever it copies the state (for each
unrestricted update it copies the whole diagram's state into the update buffer, and
back), and a Python value is cloned with ``copy.deepcopy``. For large values (an image
canvas, an image pyramid) that is milliseconds per copy, several times per camera frame.
A value that is never mutated after it is stored can be shared by every copy instead:
the update that changes it stores a new ``SharedValue``.
"""

import numpy as np


class SharedValue:
    """Holds ``value``; copies (``copy.copy``, ``copy.deepcopy``) return this same holder.

    The holder's contract is that ``value`` is never mutated once stored; numpy arrays
    are made read-only to enforce it (a write raises ``ValueError``).
    """

    __slots__ = ("value",)

    def __init__(self, value):
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
        self.value = value

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self
