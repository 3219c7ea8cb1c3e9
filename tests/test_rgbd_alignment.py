"""The odometry's joint photometric + geometric alignment (systems/rgbd_alignment.py,
Kerl et al. IROS 2013) on rendered frames of the benchmark's plain-wall office view."""

import numpy as np
import pytest

from analysis.bench_odometry import SEQUENCES, pair_translation_errors, render_sequence
from systems.dense_odometry import DenseOdometryParams, estimate_motion_prepared, prepare_frame, rotation_angle
from systems.depth_alignment import DepthAlignmentParams
from systems.rgbd_alignment import align_frames, estimate_motion_joint

DENSE, DEPTH = DenseOdometryParams(), DepthAlignmentParams()


@pytest.fixture(scope="module")
def plain_wall_frames(tmp_path_factory):
    """Four frames along the office's plain east wall: the carpet below, the near-uniform
    panel above (analysis/bench_odometry.py)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("UAVDIAGRAM_CACHE", str(tmp_path_factory.mktemp("cache")))
        grays, depths, poses, K = render_sequence(4, 0, SEQUENCES["office_plain_wall"])
    return [prepare_frame(g, d, K, DENSE) for g, d in zip(grays, depths)], poses, grays


def _errors(T, poses, k):
    true = np.linalg.inv(poses[k + 1]) @ poses[k]
    E = np.linalg.inv(T) @ true
    return pair_translation_errors(poses[k:k + 2], [T])[0], np.degrees(rotation_angle(E[:3, :3]))


def test_both_residuals_track_the_plain_wall_view(plain_wall_frames):
    frames, poses, grays = plain_wall_frames
    assert grays[0][:100].std() < 1.0 < 20.0 < grays[0][-100:].std()  # a flat wall above the carpet
    for k in range(3):
        result = estimate_motion_joint(frames[k], frames[k + 1], DENSE, DEPTH, 2000.0, np.eye(4))
        assert result.valid, result.reason
        trans, rot = _errors(result.T_cur_ref, poses, k)
        # measured: 0.2-0.5 mm and 0.01-0.02 deg per pair (the camera moves 2.5-2.7 mm, 0.67 deg)
        assert trans < 1.5e-3 and rot < 0.1, (k, trans, rot)


def test_the_depth_term_lowers_the_error_of_the_photometric_alone(plain_wall_frames):
    frames, poses, _ = plain_wall_frames
    joint = [_errors(estimate_motion_joint(frames[k], frames[k + 1], DENSE, DEPTH, 2000.0, np.eye(4)).T_cur_ref,
                     poses, k)[0] for k in range(3)]
    photometric = [_errors(estimate_motion_prepared(frames[k], frames[k + 1], DENSE, np.eye(4)).T_cur_ref,
                           poses, k)[0] for k in range(3)]
    # measured: 0.33 against 0.56 mm on average
    assert np.mean(joint) < 0.8 * np.mean(photometric)


def test_align_frames_chooses_the_joint_alignment_or_the_photometric_one(plain_wall_frames):
    frames, _, _ = plain_wall_frames
    joint, by_depth = align_frames(frames[0], frames[1], DENSE, DEPTH, True, 2000.0, np.eye(4))
    assert joint.valid and not by_depth  # the carpet gives the photometric term its texture
    photometric, by_depth = align_frames(frames[0], frames[1], DENSE, DEPTH, True, None, np.eye(4))
    assert photometric.valid and not by_depth
    assert not np.allclose(joint.T_cur_ref, photometric.T_cur_ref)


def test_image_noise_alone_is_no_texture(plain_wall_frames):
    # the image blank but noisy, as the camera's colour noise makes it (5 DN): its
    # gradients pass texture_gradient (2 DN/px) at 11-36 % of the pixels, yet the pair
    # is aligned by depth alone, which the odometry's recovery gate then checks
    frames, _, grays = plain_wall_frames
    rng = np.random.default_rng(0)
    blank = [prepare_frame(np.clip(128 + 5 * rng.standard_normal(grays[k].shape), 0, 255).astype(np.uint8),
                           frames[k].levels[0].depth, frames[k].levels[0].K, DENSE) for k in (0, 1)]
    result, by_depth = align_frames(blank[0], blank[1], DENSE, DEPTH, True, 2000.0, np.eye(4))
    assert by_depth, "image noise alone is no texture"
    assert blank[0].usable_as_reference()  # the old test alone would have called it textured


def test_a_frame_without_depth_fails_cleanly(plain_wall_frames):
    frames, _, grays = plain_wall_frames
    no_depth = prepare_frame(grays[1], None, frames[0].levels[0].K, DENSE)
    result = estimate_motion_joint(frames[0], no_depth, DENSE, DEPTH, 2000.0, np.eye(4))
    assert not result.valid and result.reason == "too few valid pixels"
    assert np.all(np.isfinite(result.T_cur_ref))
