"""Persistent blob corruption (issue #16): wrong-class patches that last 0.5-2 s and stay on the world.

A camera drives forward over flat ground at 2 m/s (10 frames/s); the true class image is uniform
(class 1) with the top rows ("sky") unknown. A blob that follows the scene is approached: while it
lives its patch grows and slides down the image (ground ahead of a forward-moving camera flows
down), where an image-anchored error would stay put.
"""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.navbench.config import CorruptionConfig
from splatblox_ros.navbench.corruption import PersistentBlobs

CAM = CameraModel.from_fov(160, 120, 90.0)
HEIGHT = 1.0  # [m] camera above the ground
PITCH = np.radians(20.0)  # down
DT_NS = 100_000_000


def _pose(x: float) -> np.ndarray:
    """Camera optical frame -> odom at (x, 0, HEIGHT), looking along +x, pitched down."""
    R_base_optical = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)
    c, s = np.cos(PITCH), np.sin(PITCH)
    R_pitch = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    T = np.eye(4)
    T[:3, :3] = R_pitch @ R_base_optical
    T[:3, 3] = [x, 0.0, HEIGHT]
    return T


def _truth() -> np.ndarray:
    cls = np.ones((CAM.height, CAM.width), dtype=np.uint8)
    cls[:20] = 255  # "sky"
    return cls


def test_blobs_persist_follow_the_ground_and_are_patches_of_a_wrong_class():
    cfg = CorruptionConfig(blob_count=3, blob_radius=0.5)
    blobs = PersistentBlobs(cfg, np.random.default_rng(7))
    truth = _truth()
    first_seen: dict[int, int] = {}
    last_seen: dict[int, int] = {}
    interior, shares, keep = [], [], []
    for f in range(60):
        T = _pose(0.2 * f)
        out = blobs.apply(truth, 5, CAM, T, f * DT_NS, ground_z=0.0)
        changed = out != truth
        assert np.all(out[:20] == 255)  # unknown stays unknown
        assert np.all(out[changed] != 1)  # a wrong class where it shows
        shares.append(changed.mean())
        keep.extend(blobs.blobs)  # keep them alive, so that their id() stays unique
        for i in {id(b) for b in blobs.blobs}:
            first_seen.setdefault(i, f)
            last_seen[i] = f
        inner = changed[1:-1, 1:-1] & changed[:-2, 1:-1] & changed[2:, 1:-1] & changed[1:-1, :-2] & changed[1:-1, 2:]
        interior.append(inner.sum() / max(changed[1:-1, 1:-1].sum(), 1))
    lives = [last_seen[i] - first_seen[i] + 1 for i in first_seen if last_seen[i] < 59 and first_seen[i] > 0]
    assert len(lives) >= 8 and min(lives) >= 5 and max(lives) <= 21, lives  # shown 0.5-2 s at 10 frames/s
    assert np.median(interior) > 0.8  # patches: most changed pixels have all four neighbours changed
    # A few blobs, not the whole view (one the camera drives into grows large before it ends).
    assert 0.02 < np.median(shares) < 0.25 and max(shares) < 0.8 and min(shares) > 0.0, shares


def test_a_blob_follows_the_scene_not_the_image():
    blobs = PersistentBlobs(CorruptionConfig(blob_count=1, blob_radius=0.4), np.random.default_rng(3))
    truth = _truth()
    prev = None
    down, grow, pairs = 0, 0, 0
    for f in range(80):
        changed = blobs.apply(truth, 5, CAM, _pose(0.2 * f), f * DT_NS, ground_z=0.0) != truth
        blob = blobs.blobs[0]
        rows = np.nonzero(changed)[0]
        if prev is not None and prev[0] is blob and rows.size and prev[1].size and not (changed[-1].any() or changed[:, 0].any() or changed[:, -1].any()):
            pairs += 1  # the same blob, fully in view, one frame later
            down += np.mean(rows) > np.mean(prev[1]) + 0.3
            grow += rows.size > prev[1].size
        prev = (blob, rows)
    assert pairs >= 20
    assert down >= 0.9 * pairs and grow >= 0.9 * pairs, (pairs, down, grow)


def test_blobs_off_and_config_checks():
    truth = _truth()
    off = PersistentBlobs(CorruptionConfig(), np.random.default_rng(0))
    assert np.array_equal(off.apply(truth, 5, CAM, _pose(0.0), 0, 0.0), truth)
    assert CorruptionConfig(blob_count=4).active and "blobs 4" in CorruptionConfig(blob_count=4).label()
    for kw, name in (({"blob_count": -1}, "blob_count"), ({"blob_radius": 0.0}, "blob_radius"),
                     ({"blob_min_life_s": 2.0, "blob_max_life_s": 1.0}, "blob_max_life_s")):
        with pytest.raises(ValueError, match=name):
            CorruptionConfig(**kw)
    with pytest.raises(ValueError, match="class_image"):
        PersistentBlobs(CorruptionConfig(blob_count=1), np.random.default_rng(0)).apply(truth[:10], 5, CAM, _pose(0.0), 0, 0.0)
