#!/usr/bin/env python3
"""cellflow's chapter-4 reconstruction graph against Open3D 0.19's reconstruction system.

Both run on the same TUM-layout RGB-D sequence; one table comes out with, for each system:
Chamfer accuracy and completeness against the sequence's ground-truth mesh (scene_mesh.ply),
ATE RMSE against groundtruth.txt, time per stage, total wall time and peak memory (RSS of the
process tree). See README.md beside this file for the columns and their definitions.

    python3 tools/open3d_compare/compare.py                      # simulated cell, 300 frames, 640x480
    python3 tools/open3d_compare/compare.py --frames 60          # a 60-frame prefix
    python3 tools/open3d_compare/compare.py --sequence DIR --python /path/to/venv/bin/python

The script runs first under any Python 3 (standard library only): it finds or creates the
Open3D venv (open3d==0.19.0, numpy, scipy pinned) and then re-runs itself inside it.
"""

from __future__ import annotations

import argparse
import ctypes.util
import datetime
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent

# The reference: 0.20.0's legacy ScalableTSDFVolume returns empty meshes on float depth.
PINNED = ["open3d==0.19.0", "numpy==2.4.6", "scipy==1.17.1"]
CHILD_MARK = "CELLFLOW_O3D_COMPARE_IN_VENV"

# Open3D's reconstruction system settings (thesis §4.2.1); its TSDF voxel is
# tsdf_cubic_size / 512.
OPEN3D_CONFIG = {
    "name": "cellflow comparison",
    "max_depth": 3.0,
    "depth_max": 3.0,
    "depth_min": 0.3,
    "voxel_size": 0.05,
    "depth_diff_max": 0.07,
    "preference_loop_closure_odometry": 0.1,
    "preference_loop_closure_registration": 5.0,
    "tsdf_cubic_size": 3.0,
    "icp_method": "color",
    "global_registration": "ransac",
    "python_multi_threading": False,
    "n_frames_per_fragment": 100,
    "n_keyframes_per_n_frame": 5,
}
OPEN3D_STAGES = [
    ("make", "Making fragments", "make fragments"),
    ("register", "Register fragments", "register fragments"),
    ("refine", "Refine registration", "refine registration"),
    ("integrate", "Integrate frames", "integrate scene"),
]


# ----------------------------------------------------------------------------------------------
# Stage 1: any Python. Find or make the venv, then run again inside it.
# ----------------------------------------------------------------------------------------------


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sequence", type=Path, help="TUM-layout sequence (default: simulate graphs/scenes/cell.yaml)")
    p.add_argument("--frames", type=int, default=0, help="use only the first N frames (0 = all)")
    p.add_argument("--work", type=Path, default=Path("/tmp/open3d_compare"), help="scratch folder for runs")
    p.add_argument("--python", type=Path, help="reuse this Open3D 0.19 Python instead of WORK/venv")
    p.add_argument("--graph", type=Path, default=REPO / "graphs/ch4_reconstruction.yaml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="extra override for the cellflow run (repeatable)")
    p.add_argument("--depth-scale", type=float, default=5000.0, help="depth PNG units per metre (TUM: 5000)")
    p.add_argument("--size", default="640x480", help="image size when simulating the default sequence")
    p.add_argument("--only", choices=["open3d", "cellflow", "none"],
                   help="run one side (none: neither); the other's last result in WORK is reused if there is one")
    p.add_argument("--control", action="store_true",
                   help="also run the graph on ground-truth poses (a third column: what the metrics give "
                        "without pose error)")
    p.add_argument("--no-build", action="store_true", help="do not run cargo build (use target/release/cellflow)")
    p.add_argument("--omp-threads", type=int, default=1, help="OMP_NUM_THREADS for Open3D (1 is fastest here)")
    p.add_argument("--gt-spacing", type=float, default=0.005,
                   help="ground-truth mesh sample spacing (m): one sample per spacing² of area")
    p.add_argument("--visible-depth-max", type=float, default=2.9,
                   help="a ground-truth sample counts as seen when some frame sees it nearer than this (m)")
    p.add_argument("--visibility-stride", type=int, default=3,
                   help="test visibility from every N-th ground-truth pose (1.2 degrees apart in the cell)")
    p.add_argument("--completeness-cap", type=float, default=0.05, help="cap on one completeness distance (m)")
    return p.parse_args(argv)


def open3d_import_problem(python: Path) -> str | None:
    """Why `python` cannot import open3d 0.19 with numpy and scipy, or None."""
    probe = "import open3d, numpy, scipy; print(open3d.__version__)"
    if not python.is_file():
        return "no such Python"
    r = subprocess.run([str(python), "-c", probe], capture_output=True, text=True)
    if r.returncode != 0:
        if "libusb" in r.stderr:
            return ("Open3D needs Debian's libusb-1.0-0 (`apt-get install -y libusb-1.0-0`):\n" + r.stderr.strip())
        return r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit {r.returncode}"
    version = r.stdout.strip()
    if version != "0.19.0":
        return f"open3d {version} there, the reference is 0.19.0"
    return None


def make_venv(venv: Path) -> Path:
    python = venv / "bin/python"
    if python.exists() and open3d_import_problem(python) is None:
        return python
    if sys.version_info >= (3, 13) or sys.version_info < (3, 8):
        sys.exit(f"open3d 0.19.0 has wheels for Python 3.8-3.12; this is {sys.version.split()[0]}. "
                 "Run the script with such a python3, or pass --python.")
    print(f"creating {venv} with {' '.join(PINNED)}", flush=True)
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--upgrade", "pip"], check=True)
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", *PINNED], check=True)
    return python


def stage_one(args: argparse.Namespace, argv: list[str]) -> None:
    if ctypes.util.find_library("usb-1.0") is None:
        sys.exit("Open3D 0.19 needs Debian's libusb-1.0-0, which is not installed: apt-get install -y libusb-1.0-0")
    python = args.python if args.python else make_venv(args.work / "venv")
    problem = open3d_import_problem(python)
    if problem:
        sys.exit(f"{python}: {problem}")
    env = dict(os.environ, **{CHILD_MARK: "1"})
    os.execve(str(python), [str(python), str(Path(__file__).resolve()), *argv], env)


# ----------------------------------------------------------------------------------------------
# Running a command: wall time and peak RSS of its whole process tree.
# ----------------------------------------------------------------------------------------------


def tree_rss_bytes(root: int) -> int:
    """Sum of VmRSS over `root` and its descendants, from /proc."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        # The command name may contain spaces; ppid is the 2nd field after the last ')'.
        ppid = int(stat[stat.rindex(b")") + 2:].split()[1])
        children.setdefault(ppid, []).append(int(entry))
    total, stack = 0, [root]
    while stack:
        pid = stack.pop()
        stack.extend(children.get(pid, []))
        try:
            with open(f"/proc/{pid}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) * 1024
                        break
        except OSError:
            pass
    return total


def measured_run(cmd: list[str], log: Path, env: dict | None = None, cwd: Path | None = None) -> dict:
    """Runs `cmd` with stdout+stderr to `log`; wall seconds, peak tree RSS (polled every 50 ms)
    and the kernel's maxrss of the largest process (wait4)."""
    print(f"$ {' '.join(cmd)}\n  (log: {log})", flush=True)
    load_before = os.getloadavg()
    with open(log, "w") as out:
        started = time.monotonic()
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env, cwd=cwd)
        peak = 0
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid == proc.pid:
                break
            peak = max(peak, tree_rss_bytes(proc.pid))
            time.sleep(0.05)
        wall = time.monotonic() - started
    proc.returncode = os.waitstatus_to_exitcode(status)
    return {
        "wall_s": wall,
        "peak_tree_rss_bytes": peak,
        "maxrss_bytes": usage.ru_maxrss * 1024,
        "user_s": usage.ru_utime,
        "sys_s": usage.ru_stime,
        "exit": proc.returncode,
        "load_before": load_before,
        "load_after": os.getloadavg(),
    }


