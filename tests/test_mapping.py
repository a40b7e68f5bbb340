"""Reconstruction accuracy of the Gaussian TSDF on the bundled office (Sec. III),
against Open3D's own TSDF integration of the same frames."""

import numpy as np

import volexplore as vx
from volexplore.mapping import map_views, scripted_views


def test_office_reconstruction_accuracy_and_completeness():
    scene = vx.Scene.load("office")
    camera = vx.PinholeCamera.from_fov(640, 480, 58.0, 45.0)
    poses = scripted_views(scene, 20)
    tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.3)
    result = map_views(scene, camera, poses, tsdf, np.random.default_rng(0))
    ours, native = result.quality, result.native_quality[0.5]  # Open3D at its best: observed once
    assert ours.num_observed > 1000
    assert ours.accuracy_m <= 0.5 * tsdf.voxel_size  # mean distance within half a voxel
    assert ours.completeness >= 0.90  # of the observed surface, within two voxels
    # With the correct noise model the Gaussian TSDF is at least as accurate as Open3D's.
    assert ours.accuracy_m <= native.accuracy_m
    assert ours.completeness >= native.completeness
