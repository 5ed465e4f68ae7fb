#!/usr/bin/env python3
"""Write the Open3D UniformTSDFVolume fixture of operators/recon/tests/open3d_uniform.rs.

    $O3D/bin/python tools/open3d_tsdf/make_uniform_fixture.py [OUT_DIR]

(default OUT_DIR: operators/recon/tests/fixtures/open3d_uniform). It renders three small
synthetic frames (64 x 48, float depth in metres of a plane with a box on it, a few holes and
far pixels, a colour pattern) from three poses, integrates them with Open3D 0.19's legacy
`UniformTSDFVolume` (RGB8 colour, given origin), and saves the frames and Open3D's voxel grid:

- fixture.json: intrinsics, volume parameters, and per frame the depth/colour file names and the
  world_from_camera pose (row-major 4x4; Open3D is given its inverse as the extrinsic);
- depth_K.f32 (little-endian f32 metres, row-major), colour_K.rgb (packed R G B bytes);
- tsdf.f32, weight.f32 (one f32 per voxel), colour.f32 (three f32 per voxel, 0..255), all in
  Open3D's voxel order: index = x * res^2 + y * res + z, voxel centre = origin + (i + 0.5) * voxel.

The per-voxel values come from `extract_volume_tsdf()` (an (N, 2) array of tsdf, weight) and
`extract_volume_color()` (N, 3), the 0.19 APIs that return raw voxel values.
"""
import json
import os
import sys

import numpy as np
import open3d as o3d

WIDTH, HEIGHT = 64, 48
FX, FY, CX, CY = 58.0, 56.0, 31.3, 23.6
LENGTH, RESOLUTION, SDF_TRUNC, DEPTH_TRUNC = 0.3, 24, 0.04, 1.5
ORIGIN = np.array([-0.15, -0.14, 0.82])
# The scene (world frame, metres): the plane z = 1.0 seen from below (cameras look along +z),
# and a box between z = 0.93 and 1.0 standing on it.
PLANE_Z = 1.0
BOX_MIN, BOX_MAX = np.array([-0.06, -0.04, 0.93]), np.array([0.05, 0.07, 1.0])


def look_at(eye, target, up=(0.0, -1.0, 0.0)):
    """world_from_camera for a camera at `eye` looking at `target` (camera x right, y down, z forward)."""
    eye, target, up = (np.asarray(a, dtype=float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, eye
    return m


def render(world_from_camera, rng):
    """Float depth (metres along the optical axis, 0 = no data) and an RGB pattern."""
    u, v = np.meshgrid(np.arange(WIDTH, dtype=float), np.arange(HEIGHT, dtype=float))
    rays_camera = np.stack([(u - CX) / FX, (v - CY) / FY, np.ones_like(u)], axis=-1)
    r, t = world_from_camera[:3, :3], world_from_camera[:3, 3]
    rays = rays_camera @ r.T  # world direction per pixel, scaled so camera z = 1
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (PLANE_Z - t[2]) / rays[..., 2]
        # Slab test against the box; the camera is outside it.
        t0 = (BOX_MIN - t) / rays
        t1 = (BOX_MAX - t) / rays
    near = np.max(np.minimum(t0, t1), axis=-1)
    far = np.min(np.maximum(t0, t1), axis=-1)
    hit = (near <= far) & (near > 0)
    depth = np.where(hit & (near < depth), near, depth)
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0)
    depth = depth + rng.normal(0.0, 0.002, depth.shape)  # a little sensor noise
    depth[rng.random(depth.shape) < 0.03] = 0.0  # holes
    depth[:2, :5] = 2.0  # beyond depth_trunc: dropped by both
    colour = np.stack(
        [(u * 4) % 256, (v * 5) % 256, ((u + v) * 3 + 40 * hit) % 256], axis=-1
    ).astype(np.uint8)
    return depth.astype(np.float32), colour


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    default = os.path.join(here, "..", "..", "operators", "recon", "tests", "fixtures", "open3d_uniform")
    out = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else default)
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(4)
    poses = [
        look_at([0.02, 0.01, 0.35], [0.0, 0.0, 1.0]),
        look_at([-0.25, 0.05, 0.4], [0.01, 0.02, 0.97]),
        look_at([0.15, -0.2, 0.45], [-0.02, 0.0, 0.98]),
    ]
    intrinsic = o3d.camera.PinholeCameraIntrinsic(WIDTH, HEIGHT, FX, FY, CX, CY)
    volume = o3d.pipelines.integration.UniformTSDFVolume(
        LENGTH, RESOLUTION, SDF_TRUNC, o3d.pipelines.integration.TSDFVolumeColorType.RGB8, ORIGIN
    )
    frames = []
    for i, pose in enumerate(poses):
        depth, colour = render(pose, rng)
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(colour),
            o3d.geometry.Image(depth),
            depth_scale=1.0,
            depth_trunc=DEPTH_TRUNC,
            convert_rgb_to_intensity=False,
        )
        volume.integrate(rgbd, intrinsic, np.linalg.inv(pose))
        depth.astype("<f4").tofile(os.path.join(out, f"depth_{i}.f32"))
        colour.tofile(os.path.join(out, f"colour_{i}.rgb"))
        frames.append(
            {"depth": f"depth_{i}.f32", "colour": f"colour_{i}.rgb", "world_from_camera": pose.flatten().tolist()}
        )
    tsdf_weight = np.asarray(volume.extract_volume_tsdf())
    colours = np.asarray(volume.extract_volume_color())
    assert tsdf_weight.shape == (RESOLUTION**3, 2), tsdf_weight.shape
    tsdf_weight[:, 0].astype("<f4").tofile(os.path.join(out, "tsdf.f32"))
    tsdf_weight[:, 1].astype("<f4").tofile(os.path.join(out, "weight.f32"))
    colours.astype("<f4").tofile(os.path.join(out, "colour.f32"))
    meta = {
        "generator": "tools/open3d_tsdf/make_uniform_fixture.py",
        "open3d_version": o3d.__version__,
        "width": WIDTH,
        "height": HEIGHT,
        "fx": FX,
        "fy": FY,
        "cx": CX,
        "cy": CY,
        "length": LENGTH,
        "resolution": RESOLUTION,
        "voxel_length": volume.voxel_length,
        "sdf_trunc": SDF_TRUNC,
        "depth_trunc": DEPTH_TRUNC,
        "origin": ORIGIN.tolist(),
        "voxel_order": "x * resolution^2 + y * resolution + z",
        "frames": frames,
    }
    with open(os.path.join(out, "fixture.json"), "w") as f:
        json.dump(meta, f, indent=1)
    observed = int((tsdf_weight[:, 1] > 0).sum())
    band = int(((tsdf_weight[:, 1] > 0) & (tsdf_weight[:, 0] < 1.0)).sum())
    print(f"wrote {out}: {observed} observed voxels, {band} inside the truncation band")


if __name__ == "__main__":
    main()
