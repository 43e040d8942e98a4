"""The camera model: bases, projection, frustum, box projection with near-plane clipping, line of sight."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kgtool.sim import camera as cam

CAM = cam.Camera(fov=90.0, width=300, height=300)


def test_focal_length_from_fov():
    assert CAM.focal == pytest.approx(150.0)
    assert cam.Camera(fov=60.0).focal == pytest.approx(150.0 / math.tan(math.radians(30)))


@pytest.mark.parametrize("rotation, forward", [(0, (0, 0, 1)), (90, (1, 0, 0)), (180, (0, 0, -1)), (270, (-1, 0, 0))])
def test_rotation_convention(rotation, forward):
    basis = cam.camera_basis(rotation, 0)
    np.testing.assert_allclose(basis[2], forward, atol=1e-12)
    np.testing.assert_allclose(basis[1], (0, 1, 0), atol=1e-12)


def test_bases_orthonormal_and_batched():
    rots = np.array([0, 45, 135, 270.0])
    hors = np.array([0, 30, -30, 60.0])
    b = cam.camera_bases(rots, hors)
    for i in range(4):
        np.testing.assert_allclose(b[i] @ b[i].T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(b[i], cam.camera_basis(rots[i], hors[i]), atol=1e-12)


def test_project_points_hand_values():
    # straight ahead at 45 degrees: image centre
    uv, depth = cam.project_points(np.array([[1.0, 1.5, 1.0]]), (0, 1.5, 0), 45, 0, CAM)
    np.testing.assert_allclose(uv[0], (150, 150), atol=1e-9)
    assert depth[0] == pytest.approx(math.sqrt(2))
    # facing +x, a point toward +z is on the LEFT: x_cam = -0.5 at depth 1 -> u = 150 - 75
    uv, _ = cam.project_points(np.array([[1.0, 1.5, 0.5]]), (0, 1.5, 0), 90, 0, CAM)
    np.testing.assert_allclose(uv[0], (75, 150), atol=1e-9)
    # looking down 30 degrees: a point level with the camera appears above the centre
    uv, depth = cam.project_points(np.array([[0.0, 1.5, 1.0]]), (0, 1.5, 0), 0, 30, CAM)
    assert depth[0] == pytest.approx(math.cos(math.radians(30)))
    assert uv[0, 1] == pytest.approx(150 - 150 * 0.5 / math.cos(math.radians(30)))
    # behind the camera: NaN
    uv, _ = cam.project_points(np.array([[0.0, 1.5, -1.0]]), (0, 1.5, 0), 0, 0, CAM)
    assert np.isnan(uv).all()


def test_in_frustum():
    pts = np.array([[0, 0, 1.0], [0.99, 0, 1.0], [1.01, 0, 1.0], [0, -0.99, 1.0], [0, 0, -1.0], [0, 0, 0.01]])
    assert cam.in_frustum(pts, CAM).tolist() == [True, True, False, True, False, False]


def test_project_box_exact():
    box = cam.project_box((0, 1.5, 1.5), (0.2, 0.2, 0.2), (0, 1.5, 0), 0, 0, CAM)
    e = 150 * 0.1 / 1.4
    assert box == pytest.approx((150 - e, 150 - e, 150 + e, 150 + e))


def test_project_box_clipped_by_near_plane_and_image():
    # box from z=-1 to z=1 (straddling the camera plane), x from 0.5 to 1.0, y +/-0.1
    corners = cam.box_corners((0.75, 0.0, 0.0), (0.5, 0.2, 2.0))
    boxes, ok = cam.project_box_corners(corners[None], CAM)
    assert ok[0]
    np.testing.assert_allclose(boxes[0], (225, 0, 300, 300), atol=1e-9)
    # entirely behind the camera
    boxes, ok = cam.project_box_corners(cam.box_corners((0, 0, -2.0), (0.2, 0.2, 0.2))[None], CAM)
    assert not ok[0] and boxes[0].tolist() == [0, 0, 0, 0]
    assert cam.project_box((0, 0, -2.0), (0.2, 0.2, 0.2), (0, 0, 0), 0, 0, CAM) is None


def test_sample_points():
    small = cam.sample_points((0, 0, 0), (0.1, 0.1, 0.1))
    assert small.shape == (9, 3)
    np.testing.assert_allclose(small[0], 0)
    np.testing.assert_allclose(np.abs(small[1:]), 0.045)
    big = cam.sample_points((0, 0, 0), (3.0, 1.0, 0.5))
    assert len(big) > 50
    assert np.all(np.abs(big) <= np.array([1.35, 0.45, 0.225]) + 1e-12)


def test_segments_blocked():
    origin = np.zeros(3)
    pts = np.array([[0, 0, 2.0], [0, 0, 0.5], [1.0, 0, 2.0], [0, 0, 1.0]])
    lo, hi = np.array([[-0.1, -0.1, 0.9]]), np.array([[0.1, 0.1, 1.1]])
    # passes through / stops short / misses / ends inside the box (not blocked: the caller decides)
    assert cam.segments_blocked(origin, pts, lo, hi)[:, 0].tolist() == [True, False, False, False]
    # a box containing the camera does not block
    assert not cam.segments_blocked(origin, pts[:1], np.array([[-1, -1, -1.0]]), np.array([[1, 1, 1.0]]))[0, 0]
    # axis-parallel segment outside the slab
    assert not cam.segments_blocked(origin, np.array([[0, 0.5, 2.0]]) * [0, 0, 1], lo + [0, 1, 0], hi + [0, 1, 0])[0, 0]


def test_horizontal_distance():
    d = cam.horizontal_distance_to_boxes(np.array([[0.0, 0.0], [2.0, 2.0], [0.0, 1.0]]),
                                         np.array([[0.5, 5, -0.5]]), np.array([[1.0, 9, 0.5]]))
    np.testing.assert_allclose(d[:, 0], [0.5, math.hypot(1.0, 1.5), math.hypot(0.5, 0.5)])
