"""Closed-loop obstacle scenarios (the whole diagram, on the RGB-D odometry): the operator
pushes the haptic device straight at the arena's central column (0.5 m x 0.5 m x 3 m at
(0.3, -0.2)) and holds the push, with pan-scanning and "no data, no go" as the scenario
files fly. The camera (30 deg down, 58 deg vertical FOV, ~0.5 m minimum range) sees the
near column only below the vehicle; with plain 3-D distances the avoidance pushed
up-and-back, the vehicle climbed ~0.4 m and crept into the column (5 collisions,
0.22 m). With the avoidance's vertical band (``systems/obstacle_avoidance.py``, A0) and
the map's longer memory of the camera's blind zone (``blind_max_age_s`` of
``systems/obstacle_map.py``) it stops near d_safe = 0.45 m without collision and is
held there against the push (measured, odometry, pan on, seed 0: stopped at 0.51 m
from 9.5 s, crept to 0.447 m at 12.7 s as the pan swings the column in and out of view,
pushed back to 0.53 m by 14.0 s)."""

import numpy as np
import pytest

from uavdiagram.config import PROFILES, load_scenario
from uavdiagram.run import simulate

#: The memory test isolates the map's memory: the camera's 45 deg wedge fixed (no
#: pan-scanning, which would sweep the column back into view) and unknown space counted
#: as free ("no data, no go" would hold the slide before the memory is needed; tested in
#: test_unseen_space.py and analysis/unseen_table.py).
MEMORY_ONLY = ["reference.generator.pan_scanning=false", "obstacles.no_data_go=true"]

# the avoidance's mechanisms with ideal sensing (the realistic profile flies the whole
# arena and office in tests/test_paper_runs.py)
PUSH_AT_THE_COLUMN = [*PROFILES["ideal_sensing"],
    "output.recording=false", "duration_s=14",
    "operator=!HapticOperator {}", "supervisor.takeoff_time_s=2.0",
    "vehicle.initial_position_m=[-2.5, -0.2, 0.0]", "vehicle.initial_yaw_deg=-45",
    "operator.hand_script=[{t: 0, q: [0,0,0]}, {t: 4.5, q: [0,0,0]}, {t: 5.0, q: [0.045,0,0]}]",
]


@pytest.fixture(scope="module")
def push_at_the_column():
    return simulate(load_scenario(None, PUSH_AT_THE_COLUMN))


@pytest.mark.xdist_group("test_obstacle_scenarios.push_at_the_column")
def test_pushing_at_the_column_does_not_collide(push_at_the_column):
    metrics = push_at_the_column.metrics
    assert metrics["collisions"] == 0
    assert metrics["min_true_obstacle_distance_m"] >= 0.35


@pytest.mark.xdist_group("test_obstacle_scenarios.push_at_the_column")
def test_pushing_at_the_column_ends_held_back(push_at_the_column):
    """Held near d_safe against the steady push (the push-back of the barrier; the
    operator's command, deflected by the force feedback, then slides the vehicle along
    the face towards the column's edge, which the avoidance allows), and no longer
    approaching at the end."""
    proximity = push_at_the_column.signals["proximity"]
    t, d = proximity.t, proximity.data[:, 0]
    end = t[-1]
    assert d[-1] >= 0.35
    held = t >= 9.5
    assert 0.40 <= d[held].min() and d[held].max() <= 0.55
    # approach speed towards the column over the last second (slope of the true
    # distance, i.e. the velocity along the direction to its nearest point): ~0
    last = t >= end - 1.0
    approach = -np.polyfit(t[last], d[last], 1)[0]
    assert approach <= 0.03


@pytest.mark.xdist_group("test_obstacle_scenarios.push_at_the_column")
def test_pushing_at_the_column_is_pushed_back(push_at_the_column):
    """Paper Fig. 8: once the distance falls below d_safe the vehicle is pushed back
    while the operator still pushes (measured: from 0.447 m at 12.7 s to 0.53 m)."""
    s = push_at_the_column.signals
    t, d = s["proximity"].t, s["proximity"].data[:, 0]
    window = (t >= 8.0) & (t <= t[-1] - 1.0)
    i = np.flatnonzero(window)[np.argmin(d[window])]
    assert d[i] < 0.45, "premise: the push brings it inside d_safe"
    after = (t >= t[i]) & (t <= t[i] + 1.5)
    assert d[after].max() >= d[i] + 0.01
    assert np.all(s["q_intended"].at(t[after])[:, 0] > 0.04), "the hand keeps pushing"


