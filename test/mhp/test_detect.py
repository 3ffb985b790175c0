"""Rendering and MediaPipe detection (needs the MHP extra)."""

from __future__ import annotations

import numpy as np
from mhp_helpers import needs_extra

from rumpl_ros.geometry import look_at_rotation
from rumpl_ros.mhp import appearance, raster
from rumpl_ros.synth.noise import person_height_m

pytestmark = needs_extra


def test_rendered_body_is_detected(body, detector, motion_frames: np.ndarray) -> None:
    posed = body.pose(np.full(6, 0.5), motion_frames[:1])
    verts, coco = posed.vertices_m[0], posed.coco_m[0]
    # Camera 3 m in front of the body at 1.4 m height, 400 px crop of a 60 degree camera.
    pelvis = 0.5 * (coco[11] + coco[12])
    lateral = (coco[5] - coco[6]) + (coco[11] - coco[12])
    forward = np.array([lateral[1], -lateral[0], 0.0])
    forward /= np.linalg.norm(forward)
    eye = pelvis + 3.0 * forward
    eye[2] = 1.4
    R = look_at_rotation(eye, pelvis + np.array([0, 0, 0.1]))
    t = -R @ eye
    size = 400
    K = np.array([[520.0, 0, size / 2 - 0.5], [0, 520.0, size / 2 - 0.5], [0, 0, 1]])
    vc = verts @ R.T + t
    px, depth = raster.project_vertices(vc, K)
    frags = raster.rasterize(px, depth, body.faces, size, size)
    assert 0.05 < frags.mask.mean() < 0.6
    app = appearance.sample_appearance(np.random.default_rng(0))
    bg = appearance.background(app, np.random.default_rng(0), size, size)
    img = raster.shade_lambert(
        frags, body.faces, raster.vertex_normals(verts, body.faces) @ R.T,
        appearance.vertex_albedo(app, body.dominant_bone, body.bone_labels), app.light_dir_cam, bg, app.ambient,
    )
    det = detector.detect(img, (0.0, 0.0), 1.0)
    assert det is not None
    truth, _ = raster.project_vertices(coco @ R.T + t, K)
    h = 520.0 * person_height_m(coco[None])[0] / (coco.mean(axis=0) @ R.T + t)[2]
    err = np.linalg.norm(det.pixels - truth, axis=1) / h
    assert np.median(err) < 0.04
    assert np.all(det.confidence[5:] >= 0) and np.median(det.confidence) > 0.5


def test_back_face_culling_keeps_the_image(body, motion_frames: np.ndarray) -> None:
    from rumpl_ros.mhp.generate import BODY_FRONT_FACE_SIGN

    posed = body.pose(np.full(6, 0.5), motion_frames[3:6])
    for verts in posed.vertices_m:
        for azimuth in (0.0, 2.0, 4.0):
            c = verts.mean(axis=0)
            eye = c + np.array([3.0 * np.cos(azimuth), 3.0 * np.sin(azimuth), 0.6])
            R = look_at_rotation(eye, c)
            K = np.array([[300.0, 0, 128], [0, 300.0, 128], [0, 0, 1]])
            px, depth = raster.project_vertices(verts @ R.T - R @ eye, K)
            full = raster.rasterize(px, depth, body.faces, 256, 256)
            culled = raster.rasterize(px, depth, body.faces, 256, 256, cull=BODY_FRONT_FACE_SIGN)
            assert np.mean(full.mask != culled.mask) < 1e-3  # silhouette edges only
            both = full.mask & culled.mask
            assert np.mean(np.abs(full.depth[both] - culled.depth[both]) > 1e-3) < 2e-3