# ----------------------------------------------------------------------------------------------
# The sequence (TUM layout) and its ground truth.
# ----------------------------------------------------------------------------------------------


def read_stamped_list(path: Path) -> list[tuple[float, str]]:
    rows = []
    for line in path.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            stamp, name = line.split()[:2]
            rows.append((float(stamp), name))
    return rows


def nearest(stamps: list[float], t: float) -> int:
    import bisect
    i = bisect.bisect_left(stamps, t)
    candidates = [j for j in (i - 1, i) if 0 <= j < len(stamps)]
    return min(candidates, key=lambda j: abs(stamps[j] - t))


def sequence_frames(seq: Path, max_dt: float = 0.02) -> list[dict]:
    """Frames in replay order: colour stamp, colour and depth paths (as camera/replay pairs them:
    associations.txt when present, else nearest depth stamp within max_dt)."""
    frames = []
    assoc = seq / "associations.txt"
    if assoc.is_file():
        for line in assoc.read_text().splitlines():
            if line.strip() and not line.startswith("#"):
                t_rgb, rgb, _t_depth, depth = line.split()[:4]
                frames.append({"t": float(t_rgb), "rgb": seq / rgb, "depth": seq / depth})
    else:
        rgb, depth = read_stamped_list(seq / "rgb.txt"), read_stamped_list(seq / "depth.txt")
        depth_stamps = [t for t, _ in depth]
        for t, name in rgb:
            j = nearest(depth_stamps, t)
            if abs(depth_stamps[j] - t) <= max_dt:
                frames.append({"t": t, "rgb": seq / name, "depth": seq / depth[j][1]})
    for f in frames:
        for key in ("rgb", "depth"):
            if not f[key].is_file():
                sys.exit(f"{seq}: frame at {f['t']:.6f}: {f[key]} is missing")
    return frames


def quat_to_matrix(qx, qy, qz, qw):
    import numpy as np
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    x, y, z, w = qx / n, qy / n, qz / n, qw / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def read_tum_trajectory(path: Path) -> list[tuple[float, "np.ndarray"]]:
    """`timestamp tx ty tz qx qy qz qw` lines → (stamp, 4x4 world_from_camera)."""
    import numpy as np
    poses = []
    for line in path.read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        v = [float(x) for x in line.split()[:8]]
        T = np.eye(4)
        T[:3, :3] = quat_to_matrix(*v[4:8])
        T[:3, 3] = v[1:4]
        poses.append((v[0], T))
    return poses


def poses_at(frames: list[dict], trajectory: list, max_dt: float = 0.02) -> list:
    """For each frame, the trajectory pose nearest in time (within max_dt) or None."""
    stamps = [t for t, _ in trajectory]
    out = []
    for f in frames:
        if not stamps:
            out.append(None)
            continue
        j = nearest(stamps, f["t"])
        out.append(trajectory[j][1] if abs(stamps[j] - f["t"]) <= max_dt else None)
    return out


def read_open3d_log(path: Path) -> list:
    """Open3D's trajectory.log: `i i i+1` then 4 rows of a 4x4 camera-to-world matrix."""
    import numpy as np
    lines = [l for l in path.read_text().splitlines() if l.strip()]
    return [np.array([[float(x) for x in lines[i + 1 + r].split()] for r in range(4)])
            for i in range(0, len(lines) - 4, 5)]


