#!/usr/bin/env python3
"""Time Open3D 0.19's legacy ScalableTSDFVolume and cellflow's TSDF on the same TUM-layout frames.

Usage (from the repository root):

    cargo build --release -p cellflow-recon --example tsdf_bench
    target/release/examples/tsdf_bench --write-tum /tmp/room30          # or any TUM sequence
    $O3D/bin/python tools/open3d_tsdf/bench_scalable.py /tmp/room30 [--threads 1,2]

Each measurement runs in its own process so that peak RSS (VmHWM) belongs to that run only.
Open3D runs with OMP_NUM_THREADS=1 (faster than 2 on these 2-core machines); it reads the
uint16 depth PNGs with depth_scale 5000 and depth_trunc 3.0, RGB8 colour, sdf_trunc 0.04 and
ground-truth poses, exactly the frames and poses cellflow integrates (cellflow additionally drops
depth below 0.3 m, which these sequences do not have). Prints one Markdown table with CPU time
(user + system of the process, steadier than wall time on a loaded machine; for 2 threads it is
the sum over both) and wall time per frame.
"""
import argparse
import json
import os
import subprocess
import sys

VOXELS = [0.01, 3.0 / 512.0]


def read_list(path):
    entries = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if line and not line.startswith("#"):
                parts = line.split()
                entries.append((float(parts[0]), parts[1:]))
    return entries