@pytest.mark.xdist_group("test_obstacle_scenarios.push_at_the_column")
def test_the_haptic_cue_rises_when_the_obstacle_pushes_back(push_at_the_column):
    """Eqs. 15-18: the cue follows the velocity error, so the operator feels the column:
    the force against the push (-tau_x, D is NED: x forward) while held at the column is
    several times that of the free cruise before it."""
    tau = push_at_the_column.signals["tau_applied"]
    cruise = (tau.t >= 6.5) & (tau.t < 8.0)
    held = (tau.t >= 9.5) & (tau.t < 12.0)
    against_cruise, against_held = -tau.data[cruise, 0].mean(), -tau.data[held, 0].mean()
    assert against_held > 3.0 and against_held > 2.0 * against_cruise, (against_cruise, against_held)


def _coverage(pan_scanning: bool) -> float:
    """Mean azimuth span of the local map while flying forward for ~14 s."""
    overrides = [
        "output.recording=false", "duration_s=16",
        "operator=!HapticOperator {}", "supervisor.takeoff_time_s=1.5",
        f"reference.generator.pan_scanning={str(pan_scanning).lower()}",
        "vehicle.initial_position_m=[-4.0, 1.5, 0.0]", "vehicle.initial_yaw_deg=-45",
        "operator.hand_script=[{t: 0, q: [0,0,0]}, {t: 4.5, q: [0,0,0]}, {t: 5.0, q: [0.03,0,0]}]",
    ]
    return simulate(load_scenario(None, overrides)).metrics["map_azimuth_coverage_deg"]


def test_pan_scanning_widens_the_map():
    """Sec. III/V: the pan-scanning sweeps the camera, so the map covers a much wider
    azimuth around the UAV (measured, odometry, seed 0: 105.0 deg with, 78.2 deg
    without; 121.3 and 70.5 on the ideal velocity source)."""
    with_pan, without_pan = _coverage(True), _coverage(False)
    assert with_pan > 1.25 * without_pan, (with_pan, without_pan)


#: the column's centre in W and the camera's horizontal half field of view around its
#: 45 deg mount [deg] (portrait 240 x 320 at 58 deg vertical: ~45 deg horizontal)
COLUMN_CENTRE_W = np.array([0.3, -0.2])
CAMERA_AZIMUTH_DEG, CAMERA_HALF_FOV_DEG = 45.0, 22.5

SIDEWAYS_AFTER_A_TURN = [*PROFILES["ideal_sensing"], 
    "output.recording=false", "duration_s=11",
    "supervisor.takeoff_time_s=1.0", *MEMORY_ONLY,
    # the column 1.6 m away, 45 deg right of the nose: in the middle of the camera's view
    "vehicle.initial_position_m=[-0.83, 0.93, 0.0]", "vehicle.initial_yaw_deg=0",
    # turn 45 deg left (the column leaves the view: 90 deg right), then slide right at it
    "operator.script=[{t: 0, v: [0,0,0], psi_dot: 0}, {t: 4.0, v: [0,0,0], psi_dot: -0.785},"
    " {t: 5.0, v: [0,0,0], psi_dot: 0}, {t: 5.3, v: [0,0.5,0], psi_dot: 0}]",
]


@pytest.fixture(scope="module")
def sideways_after_a_turn():
    return simulate(load_scenario(None, SIDEWAYS_AFTER_A_TURN))