def simulate_default_sequence(work: Path, size: str, no_build: bool) -> Path:
    seq = work / f"cell{size.split('x')[0]}"
    if (seq / "groundtruth.txt").is_file() and (seq / "scene_mesh.ply").is_file():
        print(f"reusing the simulated sequence {seq}", flush=True)
        return seq
    cmd = ["cargo", "run", "--release", "-p", "cellflow-camera", "--example", "sim_to_tum", "--",
           str(REPO / "graphs/scenes/cell.yaml"), str(seq), "--size", size]
    print("$ " + " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=REPO)
    return seq


# ----------------------------------------------------------------------------------------------
# Open3D's reconstruction system.
# ----------------------------------------------------------------------------------------------


def open3d_has_opencv() -> bool:
    try:
        import cv2  # noqa: F401
        return True
    except ImportError:
        return False


def run_open3d(seq: Path, frames: list[dict], work: Path, args: argparse.Namespace) -> dict:
    """Lays the frames out as Open3D's system reads them (image/ and depth/ with names that sort
    in frame order: TUM stamps of unequal length do not), writes its config and runs it."""
    data = work / "open3d_data"
    if data.exists():
        shutil.rmtree(data)
    for sub in ("image", "depth"):
        (data / sub).mkdir(parents=True)
    for i, f in enumerate(frames):
        os.symlink(f["rgb"].resolve(), data / "image" / f"{i:06d}.png")
        os.symlink(f["depth"].resolve(), data / "depth" / f"{i:06d}.png")
    intrinsic = seq / "intrinsics.json"
    if not intrinsic.is_file():
        sys.exit(f"{seq}: no intrinsics.json (Open3D PinholeCameraIntrinsic JSON); Open3D would silently "
                 "use PrimeSense defaults")
    config = dict(OPEN3D_CONFIG, path_dataset=str(data) + "/", path_intrinsic=str(intrinsic),
                  depth_scale=args.depth_scale)
    config_path = work / "open3d_config.json"
    config_path.write_text(json.dumps(config, indent=2) + "\n")
    env = dict(os.environ, OMP_NUM_THREADS=str(args.omp_threads))
    env.pop(CHILD_MARK, None)
    cmd = [sys.executable, "-m", "open3d.examples.reconstruction_system.run_system", "--config",
           str(config_path), "--make", "--register", "--refine", "--integrate"]
    log = work / "open3d.log"
    result = measured_run(cmd, log, env=env, cwd=work)
    text = log.read_text(errors="replace")
    if result["exit"] != 0:
        sys.exit(f"Open3D's system failed (exit {result['exit']}); see {log}:\n" + "\n".join(text.splitlines()[-15:]))
    stages = {}
    for key, label, _ in OPEN3D_STAGES:
        m = re.search(r"- " + re.escape(label) + r"\s+(\d+):(\d+):(\d+(?:\.\d+)?)", text)
        if m:
            h, mi, s = m.groups()
            stages[key] = int(h) * 3600 + int(mi) * 60 + float(s)
    result.update(
        system="open3d",
        stages=stages,
        mesh=str(data / "scene/integrated.ply"),
        trajectory=str(data / "scene/trajectory.log"),
        voxel=config["tsdf_cubic_size"] / 512.0,
        poses="estimated: RGB-D odometry fragments, RANSAC + ICP fragment registration, pose graphs"
        + ("" if open3d_has_opencv() else " (no cv2: no keyframe loop closures inside fragments)"),
        omp_threads=args.omp_threads,
    )
    return result


# ----------------------------------------------------------------------------------------------
# cellflow's graph.
# ----------------------------------------------------------------------------------------------


def graph_pose_source(graph: Path, overrides: list[str]) -> tuple[str, float | None]:
    """Where recon/tsdf's frames (and so their poses) come from, following inputs upstream, and
    the tsdf voxel, from the graph file and the overrides."""
    import yaml
    doc = yaml.safe_load(graph.read_text())
    nodes = doc.get("nodes", {})
    tsdf = next((n for n, spec in nodes.items() if spec.get("op") == "recon/tsdf"), None)
    if tsdf is None:
        return "unknown (no recon/tsdf node)", None
    voxel = nodes[tsdf].get("params", {}).get("voxel")
    for o in overrides:
        key, _, value = o.partition("=")
        if key == f"{tsdf}.voxel":
            voxel = float(value)
    chain, node = [], tsdf
    while True:
        source = (nodes[node].get("inputs") or {}).get("frame")
        if not source:
            break
        node = source.split(".")[0]
        if node not in nodes or node in (n for n, _ in chain):
            break
        chain.append((node, nodes[node].get("op", "?")))
    ops = [op for _, op in chain]
    if not ops or ops == ["camera/replay"]:
        kind = "ground truth (groundtruth.txt via camera/replay)"
    else:
        kind = "estimated"
        anchored = [n for n, _ in chain if (nodes[n].get("params") or {}).get("init_from_ground_truth")]
        if anchored:
            kind += f" (first pose from ground truth: {anchored[0]}.init_from_ground_truth)"
    return f"{kind}: {' <- '.join(['tsdf'] + [f'{n} ({op})' for n, op in chain])}", voxel


def ground_truth_pose_graph(graph: Path, out: Path) -> Path:
    """The same graph with recon/tsdf fed straight from camera/replay (ground-truth poses) and
    the pose-estimating nodes between them removed: a control for the metrics."""
    import yaml
    doc = yaml.safe_load(graph.read_text())
    nodes = doc["nodes"]
    tsdf = next(n for n, spec in nodes.items() if spec.get("op") == "recon/tsdf")
    camera = next(n for n, spec in nodes.items() if spec.get("op") == "camera/replay")
    chain, node = [], tsdf
    while True:
        source = str((nodes[node].get("inputs") or {}).get("frame", "")).split(".")[0]
        if not source or source == camera or source not in nodes or source in chain:
            break
        chain.append(source)
        node = source
    for source in chain:
        consumers = [n for n, spec in nodes.items() if n not in chain and n != tsdf and any(
            str(v).split(".")[0] == source for v in (spec.get("inputs") or {}).values())]
        if not consumers:
            del nodes[source]
    nodes[tsdf]["inputs"]["frame"] = f"{camera}.rgbd"
    out.write_text(f"# Written by tools/open3d_compare/compare.py from {graph}: ground-truth poses.\n"
                   + yaml.safe_dump(doc, sort_keys=False))
    return out


def source_revision() -> str:
    """HEAD, and whether the built sources differ from it (the work tree is shared while others
    edit it, so the binary may include uncommitted changes)."""
    head = subprocess.run(["git", "log", "-1", "--format=%h %s"], capture_output=True, text=True,
                          cwd=REPO).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--", "operators", "runtime", "schemas", "graphs"],
                           capture_output=True, text=True, cwd=REPO).stdout.strip()
    return head + (" (work tree has uncommitted changes under operators/ runtime/ schemas/ graphs/)"
                   if dirty else "")


