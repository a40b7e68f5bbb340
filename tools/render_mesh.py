"""Render a mesh (e.g. the reconstruction that `volexplore explore --save-mesh` writes)
to a PNG by ray casting with Open3D: Lambertian shading from a headlight, coloured by
height.  No display or GPU is needed.

    .venv/bin/python tools/render_mesh.py office.ply docs/office_mesh.png \\
        --eye 36.5,16.5,9 --target 43,22.5,0 [--size 1200x800] [--fov 60] [--vertex-colours]
"""

from __future__ import annotations

import argparse

import numpy as np
import open3d as o3d
from matplotlib import colormaps
from PIL import Image


def render(mesh: o3d.geometry.TriangleMesh, eye: np.ndarray, target: np.ndarray, width: int, height: int,
           fov_deg: float, vertex_colours: bool = False) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
        fov_deg=fov_deg, center=target.tolist(), eye=eye.tolist(), up=[0, 0, 1], width_px=width, height_px=height)
    hits = scene.cast_rays(rays)
    t = hits["t_hit"].numpy()
    normals = hits["primitive_normals"].numpy()
    dirs = rays.numpy()[..., 3:]
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    hit = np.isfinite(t)
    shade = np.abs(np.sum(normals * dirs, axis=-1))  # headlight, two-sided
    z = (rays.numpy()[..., :3] + dirs * np.where(hit, t, 0)[..., None] * np.linalg.norm(
        rays.numpy()[..., 3:], axis=-1, keepdims=True) / 1.0)[..., 2]
    zmin, zmax = np.percentile(z[hit], [2, 98]) if hit.any() else (0.0, 1.0)
    base = colormaps["viridis"](np.clip((z - zmin) / max(zmax - zmin, 1e-6), 0, 1))[..., :3]
    if vertex_colours:  # the mesh's own colours, interpolated over each triangle (barycentric)
        colours = np.asarray(mesh.vertex_colors)
        tri = np.asarray(mesh.triangles)[np.where(hit, hits["primitive_ids"].numpy(), 0).astype(np.int64)]
        uv = hits["primitive_uvs"].numpy()
        bary = np.stack([1.0 - uv[..., 0] - uv[..., 1], uv[..., 0], uv[..., 1]], axis=-1)
        base = np.einsum("...k,...kc->...c", bary, colours[tri])
    img = np.where(hit[..., None], base * (0.25 + 0.75 * shade[..., None]), 1.0)
    return (255 * img[::-1, ::-1]).astype(np.uint8)  # Open3D's pinhole rays run bottom-up, right to left


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mesh")
    parser.add_argument("out")
    parser.add_argument("--eye", default="36.5,16.5,9")
    parser.add_argument("--target", default="43,22.5,0")
    parser.add_argument("--size", default="1200x800")
    parser.add_argument("--fov", type=float, default=60.0)
    parser.add_argument("--vertex-colours", action="store_true", help="the mesh's vertex colours, not height")
    args = parser.parse_args()
    mesh = o3d.io.read_triangle_mesh(args.mesh)
    if len(mesh.triangles) == 0:
        raise SystemExit(f"{args.mesh}: no triangles")
    w, h = (int(v) for v in args.size.lower().split("x"))
    img = render(mesh, np.array([float(v) for v in args.eye.split(",")]),
                 np.array([float(v) for v in args.target.split(",")]), w, h, args.fov,
                 vertex_colours=args.vertex_colours)
    Image.fromarray(img).save(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
