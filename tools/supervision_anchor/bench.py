#!/usr/bin/env python3
"""Draw the same 100 masks on the same 1920x1080 image as cellflow's `marks_speed` example,
with supervision's MaskAnnotator (opacity 0.5) and LabelAnnotator (labels at each mask's centre
of mass), the annotators SoM renders its marks with, and print both timings side by side.

Usage (from the repository root; run.sh does all of it):

    cargo run --release -p cellflow-vision --example marks_speed -- --write /tmp/marks.json
    $SV/bin/python tools/supervision_anchor/bench.py /tmp/marks.json

PARAMS.json holds the ellipses (a pixel (x, y) is in mask i when
((x - cx)/rx)^2 + ((y - cy)/ry)^2 <= 1), the image formula is the example's gradient, and the
cellflow medians and load averages measured by that run. Only the annotate calls are timed
(the masks are built once), on a fresh copy of the image each run, like the Rust side.
"""
import json
import os
import statistics
import sys
import time

import numpy as np
import supervision as sv


def masks_of(params):
    w, h = params["width"], params["height"]
    ys, xs = np.mgrid[0:h, 0:w]
    out = np.zeros((len(params["ellipses"]), h, w), dtype=bool)
    for i, (cx, cy, rx, ry) in enumerate(params["ellipses"]):
        out[i] = ((xs - cx) / rx) ** 2 + ((ys - cy) / ry) ** 2 <= 1.0
    return out


def picture(w, h):
    ys, xs = np.mgrid[0:h, 0:w]
    img = np.zeros((h, w, 3), dtype=np.uint8)
    img[..., 0] = (xs * 255 // w).astype(np.uint8)
    img[..., 1] = (ys * 255 // h).astype(np.uint8)
    img[..., 2] = ((xs + ys) % 256).astype(np.uint8)
    return img


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    params = json.load(open(sys.argv[1]))
    masks = masks_of(params)
    # Largest first, so label i is on the i-th largest mask, as cellflow numbers them.
    order = np.argsort(-masks.reshape(len(masks), -1).sum(axis=1), kind="stable")
    masks = masks[order]
    xyxy = np.array([[xs.min(), ys.min(), xs.max(), ys.max()] for ys, xs in (np.nonzero(m) for m in masks)], float)
    detections = sv.Detections(xyxy=xyxy, mask=masks, class_id=np.arange(len(masks)))
    labels = [str(i + 1) for i in range(len(masks))]
    base = picture(params["width"], params["height"])
    mask_annotator = sv.MaskAnnotator(opacity=0.5, color_lookup=sv.ColorLookup.INDEX)
    label_annotator = sv.LabelAnnotator(text_position=sv.Position.CENTER_OF_MASS, color_lookup=sv.ColorLookup.INDEX)
    runs = params["runs"]
    timings = {"mask + label annotators": [], "label annotator only": []}
    for run in range(runs + 3):
        for name in timings:
            image = base.copy()
            start = time.perf_counter()
            if name.startswith("mask"):
                image = mask_annotator.annotate(image, detections)
            image = label_annotator.annotate(image, detections, labels=labels)
            elapsed = (time.perf_counter() - start) * 1e3
            if run >= 3:
                timings[name].append(elapsed)
    load = " ".join(open("/proc/loadavg").read().split()[:3])
    ours = params["cellflow_ms"]
    sv_full = statistics.median(timings["mask + label annotators"])
    sv_labels = statistics.median(timings["label annotator only"])
    print(f"100 masks on {params['width']}x{params['height']}, median of {runs} runs, {os.cpu_count()} cores")
    print(f"load average (1, 5, 15 min): cellflow run before {params['load_before']}, after {params['load_after']}; supervision run after {load}")
    print("| renderer | median ms | supervision / cellflow |")
    print("|---|---:|---:|")
    print(f"| cellflow vision/marks, fill 0.5 + edges + labels | {ours['fill_edges_labels']:.2f} | {sv_full / ours['fill_edges_labels']:.1f}x |")
    print(f"| cellflow vision/marks, edges + labels (eq. 3.18) | {ours['edges_labels']:.2f} | {sv_full / ours['edges_labels']:.1f}x |")
    print(f"| supervision {sv.__version__} MaskAnnotator(0.5) + LabelAnnotator | {sv_full:.2f} | 1.0x |")
    print(f"| supervision {sv.__version__} LabelAnnotator alone | {sv_labels:.2f} | |")


if __name__ == "__main__":
    main()