def run_cellflow(seq: Path, frames: list[dict], work: Path, args: argparse.Namespace, control: bool = False) -> dict:
    binary = REPO / "target/release/cellflow"
    name = "cellflow_gt" if control else "cellflow"
    graph = ground_truth_pose_graph(args.graph, work / "ch4_ground_truth_poses.yaml") if control else args.graph
    revision = source_revision()  # before the build: what the binary is built from
    if not args.no_build and not control:
        cmd = ["cargo", "build", "--release", "-p", "cellflow-cli"]
        print("$ " + " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True, cwd=REPO)
    if not binary.is_file():
        sys.exit(f"{binary} is missing: build it with cargo build --release -p cellflow-cli")
    out = work / f"{name}_out"
    if out.exists():
        shutil.rmtree(out)
    sets = [f"camera.path={seq.resolve()}", f"save.dir={out}"]
    if args.frames:
        sets.append(f"camera.max_frames={args.frames}")
    sets += args.overrides
    cmd = [str(binary), "run", str(graph)]
    for s in sets:
        cmd += ["--set", s]
    cmd += ["--log-format", "json"]
    log = work / f"{name}.jsonl"
    result = measured_run(cmd, log, cwd=REPO)
    summary = None
    for line in log.read_text(errors="replace").splitlines():
        if line.startswith("{"):
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                continue
            if event.get("event") == "summary":
                summary = event
    if result["exit"] != 0 or summary is None:
        tail = "\n".join(log.read_text(errors="replace").splitlines()[-15:])
        sys.exit(f"cellflow run failed (exit {result['exit']}); see {log}:\n{tail}")
    poses, voxel = graph_pose_source(graph, args.overrides)
    result.update(
        system=name,
        stages={n["id"]: n.get("busy_s", 0.0) for n in summary.get("nodes", [])},
        graph_wall_s=summary.get("wall_s"),
        mesh=str(out / "mesh.ply"),
        trajectory=str(out / "trajectory.txt"),
        voxel=voxel,
        poses=poses,
        commit=revision,
    )
    return result


# ----------------------------------------------------------------------------------------------
# Metrics.
# ----------------------------------------------------------------------------------------------


def horn_alignment(est, gt):
    """Rigid (rotation + translation, no scale) transform minimising Σ|R est + t - gt|²
    (Horn 1987 / Umeyama 1991 without scale), as a 4x4 matrix."""
    import numpy as np
    mu_e, mu_g = est.mean(0), gt.mean(0)
    H = (est - mu_e).T @ (gt - mu_g)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = mu_g - R @ mu_e
    return T


def pose_alignment(estimated_poses, true_poses):
    """Rigid transform T that best maps the estimated camera POSES onto the true ones, rotations
    included: R = the rotation nearest Σ R_true R_estᵀ (chordal mean), t = mean(t_true - R t_est).

    The map is placed with this, not with the Horn fit of positions alone: positions on a camera
    path a metre or two across fix the rotation only as well as their millimetres of error allow
    (e.g. 5 mm over 1 m is 0.3°, i.e. 15 mm at 3 m range), while every estimated pose carries its
    orientation, which odometry gets to hundredths of a degree."""
    import numpy as np
    M = sum(g[:3, :3] @ e[:3, :3].T for e, g in zip(estimated_poses, true_poses))
    U, _, Vt = np.linalg.svd(M)
    R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    t = np.mean([g[:3, 3] - R @ e[:3, 3] for e, g in zip(estimated_poses, true_poses)], axis=0)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def rotation_angle_deg(R) -> float:
    import numpy as np
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def trajectory_metrics(estimated: list, truth: list) -> dict:
    """ATE over frames that have both poses, after three placements of the estimate: the pose
    alignment (rotations and positions, `pose_alignment`; it also places the mesh), the Horn fit
    of positions only, and the first pose. Also the rotation error after the pose alignment and
    the relative pose error between consecutive frames (drift per frame, independent of any
    placement). Returns the transforms too."""
    import numpy as np
    pairs = [(e, g) for e, g in zip(estimated, truth) if e is not None and g is not None]
    if len(pairs) < 3:
        return {"frames": len(pairs)}
    est = np.array([e[:3, 3] for e, _ in pairs])
    gt = np.array([g[:3, 3] for _, g in pairs])

    def ate(T):
        placed = est @ T[:3, :3].T + T[:3, 3]
        return float(np.sqrt(((placed - gt) ** 2).sum(1).mean()))

    alignments = {
        "pose": pose_alignment([e for e, _ in pairs], [g for _, g in pairs]),
        "horn": horn_alignment(est, gt),
        "first": pairs[0][1] @ np.linalg.inv(pairs[0][0]),
    }
    R = alignments["pose"][:3, :3]
    rotation = [rotation_angle_deg(g[:3, :3].T @ R @ e[:3, :3]) for e, g in pairs]
    rpe_t, rpe_r = [], []
    for (e0, g0), (e1, g1) in zip(pairs, pairs[1:]):
        error = np.linalg.inv(np.linalg.inv(g0) @ g1) @ (np.linalg.inv(e0) @ e1)
        rpe_t.append(np.linalg.norm(error[:3, 3]))
        rpe_r.append(rotation_angle_deg(error[:3, :3]))
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    return {
        "frames": len(pairs),
        "ate_pose_m": ate(alignments["pose"]),
        "ate_horn_m": ate(alignments["horn"]),
        "ate_first_m": ate(alignments["first"]),
        "rotation_rmse_deg": rms(rotation),
        "rpe_translation_m": rms(rpe_t),
        "rpe_rotation_deg": rms(rpe_r),
        "alignments": alignments,
    }


def point_triangle_distance(p, a, b, c):
    """Exact distances from points p[i] to triangles (a[i], b[i], c[i]) (Ericson, Real-Time
    Collision Detection §5.1.5, closest point by Voronoi region), vectorised over i."""
    import numpy as np
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    eps = 1e-30
    # Face interior by default, then the edges and vertices override where they hold.
    denom = va + vb + vc
    denom = np.where(np.abs(denom) < eps, eps, denom)
    v, w = vb / denom, vc / denom
    closest = a + ab * v[:, None] + ac * w[:, None]
    # Edge BC
    m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    wbc = (d4 - d3) / np.where(np.abs((d4 - d3) + (d5 - d6)) < eps, eps, (d4 - d3) + (d5 - d6))
    closest = np.where(m[:, None], b + (c - b) * wbc[:, None], closest)
    # Edge AC
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    wac = d2 / np.where(np.abs(d2 - d6) < eps, eps, d2 - d6)
    closest = np.where(m[:, None], a + ac * wac[:, None], closest)
    # Edge AB
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    vab = d1 / np.where(np.abs(d1 - d3) < eps, eps, d1 - d3)
    closest = np.where(m[:, None], a + ab * vab[:, None], closest)
    # Vertices
    closest = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, closest)
    closest = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, closest)
    closest = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, closest)
    return np.linalg.norm(p - closest, axis=1)


