"""Where the camera does not look (scenarios/hall.yaml, on the RGB-D odometry with
pan-scanning): a scripted slide to the left, the side the camera never faces, towards
the end of the hall's partition. The free-space evidence has nothing there, so "no data,
no go" (systems/obstacle_avoidance.py, A5) holds the slide; with unknown space counted as
free, the same command flies into the partition. The slow tests fly every situation of
analysis/unseen_table.py whole, with the scripted and the haptic operator."""

import numpy as np
import pytest

from analysis.unseen_table import SITUATIONS, run_one, situation_overrides
from uavdiagram.config import load_scenario
from uavdiagram.run import simulate
from uavdiagram.world import SCENARIOS_DIR

#: shortened: take-off at 1 s, the slide from 5 s (0.3 m/s) until the end at 9 s
SHORT = ("duration_s=9", "output.recording=false", "supervisor.takeoff_time_s=1.0",
         "supervisor.landing_time_s=null")


def _fly(*extra):
    overrides = situation_overrides("edge_unseen", "scripted")
    overrides = tuple(o.replace("t: 11.0", "t: 5.0") for o in overrides)
    return simulate(load_scenario(SCENARIOS_DIR / "hall.yaml", overrides + SHORT + extra))


@pytest.fixture(scope="module")
def held():
    return _fly()


def test_a_slide_into_unseen_space_is_held(held):
    m = held.metrics
    assert m["collisions"] == 0
    assert m["min_true_obstacle_distance_m"] >= 0.35
    assert m["unknown_motion_limited_s"] > 3.5, "the limit acted for the whole slide"
    y = held.signals["true_position"].data[:, 1]
    assert np.ptp(y[held.signals["true_position"].t > 5.0]) < 0.15, "barely moved towards the edge"


def test_without_the_limit_the_same_slide_ends_on_the_partition():
    """The comparison that makes the test able to fail: unknown space counted as free."""
    m = _fly("obstacles.no_data_go=true").metrics
    assert m["min_true_obstacle_distance_m"] < 0.35


#: the handle's largest force on the free push through the opening (measured 1.76 N:
#: the centring spring at 22.6 mm and the cue of the velocity lag, eqs. 15-18); a
#: refused push adds the capped command's v_o (measured 2.5 N)
FREE_PUSH_FORCE_N = 1.8


@pytest.mark.slow
@pytest.mark.parametrize("operator", ["scripted", "haptic"])
@pytest.mark.parametrize("situation", sorted(SITUATIONS))
def test_every_situation_is_flown_without_contact(situation, operator):
    """The issue's bounds (0 contacts, O_Q at least 0.35 m from everything, landed) and
    what each situation is about: unseen space refused, a wall or a corner reached, the
    opening passed."""
    row = run_one(situation, operator, (), None)
    assert row["collisions"] == 0
    assert row["min_true_obstacle_distance_m"] >= 0.35
    assert row["final_mode"] == "LANDED"
    moved = np.subtract(row["final_position_m"], SITUATIONS[situation][0])
    if situation in ("edge_unseen", "wall_behind"):  # outside the sweep: refused
        assert np.linalg.norm(moved) < 0.25
        assert row["unknown_motion_limited_s"] > 10.0
        assert row["max_speed_into_unknown_mps"] < 0.1
        if operator == "haptic":  # the cap is part of v_o: the cue renders the refusal
            assert row["haptic_force_max_N"] > FREE_PUSH_FORCE_N + 0.4
    elif situation == "opening":  # beyond the partition's far face (x = 1.1)
        assert row["final_position_m"][0] > 1.4
        if operator == "haptic":
            assert row["haptic_force_max_N"] < FREE_PUSH_FORCE_N + 0.2
    else:  # pushed into the wall or the corner
        assert row["min_true_obstacle_distance_m"] < 0.6
