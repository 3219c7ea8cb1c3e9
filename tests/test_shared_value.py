"""SharedValue: abstract-state values shared by state copies instead of deep-copied."""

import copy

import numpy as np
import pytest

from pydrake.common.value import AbstractValue

from systems.shared_value import SharedValue


def test_copies_share_the_holder_and_the_array():
    array = np.arange(6.0)
    held = SharedValue(array)
    assert copy.copy(held) is held
    assert copy.deepcopy(held) is held
    assert copy.deepcopy({"a": held})["a"].value is array


def test_a_stored_array_cannot_be_mutated():
    held = SharedValue(np.zeros(3))
    with pytest.raises(ValueError):
        held.value[0] = 1.0


def test_drake_clones_of_the_abstract_value_share_it():
    value = AbstractValue.Make(SharedValue(np.ones((2, 2))))
    clone = value.Clone()
    assert clone.get_value() is value.get_value()
