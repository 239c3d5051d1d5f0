"""GaussianMapper on a short simulator drive: optimisation lowers a held-out view's loss and its
rendered cost matches the segmentation cost image there (issue #5, Tests).

The robot (ghost preset) is placed every 0.6 m along the start heading of scenario S4 (seed 0:
lawn, a dirt patch, a tall-grass field ahead with bushes in it); at each pose one OS1 scan (true
pose, points taken to odom) and one camera frame are taken; the frame goes through the colour
segmentation backend with its default configuration, and its cost image (NaN where no rule fires,
e.g. the sky) is what the mapper integrates. The held-out view is a pose between two of those,
0.2 m to the side and turned by 0.05 rad, whose scan and frame are never integrated.
"""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig
from splatblox_ros.core.gsplat.keyframes import CostImageResampler
from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.segmentation import SegmentationConfig, make_segmenter
from splatblox_ros.sim import make_scenario

STAMP0_NS = 100_000_000_000
ITERATIONS = 100  # a fixed count (not a time budget): the result does not depend on the machine's load


def _drive_frames():
    """``(frames, held_out)``: ``integrate`` argument tuples of the drive, and of the held-out view."""
    robot = load_robot("ghost")
    sc = make_scenario("S4", seed=0, robot=robot)
    world, camera = sc.world, robot.camera_model()
    segmenter = make_segmenter(SegmentationConfig(backend="color"))
    x0, y0, yaw0 = sc.start
    heading = np.array([np.cos(yaw0), np.sin(yaw0)])
    left = np.array([-np.sin(yaw0), np.cos(yaw0)])

    def frame(along: float, lateral: float, dyaw: float, stamp_ns: int):
        x, y = np.array([x0, y0]) + along * heading + lateral * left
        world.place_robot(robot, float(x), float(y), yaw0 + dyaw)
        T_odom_lidar = world.T_odom_lidar
        scan = world.lidar_scan(T_odom_lidar, stamp_ns)  # [32, 1024] OS1_DTYPE, sensor frame
        ok = scan["range"].reshape(-1) > 0  # no return: x = y = z = 0
        pts_lidar = np.stack([scan["x"], scan["y"], scan["z"]], axis=-1).reshape(-1, 3)[ok].astype(np.float64)
        pts_odom = pts_lidar @ T_odom_lidar[:3, :3].T + T_odom_lidar[:3, 3]
        T_odom_cam = world.T_odom_camera
        rgb = world.render(camera, T_odom_cam, stamp_ns).rgb
        cost = segmenter.segment(rgb).cost_image  # [H, W] float32 in [0, 1], NaN unknown
        return pts_odom.astype(np.float32), stamp_ns, cost, camera, T_odom_cam

    frames = [frame(a, 0.0, 0.0, STAMP0_NS + i * 100_000_000) for i, a in enumerate(np.arange(0.0, 3.01, 0.6))]
    held_out = frame(1.5, 0.2, 0.05, STAMP0_NS + 77 * 100_000_000)
    return frames, held_out



@pytest.mark.slow
@pytest.mark.parametrize(("estimator", "bound"), [("votes", 0.8), ("mean", 0.7)])
def test_optimisation_on_a_sim_drive_reduces_held_out_loss_and_matches_segmentation(one_thread, estimator, bound):
    """The held-out loss falls to at most ``bound`` of its spawned value. The votes estimator (the
    default) lets a cost move only where its views disagree, so less of the loss is the
    optimiser's to fit: measured -29.1 % (votes) and -37.8 % (mean) at issue #16."""
    frames, (pts_held, _, cost, camera, T_odom_cam) = _drive_frames()
    # 80 x 60 renders (the default is 160 x 120) keep 100 full-view iterations within ~30 s on one core;
    # at 160 x 120, 60 iterations took ~60 s and lowered the held-out loss by ~33 % (too close to the bound).
    m = GaussianMapper(GSplatConfig(num_threads=1, max_iterations=ITERATIONS, render_width=80, render_height=60,
                                    cost_estimator=estimator))
    for f in frames:
        m.integrate(*f)
    assert len(m.keyframes) >= 4 and len(m) > 1000

    before = m.view_loss(cost, camera, T_odom_cam, pts_held)
    stats = m.optimise(budget_s=3600.0)
    assert stats.iterations == ITERATIONS and stats.stop == "max_iterations", stats
    after = m.view_loss(cost, camera, T_odom_cam, pts_held)
    print(
        f"held-out view: loss {before['loss']:.4f} -> {after['loss']:.4f} "
        f"({100 * (1 - after['loss'] / before['loss']):.1f} % lower), MAE {before['mae']:.4f} -> {after['mae']:.4f}"
    )

    assert before["n_valid"] > 0.5 * m.cfg.render_width * m.cfg.render_height  # the view mostly has a cost
    assert after["loss"] <= bound * before["loss"], (before, after)
    # What the optimiser could trade for it: coverage of the view and of its LiDAR-supported pixels.
    assert before["n_support"] > 500 and after["support_alpha"] >= before["support_alpha"] - 0.01, (before, after)
    assert after["n_covered"] >= 0.99 * before["n_covered"], (before, after)
    assert after["mae"] < 0.1, after
    assert after["mae"] < before["mae"], (before, after)
    # The MAE bound is not met by any flat image: the rendered cost follows the scene's cost pattern.
    target = CostImageResampler(m.cfg.render_width, m.cfg.render_height)(cost, camera)  # what view_loss compares
    valid = np.isfinite(target)
    flat_mae = float(np.abs(target[valid] - np.median(target[valid])).mean())
    print(f"MAE of the best flat image: {flat_mae:.4f}")
    assert after["mae"] < 0.5 * flat_mae, (after, flat_mae)