def quaternion_matrix(tx, ty, tz, qx, qy, qz, qw):
    import numpy as np

    n = (qx * qx + qy * qy + qz * qz + qw * qw) ** 0.5
    qx, qy, qz, qw = qx / n, qy / n, qz / n, qw / n
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
        [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
        [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
    ]
    m[:3, 3] = [tx, ty, tz]
    return m


def frames_of(root):
    """(rgb path, depth path, world_from_camera 4x4) per frame, paired as cellflow pairs them:
    associations.txt when present, else nearest stamps; pose = nearest ground-truth sample."""
    if os.path.exists(os.path.join(root, "associations.txt")):
        pairs = [(t, p[0], p[2]) for t, p in read_list(os.path.join(root, "associations.txt"))]
    else:
        depth = read_list(os.path.join(root, "depth.txt"))
        pairs = []
        for t, p in read_list(os.path.join(root, "rgb.txt")):
            td, pd = min(depth, key=lambda e: abs(e[0] - t))
            if abs(td - t) < 0.02:
                pairs.append((t, p[0], pd[0]))
    gt = [(t, [float(x) for x in p]) for t, p in read_list(os.path.join(root, "groundtruth.txt"))]
    out = []
    for t, rgb, depth in pairs:
        tg, pose = min(gt, key=lambda e: abs(e[0] - t))
        if abs(tg - t) < 0.02:
            out.append((os.path.join(root, rgb), os.path.join(root, depth), quaternion_matrix(*pose)))
    return out


def peak_rss_kb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM"):
                return int(line.split()[1])
    return 0


def run_open3d(root, voxel):
    """Child-process body: integrate every frame, print one JSON line."""
    import time

    import numpy as np
    import open3d as o3d

    with open(os.path.join(root, "intrinsics.json")) as f:
        k = json.load(f)
    m = k["intrinsic_matrix"]
    intrinsic = o3d.camera.PinholeCameraIntrinsic(k["width"], k["height"], m[0], m[4], m[6], m[7])
    frames = frames_of(root)
    images = []
    for rgb, depth, pose in frames:
        images.append((o3d.io.read_image(rgb), o3d.io.read_image(depth), np.linalg.inv(pose)))
    rss_before = peak_rss_kb()
    volume = o3d.pipelines.integration.ScalableTSDFVolume(
        voxel_length=voxel, sdf_trunc=0.04, color_type=o3d.pipelines.integration.TSDFVolumeColorType.RGB8
    )
    times = []
    cpu_before = time.process_time()
    for colour, depth, extrinsic in images:
        t = time.perf_counter()
        # The RGBD conversion is part of Open3D's integration path (uint16 -> float metres).
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            colour, depth, depth_scale=5000.0, depth_trunc=3.0, convert_rgb_to_intensity=False
        )
        volume.integrate(rgbd, intrinsic, extrinsic)
        times.append((time.perf_counter() - t) * 1000.0)
    cpu_ms = (time.process_time() - cpu_before) * 1000.0 / len(times)
    cloud = volume.extract_voxel_point_cloud()
    times_sorted = sorted(times)
    print(
        json.dumps(
            {
                "tool": "open3d",
                "voxel": voxel,
                "threads": int(os.environ.get("OMP_NUM_THREADS", "0")),
                "frames": len(times),
                "ms_per_frame": sum(times) / len(times),
                "cpu_ms_per_frame": cpu_ms,
                "ms_median": times_sorted[len(times) // 2],
                "ms_max": times_sorted[-1],
                "near_surface_voxels": len(cloud.points),
                "peak_rss_kb": peak_rss_kb(),
                "rss_before_kb": rss_before,
            }
        )
    )


def run_child(cmd, env=None):
    result = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if result.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{result.stderr}")
    return [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]


def load_average():
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequence")
    parser.add_argument("--threads", default="1,2", help="cellflow thread counts, comma-separated")
    parser.add_argument("--bench", default="target/release/examples/tsdf_bench", help="the tsdf_bench binary")
    parser.add_argument("--labels", action="store_true", help="cellflow also integrates labels/ (Open3D cannot)")
    parser.add_argument("--child-open3d", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child_open3d is not None:
        run_open3d(args.sequence, args.child_open3d)
        return

    env = dict(os.environ, OMP_NUM_THREADS="1")
    rows = []
    for voxel in VOXELS:
        loads = [load_average()]
        o3d = run_child([sys.executable, __file__, args.sequence, "--child-open3d", repr(voxel)], env)[0]
        o3d["load"] = loads[-1]
        rows.append(o3d)
        for threads in [int(t) for t in args.threads.split(",")]:
            cmd = [args.bench, "--tum", args.sequence, "--voxel", repr(voxel), "--threads", str(threads), "--json"]
            if not args.labels:
                cmd.append("--no-labels")
            ours = run_child(cmd)[0]
            ours["load"] = load_average()
            rows.append(ours)

    print(f"sequence {args.sequence}, {rows[0]['frames']} frames, truncation 0.04 m, depth_trunc 3 m")
    print("| voxel (m) | tool | threads | CPU ms/frame | wall ms/frame mean | median | max | voxels with weight > 0, abs(tsdf) < 0.98 | allocated voxels | "
          "B/alloc. voxel | peak RSS MB | RSS growth MB | speed-up vs Open3D (CPU / wall) | load avg (1/5/15) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    base = {}
    for r in rows:
        if r["tool"] == "open3d":
            base[r["voxel"]] = r
        b = base[r["voxel"]]
        growth = (r["peak_rss_kb"] - r["rss_before_kb"]) / 1024.0
        print(
            f"| {r['voxel']:.5f} | {r['tool']} | {r['threads']} | {r['cpu_ms_per_frame']:.1f} | {r['ms_per_frame']:.1f} | {r['ms_median']:.1f} | "
            f"{r['ms_max']:.1f} | {r['near_surface_voxels']} | {r.get('voxels', '—')} | "
            f"{r.get('bytes_per_voxel', float('nan')):.2f} | {r['peak_rss_kb'] / 1024.0:.0f} | {growth:.0f} | "
            f"{b['cpu_ms_per_frame'] / r['cpu_ms_per_frame']:.2f}× / {b['ms_per_frame'] / r['ms_per_frame']:.2f}× | "
            f"{r['load']} |"
        )


if __name__ == "__main__":
    main()