class GroundTruthSurface:
    """The ground-truth mesh: area-uniform samples (plus every triangle's centroid, so no
    triangle goes unsampled), which of them the camera saw, and exact point-to-mesh distance."""

    def __init__(self, mesh_path: Path, spacing: float, lookup_spacing: float = 0.02, seed: int = 1):
        import numpy as np
        import open3d as o3d
        from scipy.spatial import cKDTree
        mesh = o3d.io.read_triangle_mesh(str(mesh_path))
        self.vertices = np.asarray(mesh.vertices, dtype=np.float64)
        self.triangles = np.asarray(mesh.triangles, dtype=np.int64)
        if len(self.triangles) == 0:
            sys.exit(f"{mesh_path}: no triangles")
        a, b, c = (self.vertices[self.triangles[:, i]] for i in range(3))
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        self.area = float(area.sum())
        rng = np.random.default_rng(seed)
        n = int(math.ceil(self.area / spacing**2))
        tri = rng.choice(len(area), size=n, p=area / area.sum())
        r1, r2 = rng.random(n), rng.random(n)
        s = np.sqrt(r1)
        u, v = 1 - s, s * (1 - r2)
        self.sample_triangle = tri
        self.samples = (u[:, None] * a[tri] + v[:, None] * b[tri] + (1 - u - v)[:, None] * c[tri])
        # Candidate lookup for exact distances: a coarser sampling (every 2 cm) plus every
        # triangle's centroid, so no triangle is missed; not used for completeness weights.
        m = int(math.ceil(self.area / lookup_spacing**2))
        ltri = rng.choice(len(area), size=m, p=area / area.sum())
        s2, r3 = np.sqrt(rng.random(m)), rng.random(m)
        lu, lv = 1 - s2, s2 * (1 - r3)
        lookup = lu[:, None] * a[ltri] + lv[:, None] * b[ltri] + (1 - lu - lv)[:, None] * c[ltri]
        self._lookup_points = np.vstack([lookup, (a + b + c) / 3])
        self._lookup_triangle = np.concatenate([ltri, np.arange(len(area))])
        self._tree = cKDTree(self._lookup_points)
        self._o3d_mesh = mesh
        self._a, self._b, self._c = a, b, c

    def distance(self, points, k: int = 8, chunk: int = 200_000):
        """Exact distance from each point to the mesh: the nearest of the triangles that own the
        k nearest samples (cKDTree), by point-to-triangle distance."""
        import numpy as np
        out = np.empty(len(points))
        for start in range(0, len(points), chunk):
            p = points[start:start + chunk]
            _, idx = self._tree.query(p, k=k)
            tris = self._lookup_triangle[idx]
            best = np.full(len(p), np.inf)
            for j in range(k):
                t = tris[:, j]
                best = np.minimum(best, point_triangle_distance(p, self._a[t], self._b[t], self._c[t]))
            out[start:start + chunk] = best
        return out

    def seen_mask(self, poses: list, intrinsic: dict, depth_min: float, depth_max: float, stride: int,
                  tolerance: float = 0.02, patch: float = 0.25):
        """Samples that some frame (every `stride`-th) sees: in the image, depth z in
        [depth_min, depth_max), and within `tolerance` of the ground-truth depth rendered at that
        pixel (Open3D RaycastingScene on the same mesh), i.e. not hidden behind anything. Like
        tests/ch4_reconstruction.rs' completeness set (the exact render from every pose,
        z < depth_max), but area-uniform instead of one point per pixel per frame.

        Samples are grouped in patches (one triangle's samples inside one `patch`-metre cube);
        a frame only projects the samples of patches whose bounding sphere meets its frustum."""
        import numpy as np
        import open3d as o3d
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(self._o3d_mesh))
        W, H = int(intrinsic["width"]), int(intrinsic["height"])
        K = np.array(intrinsic["intrinsic_matrix"], dtype=np.float64).reshape(3, 3).T  # column-major
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]

        # Patches: sort samples by (triangle, cube) so each patch is one contiguous slice.
        cube = np.floor(self.samples / patch).astype(np.int64)
        cube -= cube.min(0)
        span = cube.max(0) + 1
        key = ((self.sample_triangle * span[0] + cube[:, 0]) * span[1] + cube[:, 1]) * span[2] + cube[:, 2]
        _, patch_of = np.unique(key, return_inverse=True)
        order = np.argsort(patch_of, kind="stable")
        samples = self.samples[order].astype(np.float32)
        patch_sorted = patch_of[order]
        n_patches = int(patch_sorted.max()) + 1
        starts = np.searchsorted(patch_sorted, np.arange(n_patches))
        ends = np.append(starts[1:], len(samples))
        centre = np.add.reduceat(samples.astype(np.float64), starts) / (ends - starts)[:, None]
        radius = np.zeros(n_patches)
        np.maximum.at(radius, patch_sorted, np.linalg.norm(samples - centre[patch_sorted], axis=1))
        # Frustum side planes through the camera centre (camera coordinates), inward normals.
        xl, xr = (-0.5 - cx) / fx, (W - 0.5 - cx) / fx
        yt, yb = (-0.5 - cy) / fy, (H - 0.5 - cy) / fy
        planes = np.array([[1, 0, -xl], [-1, 0, xr], [0, 1, -yt], [0, -1, yb]], dtype=np.float64)
        planes /= np.linalg.norm(planes, axis=1)[:, None]

        seen_sorted = np.zeros(len(samples), dtype=bool)
        for pose in poses[::stride]:
            if pose is None:
                continue
            R, t = pose[:3, :3], pose[:3, 3]
            c_cam = (centre - t) @ R
            near = (c_cam[:, 2] + radius >= depth_min) & (c_cam[:, 2] - radius < depth_max)
            near &= np.all(c_cam @ planes.T >= -radius[:, None], axis=1)
            patches = np.flatnonzero(near)
            if len(patches) == 0:
                continue
            idx = np.concatenate([np.arange(starts[q], ends[q]) for q in patches])
            idx = idx[~seen_sorted[idx]]
            if len(idx) == 0:
                continue
            # Rays through pixel centres with unit z in the camera: t_hit is the depth z.
            rays = scene.create_rays_pinhole(o3d.core.Tensor(K), o3d.core.Tensor(np.linalg.inv(pose)), W, H)
            rendered = scene.cast_rays(rays)["t_hit"].numpy()
            cam = (samples[idx] - t.astype(np.float32)) @ R.astype(np.float32)  # R^T (p - t)
            z = cam[:, 2]
            ok = (z >= depth_min) & (z < depth_max)
            idx, cam, z = idx[ok], cam[ok], z[ok]
            u = np.rint(fx * cam[:, 0] / z + cx).astype(np.int64)
            v = np.rint(fy * cam[:, 1] / z + cy).astype(np.int64)
            ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
            idx, z, u, v = idx[ok], z[ok], u[ok], v[ok]
            seen_sorted[idx[np.abs(rendered[v, u] - z) < tolerance]] = True
        seen = np.zeros(len(samples), dtype=bool)
        seen[order] = seen_sorted
        return seen


