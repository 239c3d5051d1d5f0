"""The colour backend on simulator frames: rigid vs traversable against the ground-truth class image.

The rules in ColorConfig's defaults were tuned on other seeds; these frames come from seeds and
poses not used for tuning. "Rigid" is the simulator's kind (trunks, dense bushes, canopies, rocks,
fences, walls); traversable is pliable vegetation plus ground. Sky is left out. Pixels the backend
leaves unknown (its unsure ones, issue #19) are scored apart: the share it classifies must stay high.
"""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.segmentation import UNKNOWN_CLASS, SegmentationConfig, make_segmenter
from splatblox_ros.sim.classes import CLASS_TABLE, SKY_ID
from splatblox_ros.sim.scenarios import make_scenario

pytestmark = pytest.mark.slow

CASES = [("S1", 7, 0.0), ("S2", 7, 0.0), ("S4", 8, 0.0), ("L2", 9, 0.1)]


def _frame(name: str, seed: int, frac: float):
    robot = load_robot("ghost")
    sc = make_scenario(name, seed, robot)
    (sx, sy, yaw), (gx, gy) = sc.start, sc.goal[:2]
    sc.world.place_robot(robot, sx + frac * (gx - sx), sy + frac * (gy - sy), yaw)
    return sc.world.render(robot.camera_model(), sc.world.T_odom_camera, stamp_ns=seed)


@pytest.fixture(scope="module")
def segmenter():
    return make_segmenter(SegmentationConfig(backend="color"))


@pytest.mark.parametrize(("name", "seed", "frac"), CASES)
def test_rigid_vs_traversable_accuracy_on_sim_frames(segmenter, name, seed, frac):
    frame = _frame(name, seed, frac)
    out = segmenter.segment(frame.rgb)
    assert out.class_image.shape == frame.class_id.shape
    seen = frame.class_id != SKY_ID
    gt_rigid = CLASS_TABLE.is_rigid[frame.class_id]
    # the frame must hold enough of both for the score to mean something
    assert gt_rigid[seen].mean() > 0.03 and (~gt_rigid[seen]).mean() > 0.2, (name, gt_rigid[seen].mean())
    obstacle = segmenter.table.names.index("obstacle")
    pred_rigid = out.class_image == obstacle
    known = (out.class_image != UNKNOWN_CLASS) & seen
    # Unknown is an answer (the fusion falls back to the LiDAR there), so: what it classifies is right,
    # it classifies most of the frame, and it rarely calls a rigid pixel traversable (the costly error).
    coverage = known.sum() / seen.sum()
    accuracy = ((pred_rigid == gt_rigid) & known).sum() / known.sum()
    rigid_freed = (gt_rigid & known & ~pred_rigid).sum() / (gt_rigid & known).sum()
    assert coverage >= 0.75, f"{name} seed {seed}: classified share {coverage:.3f}"
    assert accuracy >= 0.95, f"{name} seed {seed}: rigid-vs-traversable accuracy on classified pixels {accuracy:.3f}"
    assert rigid_freed <= 0.2, f"{name} seed {seed}: classified rigid pixels called traversable {rigid_freed:.3f}"
    min_conf = SegmentationConfig().color.min_confidence
    assert out.score[known].min() >= min_conf and (out.score[~known & seen] == 0).all()
    # sky reads as unknown (NaN cost), not as ground
    sky = ~seen
    if sky.any():
        assert np.isnan(out.cost_image[sky]).mean() > 0.95


def test_the_score_can_fail(segmenter):
    """The metric is not trivially satisfied: calling everything traversable scores far lower."""
    frame = _frame("S2", 7, 0.0)
    seen = frame.class_id != SKY_ID
    gt_rigid = CLASS_TABLE.is_rigid[frame.class_id]
    out = segmenter.segment(frame.rgb)
    obstacle = segmenter.table.names.index("obstacle")
    ours = ((out.class_image == obstacle) == gt_rigid)[seen].mean()
    all_traversable = (~gt_rigid)[seen].mean()
    assert ours - all_traversable > 0.1, (ours, all_traversable)