def test_sideways_approach_from_memory_does_not_collide(sideways_after_a_turn):
    """Sec. V: the map remembers the column the camera saw before the turn, so the
    avoidance stops a sideways approach it cannot see (measured, odometry, pan off,
    seed 0: min 0.419 m true; before the map limited its overwrites to the camera's
    view, the column was forgotten at the view's border and hit at 0.27 m)."""
    run = sideways_after_a_turn
    truth = run.signals["true_position"]
    yaw = run.signals["true_euler"].at(truth.t)[:, 2]
    to_column = COLUMN_CENTRE_W - truth.data[:, :2]
    # bearing of the column from the nose, positive to the right (NED psi; W is NWU)
    bearing = np.degrees(np.arctan2(-to_column[:, 1], to_column[:, 0])) - np.degrees(yaw)
    approach = truth.t >= 5.3
    assert np.all(bearing[approach] > CAMERA_AZIMUTH_DEG + CAMERA_HALF_FOV_DEG + 10), \
        "premise: the column is outside the camera's view during the approach"
    assert np.all(np.abs(bearing[truth.t < 3.9] - 45.0) < 10), "premise: seen before the turn"
    metrics = run.metrics
    assert metrics["collisions"] == 0
    assert metrics["min_true_obstacle_distance_m"] >= 0.35
    assert run.signals["v_o"].data[:, 1].min() < -0.2, "the avoidance opposed the slide"


#: flying at 0.3 m/s along the camera's axis (45 deg right of the nose: +x_W) into the
#: open arena, which the camera sees ahead
DEPTH_FAULTS_SPEED_MPS = 0.3
DEPTH_FAULTS = [*PROFILES["ideal_sensing"], 
    "output.recording=false", "duration_s=11.5", "supervisor.takeoff_time_s=1.0",
    "vehicle.initial_position_m=[-4.0, 1.5, 0.0]", "vehicle.initial_yaw_deg=-45",
    "operator.script=[{t: 0, v: [0,0,0], psi_dot: 0}, {t: 2.5, v: [0.2121,0.2121,0], psi_dot: 0}]",
    "faults=[{signal: camera.depth_image, start_s: 5.0, end_s: 5.1, value: .nan},"
    " {signal: camera.depth_image, start_s: 6.0, end_s: 6.1, value: 0.0},"
    " {signal: camera.depth_image, start_s: 7.0, end_s: 9.0, value: 0.05, pixel: [120, 160]},"
    " {signal: camera.depth_image, start_s: 10.0, end_s: 10.5, missing: true},"
    " {signal: camera.color_image, start_s: 10.0, end_s: 10.5, missing: true}]",
]


@pytest.fixture(scope="module")
def depth_faults():
    return simulate(load_scenario(None, DEPTH_FAULTS))


def test_bad_depth_frames_are_handled_and_logged(depth_faults):
    """The full loop (odometry, pan on, "no data, no go") through an all-NaN depth frame,
    an all-zero one, a 0.05 m outlier pixel for 2 s and 0.5 s of frames that never
    arrive: no phantom obstacle stops the vehicle, the missing frames are counted,
    nothing NaN reaches a rotor, and it keeps flying (measured, seed 0: 0.98 m from
    anything, never held by the unseen-space cap)."""
    run = depth_faults
    metrics, s = run.metrics, run.signals
    assert metrics["collisions"] == 0 and metrics["nan_events"] == 0
    assert metrics["min_true_obstacle_distance_m"] >= 0.35
    assert metrics["unknown_motion_limited_s"] == 0.0, "premise: it flies where the camera looks"
    assert np.isfinite(s["rotor_command"].data).all()
    missing = s["missing_depth_frames"].data[-1, 0]
    assert missing == 15, "0.5 s of frames at 30 Hz counted as missing"
    assert s["odometry_failures"].data[-1, 0] >= missing
    v = s["true_v_H"]
    for start, end in ((5.0, 5.6), (6.0, 6.6), (7.0, 9.0), (10.0, 11.0)):
        window = (v.t >= start) & (v.t < end)
        speed = np.linalg.norm(v.data[window, :2], axis=1).mean()
        assert speed > 0.8 * DEPTH_FAULTS_SPEED_MPS, f"slowed down by the fault at {start} s"
    v_o = s["v_o"]
    assert np.abs(v_o.data[(v_o.t >= 7.0) & (v_o.t < 9.0)]).max() < 0.02, "the outlier became an obstacle"
    z = s["true_position"].data[:, 2]
    assert np.abs(z[s["true_position"].t > 3.0] - 1.0).max() < 0.15