def read_mesh_vertices(path: Path):
    import numpy as np
    import open3d as o3d
    mesh = o3d.io.read_triangle_mesh(str(path))
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if len(v) == 0:
        pcd = o3d.io.read_point_cloud(str(path))
        v = np.asarray(pcd.points, dtype=np.float64)
    return v


def chamfer_parts(vertices, gt: "GroundTruthSurface", seen_samples, cap: float) -> dict:
    import numpy as np
    from scipy.spatial import cKDTree
    accuracy = gt.distance(vertices)
    d, _ = cKDTree(vertices).query(seen_samples, distance_upper_bound=cap)
    completeness = np.minimum(d, cap)
    return {
        "accuracy_m": float(accuracy.mean()),
        "accuracy_median_m": float(np.median(accuracy)),
        "completeness_m": float(completeness.mean()),
        "chamfer_m": float(0.5 * (accuracy.mean() + completeness.mean())),
        "recall_1cm": float((completeness < 0.01).mean()),
    }


def icp_to_ground_truth(vertices, gt: "GroundTruthSurface", seen, start, max_distance: float = 0.03):
    """Point-to-plane ICP of the mesh vertices onto the seen ground-truth samples (normals from
    their triangles), from `start`: the rigid placement that fits the MAP best, whatever the
    trajectory says (the Tanks and Temples protocol: trajectory alignment, then ICP)."""
    import numpy as np
    import open3d as o3d
    a, b, c = gt._a, gt._b, gt._c
    normals = np.cross(b - a, c - a)
    normals /= np.maximum(np.linalg.norm(normals, axis=1), 1e-12)[:, None]
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(gt.samples[seen]))
    target.normals = o3d.utility.Vector3dVector(normals[gt.sample_triangle[seen]])
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(vertices[:: max(1, len(vertices) // 500_000)]))
    reg = o3d.pipelines.registration
    fit = reg.registration_icp(source, target, max_distance, start, reg.TransformationEstimationPointToPlane(),
                               reg.ICPConvergenceCriteria(max_iteration=50))
    return np.asarray(fit.transformation)


def surface_metrics(result: dict, gt: "GroundTruthSurface", seen, cap: float) -> dict:
    """Chamfer parts with the mesh placed by the pose alignment (the headline), and the Chamfer
    with the Horn (positions only) placement and after ICP onto the ground truth."""
    import numpy as np
    vertices = read_mesh_vertices(Path(result["mesh"]))
    if len(vertices) == 0:
        return {"vertices": 0}
    alignments = result.get("ate", {}).get("alignments", {})
    seen_samples = gt.samples[seen]
    place = lambda T: vertices @ T[:3, :3].T + T[:3, 3]  # noqa: E731
    pose = alignments.get("pose", np.eye(4))
    out = {"vertices": int(len(vertices)), **chamfer_parts(place(pose), gt, seen_samples, cap)}
    if "horn" in alignments:
        out["chamfer_horn_m"] = chamfer_parts(place(alignments["horn"]), gt, seen_samples, cap)["chamfer_m"]
    icp = icp_to_ground_truth(vertices, gt, seen, pose)
    moved = np.linalg.inv(pose) @ icp
    out["chamfer_icp_m"] = chamfer_parts(place(icp), gt, seen_samples, cap)["chamfer_m"]
    out["icp_moved_mm"] = float(np.linalg.norm(moved[:3, 3]) * 1e3)
    out["icp_moved_deg"] = rotation_angle_deg(moved[:3, :3])
    return out


# ----------------------------------------------------------------------------------------------
# The table.
# ----------------------------------------------------------------------------------------------


def fmt(value, scale=1.0, digits=2, unit=""):
    if value is None:
        return "-"
    return f"{value * scale:.{digits}f}{unit}"


def table(results: list[dict], meta: dict) -> str:
    rows: list[tuple[str, list[str]]] = []
    rows.append(("poses", [r.get("poses", "-") for r in results]))
    rows.append(("frames (with ATE pose)", [f"{meta['frames']} ({r.get('ate', {}).get('frames', 0)})" for r in results]))
    rows.append(("TSDF voxel (mm)", [fmt(r.get("voxel"), 1e3, 3) for r in results]))
    rows.append(("mesh vertices", [str(r.get("surface", {}).get("vertices", "-")) for r in results]))
    surf = lambda key, scale=1e3, digits=2: [fmt(r.get("surface", {}).get(key), scale, digits) for r in results]  # noqa: E731
    traj = lambda key, scale=1e3, digits=2: [fmt(r.get("ate", {}).get(key), scale, digits) for r in results]  # noqa: E731
    rows.append(("accuracy: mean recon→GT (mm)", surf("accuracy_m")))
    rows.append((f"completeness: mean seen GT→recon, cap {meta['cap'] * 100:.0f} cm (mm)", surf("completeness_m")))
    rows.append(("Chamfer = (acc + comp) / 2 (mm)", surf("chamfer_m")))
    rows.append(("seen GT within 1 cm (%)", surf("recall_1cm", 100, 1)))
    rows.append(("Chamfer, mesh placed by Horn fit of positions only (mm)", surf("chamfer_horn_m")))
    rows.append(("Chamfer, mesh placed by ICP onto GT (mm)", surf("chamfer_icp_m")))
    pair = lambda first, second: [f"{a} / {b}" for a, b in zip(first, second)]  # noqa: E731
    rows.append(("  ICP moved the mesh by (mm / deg)", pair(surf("icp_moved_mm", 1, 1), surf("icp_moved_deg", 1, 2))))
    rows.append(("ATE RMSE, pose alignment (mm)", traj("ate_pose_m")))
    rows.append(("rotation error RMSE, pose alignment (deg)", traj("rotation_rmse_deg", 1, 3)))
    rows.append(("ATE RMSE, Horn fit of positions (mm)", traj("ate_horn_m")))
    rows.append(("ATE RMSE, first pose (mm)", traj("ate_first_m")))
    rows.append(("RPE per frame: translation (mm) / rotation (deg)",
                 pair(traj("rpe_translation_m"), traj("rpe_rotation_deg", 1, 4))))
    for key, _, label in OPEN3D_STAGES:
        rows.append((f"time: {label} (s)", [fmt(r["stages"].get(key), 1, 1) if r["system"] == "open3d" else ""
                                            for r in results]))
    cf_nodes: list[str] = []
    for r in results:
        if r["system"] != "open3d":
            cf_nodes += [n for n in r["stages"] if n not in cf_nodes]
    for node in cf_nodes:
        rows.append((f"time: node {node} busy (s)", [fmt(r["stages"].get(node), 1, 1) if r["system"] != "open3d"
                                                     else "" for r in results]))
    rows.append(("total wall (s)", [fmt(r["wall_s"], 1, 1) for r in results]))
    rows.append(("CPU user + sys (s)", [fmt(r["user_s"] + r["sys_s"], 1, 1) for r in results]))
    rows.append(("peak RSS, process tree (MB)", [fmt(r["peak_tree_rss_bytes"], 1e-6, 0) for r in results]))
    rows.append(("load average before → after", [f"{r['load_before'][0]:.2f} → {r['load_after'][0]:.2f}"
                                                 for r in results]))
    titles = {"cellflow": "cellflow", "cellflow_gt": "cellflow, ground-truth poses (control)"}
    names = [f"Open3D 0.19 (OMP_NUM_THREADS={r.get('omp_threads', '?')})" if r["system"] == "open3d"
             else titles[r["system"]] for r in results]
    width0 = max(len(k) for k, _ in rows)
    widths = [max(len(n), *(len(v[i]) for _, v in rows)) for i, n in enumerate(names)]
    lines = ["| " + "metric".ljust(width0) + " | " + " | ".join(n.ljust(w) for n, w in zip(names, widths)) + " |",
             "|-" + "-" * width0 + "-|-" + "-|-".join("-" * w for w in widths) + "-|"]
    for k, vals in rows:
        lines.append("| " + k.ljust(width0) + " | " + " | ".join(v.ljust(w) for v, w in zip(vals, widths)) + " |")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# Stage 2: inside the venv.
# ----------------------------------------------------------------------------------------------


def strip_for_json(result: dict) -> dict:
    return {k: v for k, v in result.items() if k not in ("surface", "ate")}


def stage_two(args: argparse.Namespace) -> None:
    import numpy as np
    work = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    seq = args.sequence.resolve() if args.sequence else simulate_default_sequence(work, args.size, args.no_build)
    for needed in ("groundtruth.txt", "intrinsics.json", "scene_mesh.ply"):
        if not (seq / needed).is_file():
            sys.exit(f"{seq}: no {needed} (the comparison needs ground-truth poses, Open3D intrinsics and the "
                     "ground-truth mesh)")
    frames = sequence_frames(seq)
    if args.frames:
        frames = frames[: args.frames]
    if not frames:
        sys.exit(f"{seq}: no frames")
    truth = poses_at(frames, read_tum_trajectory(seq / "groundtruth.txt"))
    intrinsic = json.loads((seq / "intrinsics.json").read_text())
    print(f"sequence {seq}: {len(frames)} frames, {intrinsic['width']}x{intrinsic['height']}, "
          f"{sum(p is not None for p in truth)} with ground truth; load average {os.getloadavg()[0]:.2f}", flush=True)

    results = {}
    sides = [("open3d", run_open3d), ("cellflow", run_cellflow)]
    if args.control:
        sides.append(("cellflow_gt", lambda *a: run_cellflow(*a, control=True)))
    for side, runner in sides:
        saved = work / f"result_{side}.json"
        if args.only and args.only != side.split("_")[0]:
            if saved.is_file():
                results[side] = json.loads(saved.read_text())
                if results[side].get("frames") != len(frames) or results[side].get("sequence") != str(seq):
                    print(f"note: {saved} is for another sequence or frame count; left out", flush=True)
                    del results[side]
                else:
                    print(f"reusing {saved} (run at {results[side].get('finished')})", flush=True)
            continue
        r = runner(seq, frames, work, args)
        r.update(frames=len(frames), sequence=str(seq),
                 finished=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
        saved.write_text(json.dumps(strip_for_json(r), indent=2) + "\n")
        results[side] = r

    print(f"sampling the ground-truth mesh every {args.gt_spacing * 1e3:.1f} mm and finding what the camera saw",
          flush=True)
    started = time.monotonic()
    gt = GroundTruthSurface(seq / "scene_mesh.ply", args.gt_spacing)
    # The seen set depends only on the mesh, the poses and these settings: cached in WORK.
    mesh_stat = (seq / "scene_mesh.ply").stat()
    key = hashlib.sha1(json.dumps([str(seq), mesh_stat.st_size, mesh_stat.st_mtime, args.gt_spacing,
                                   args.visible_depth_max, args.visibility_stride,
                                   [None if p is None else p.round(9).tolist() for p in truth]]).encode()).hexdigest()
    cache = work / f"seen_{key[:16]}.npy"
    if cache.is_file():
        seen = np.load(cache)
    else:
        seen = gt.seen_mask(truth, intrinsic, 0.3, args.visible_depth_max, args.visibility_stride)
        np.save(cache, seen)
    print(f"  {len(gt.samples)} samples over {gt.area:.1f} m², {seen.sum()} seen ({time.monotonic() - started:.0f} s)",
          flush=True)

    for side, r in results.items():
        if side == "open3d":
            estimated = read_open3d_log(Path(r["trajectory"]))
            estimated += [None] * (len(frames) - len(estimated))
        else:
            estimated = poses_at(frames, read_tum_trajectory(Path(r["trajectory"])))
        r["ate"] = trajectory_metrics(estimated, truth)
        r["surface"] = surface_metrics(r, gt, seen, args.completeness_cap)

    ordered = [results[s] for s in ("open3d", "cellflow", "cellflow_gt") if s in results]
    meta = {"frames": len(frames), "cap": args.completeness_cap}
    text = table(ordered, meta)
    header = (f"sequence {seq} ({len(frames)} frames, {intrinsic['width']}x{intrinsic['height']}); "
              f"GT mesh {gt.area:.1f} m², {seen.sum()} of {len(gt.samples)} samples seen "
              f"(z < {args.visible_depth_max} m); meshes placed by the rigid fit of their camera poses (rotations and positions) to the ground truth; "
              f"{os.cpu_count()} CPUs")
    print("\n" + header + "\n" + text)
    for r in ordered:
        if r["system"] != "open3d":
            print(f"{r['system']} commit: {r.get('commit')}; graph wall (summary): {fmt(r.get('graph_wall_s'), 1, 1)} s")
    (work / "table.md").write_text(header + "\n\n" + text + "\n")
    metrics = {r["system"]: dict(strip_for_json(r), ate={k: v for k, v in r["ate"].items() if k != "alignments"},
                                 surface=r["surface"]) for r in ordered}
    (work / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float) + "\n")
    print(f"\ntable: {work / 'table.md'}, numbers: {work / 'metrics.json'}")


def main() -> None:
    argv = sys.argv[1:]
    args = parse_args(argv)
    if os.environ.get(CHILD_MARK) == "1":
        stage_two(args)
    else:
        stage_one(args, argv)


if __name__ == "__main__":
    main()
