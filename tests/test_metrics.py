"""The metrics equal evo's (ATE, RPE as NWM calls them) and scikit-image's (PSNR, SSIM)."""

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.core.trajectory import PoseTrajectory3D
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from swam_pipeline.metrics import ate, final_distance, psnr, rpe, ssim, success_curve, success_rate


def evo_path(xy: np.ndarray) -> PoseTrajectory3D:
    positions = np.column_stack([xy, np.zeros(len(xy))])
    orientations = np.tile([1.0, 0.0, 0.0, 0.0], (len(xy), 1))
    return PoseTrajectory3D(
        positions_xyz=positions, orientations_quat_wxyz=orientations, timestamps=np.arange(len(xy), dtype=float)
    )


def evo_ate_rpe(predicted, true):
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((evo_path(true), evo_path(predicted)))
    relative = evo_metrics.RPE(
        evo_metrics.PoseRelation.translation_part,
        delta=1,
        delta_unit=evo_metrics.Unit.frames,
        rel_delta_tol=0.1,
        all_pairs=False,
    )
    relative.process_data((evo_path(true), evo_path(predicted)))
    return ape.get_statistic(evo_metrics.StatisticsType.rmse), relative.get_statistic(evo_metrics.StatisticsType.rmse)


@pytest.mark.parametrize("seed", range(20))
def test_ate_and_rpe_equal_evo_on_random_trajectories(seed):
    rng = np.random.default_rng(seed)
    true = np.cumsum(rng.normal([1.0, 0.0], 0.4, (8, 2)), axis=0)
    predicted = true + rng.normal(0, rng.uniform(0.05, 2.0), (8, 2))
    expected_ate, expected_rpe = evo_ate_rpe(predicted, true)
    assert ate(predicted, true) == pytest.approx(expected_ate, rel=1e-12, abs=1e-12)
    assert rpe(predicted, true) == pytest.approx(expected_rpe, rel=1e-12, abs=1e-12)


def test_success_counts_final_positions_within_tau():
    true = np.zeros((8, 2))
    distances = [final_distance(np.full((8, 2), d / np.sqrt(2)), true) for d in (0.2, 0.5, 0.9, 1.5)]
    np.testing.assert_allclose(distances, [0.2, 0.5, 0.9, 1.5])
    assert [success_rate(distances, tau) for tau in (1.0, 0.5, 0.25)] == [0.75, 0.5, 0.25]
    taus, curve = success_curve(distances)
    assert curve[0] == 0.0 and curve[-1] == 1.0 and np.all(np.diff(curve) >= 0) and taus[-1] == 3.0


@pytest.mark.parametrize("shape,data_range", [((32, 32, 3), 255.0), ((64, 48, 3), 255.0), ((40, 40), 2.0)])
def test_psnr_and_ssim_equal_scikit_image(shape, data_range):
    rng = np.random.default_rng(len(shape))
    if data_range == 255.0:
        true = rng.integers(0, 256, shape).astype(np.uint8)
        predicted = np.clip(true + rng.normal(0, 20, shape), 0, 255).astype(np.uint8)
        channel_axis = -1
    else:
        true = rng.uniform(-1, 1, shape)
        predicted = np.clip(true + rng.normal(0, 0.2, shape), -1, 1)
        channel_axis = None
    assert psnr(predicted, true, data_range) == pytest.approx(
        peak_signal_noise_ratio(true, predicted, data_range=data_range), rel=1e-12
    )
    expected = structural_similarity(true, predicted, data_range=data_range, channel_axis=channel_axis)
    assert ssim(predicted, true, data_range) == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_the_goal_pose_oracle_is_exact_on_a_straight_drive_and_keeps_both_headings():
    from swam_pipeline.baselines.oracle import goal_pose_curve

    straight = np.stack([np.arange(1, 9) * 0.7, np.zeros(8)], 1)
    np.testing.assert_allclose(goal_pose_curve(straight[-1], 0.0, 8), straight, atol=1e-12)
    curve = goal_pose_curve(np.array([3.0, 2.0]), 1.1, 400)
    points = np.concatenate([np.zeros((1, 2)), curve])
    first, last = points[1] - points[0], points[-1] - points[-2]
    assert abs(np.arctan2(first[1], first[0])) < 1e-2 and abs(np.arctan2(last[1], last[0]) - 1.1) < 1e-2
    np.testing.assert_allclose(curve[-1], [3.0, 2.0])


def test_the_distance_oracle_keeps_the_mean_paths_shape_at_the_true_length():
    from swam_pipeline.baselines.oracle import distance_scaled_path, headroom_share, path_length

    mean = np.stack([np.arange(1, 9) * 0.5, np.linspace(0, 0.4, 8)], 1)
    truth = np.stack([np.arange(1, 9) * 1.2, -np.linspace(0, 1.0, 8)], 1)
    scaled = distance_scaled_path(mean, truth)
    assert path_length(scaled) == pytest.approx(path_length(truth))
    np.testing.assert_allclose(scaled / np.linalg.norm(scaled[-1]), mean / np.linalg.norm(mean[-1]))
    assert headroom_share(0.6, 1.2, 0.2) == pytest.approx(0.6) and headroom_share(1.0, 0.2, 0.2) is None
