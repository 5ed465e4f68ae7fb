"""Random manufacturing cells for camera/sim: the training and held-out scene files.

Each layout is a room with a random number of workstations, shelves, cabinets, tables, chairs
and AGVs of random sizes and shapes, plus clutter objects (crates, bins, barrels, pallets,
cones) whose class is not in the label list. Each shot is a one-frame scene file: the camera
stands at a free spot at a random height and looks at an object (or the floor), so height and
pitch vary, with a random focal length, light, exposure, white balance, blur and colour noise.

Held-out scenes use layouts drawn from another seed and textures the training never sees
(`grid`, `plain`), so the held-out score measures layouts and textures, not memory.
"""

import json
import math
import random

CLASSES = ["floor", "wall", "workstation", "shelf", "cabinet", "table", "chair", "agv", "clutter"]
TRAIN_TEXTURES = ["noise", "checker", "stripes"]
HELD_OUT_TEXTURES = ["grid", "plain"]


def colour(rng, base=None, spread=60):
    """A class-typical colour varied widely, or (one time in three) any colour."""
    if base is None or rng.random() < 0.35:
        return [rng.randint(20, 235) for _ in range(3)]
    return [max(10, min(245, c + rng.randint(-spread, spread))) for c in base]


def box(x0, y0, z0, x1, y1, z1):
    return {"box": {"min": [round(x0, 3), round(y0, 3), round(z0, 3)], "max": [round(x1, 3), round(y1, 3), round(z1, 3)]}}


def cylinder(cx, cy, r, z0, z1):
    return {"cylinder": {"centre": [round(cx, 3), round(cy, 3)], "radius": round(r, 3), "z": [round(z0, 3), round(z1, 3)]}}


def rotate_parts(parts, cx, cy, quarter_turns):
    """Turns an object's parts by multiples of 90 degrees about (cx, cy) (boxes stay axis-aligned)."""
    out = []
    for p in parts:
        if "box" in p:
            (x0, y0, z0), (x1, y1, z1) = p["box"]["min"], p["box"]["max"]
            corners = [(x0, y0), (x1, y1)]
        else:
            c = p["cylinder"]
            corners = [tuple(c["centre"])]
        turned = []
        for x, y in corners:
            dx, dy = x - cx, y - cy
            for _ in range(quarter_turns % 4):
                dx, dy = -dy, dx
            turned.append((cx + dx, cy + dy))
        if "box" in p:
            (ax, ay), (bx, by) = turned
            out.append(box(min(ax, bx), min(ay, by), z0, max(ax, bx), max(ay, by), z1))
        else:
            c = p["cylinder"]
            out.append(cylinder(turned[0][0], turned[0][1], c["radius"], c["z"][0], c["z"][1]))
    return out


# Each maker returns (parts, footprint half sizes) for an object centred at the origin facing +y
# (its back towards -y, where a wall would be).


def workstation(rng):
    w, d, h = rng.uniform(1.0, 2.2), rng.uniform(0.6, 1.0), rng.uniform(0.75, 1.0)
    parts = []
    if rng.random() < 0.5:
        parts.append(box(-w / 2, -d / 2, 0, w / 2, d / 2, h))  # solid bench
    else:
        t = 0.05
        parts.append(box(-w / 2, -d / 2, h - t, w / 2, d / 2, h))  # bench top on two side panels
        parts.append(box(-w / 2, -d / 2, 0, -w / 2 + 0.06, d / 2, h - t))
        parts.append(box(w / 2 - 0.06, -d / 2, 0, w / 2, d / 2, h - t))
    panel = rng.uniform(0.4, 0.9)
    parts.append(box(-w / 2 + 0.05, -d / 2, h, w / 2 - 0.05, -d / 2 + 0.08, h + panel))  # back panel
    if rng.random() < 0.5:  # a shelf board or a monitor on the panel
        y = -d / 2 + 0.08
        parts.append(box(-w / 3, y, h + rng.uniform(0.1, 0.3), w / 3, y + rng.uniform(0.05, 0.3), h + panel * 0.8))
    if rng.random() < 0.4:  # a drawer unit under the bench
        parts.append(box(w / 2 - 0.5, -d / 2 + 0.05, 0, w / 2 - 0.08, d / 2 - 0.05, h * 0.6))
    return parts, (w / 2, d / 2)


def shelf(rng):
    length, depth, h = rng.uniform(0.8, 2.2), rng.uniform(0.3, 0.55), rng.uniform(1.2, 2.3)
    s = 0.05
    parts = [box(-length / 2, -depth / 2, 0, -length / 2 + s, depth / 2, h), box(length / 2 - s, -depth / 2, 0, length / 2, depth / 2, h)]
    boards = rng.randint(2, 5)
    for i in range(boards):
        z = 0.1 + (h - 0.15) * i / max(1, boards - 1)
        parts.append(box(-length / 2 + s, -depth / 2, z, length / 2 - s, depth / 2, z + 0.04))
    if rng.random() < 0.3:
        parts.append(box(-length / 2, -depth / 2, 0, length / 2, -depth / 2 + 0.02, h))  # back board
    return parts, (length / 2, depth / 2)


def cabinet(rng):
    w, d, h = rng.uniform(0.5, 1.4), rng.uniform(0.4, 0.7), rng.uniform(0.8, 2.0)
    parts = [box(-w / 2, -d / 2, 0.05, w / 2, d / 2, h)]
    parts.append(box(-w / 2 + 0.03, -d / 2 + 0.03, 0, w / 2 - 0.03, d / 2 - 0.03, 0.05))  # plinth
    if rng.random() < 0.5:  # door handles
        parts.append(box(-0.05, d / 2, h * 0.45, -0.02, d / 2 + 0.03, h * 0.6))
        parts.append(box(0.02, d / 2, h * 0.45, 0.05, d / 2 + 0.03, h * 0.6))
    return parts, (w / 2, d / 2 + 0.03)


def table(rng):
    w, d, h = rng.uniform(0.8, 1.8), rng.uniform(0.6, 1.0), rng.uniform(0.68, 0.8)
    t, leg = rng.uniform(0.03, 0.06), rng.uniform(0.04, 0.09)
    parts = [box(-w / 2, -d / 2, h - t, w / 2, d / 2, h)]
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = sx * (w / 2 - 0.05 - leg / 2), sy * (d / 2 - 0.05 - leg / 2)
            if rng.random() < 0.3:
                parts.append(cylinder(x, y, leg / 2, 0, h - t))
            else:
                parts.append(box(x - leg / 2, y - leg / 2, 0, x + leg / 2, y + leg / 2, h - t))
    return parts, (w / 2, d / 2)


def chair(rng):
    s, seat = rng.uniform(0.38, 0.5), rng.uniform(0.42, 0.5)
    back = rng.uniform(0.3, 0.5)
    parts = []
    if rng.random() < 0.5:
        parts.append(box(-s / 2, -s / 2, 0, s / 2, s / 2, seat))  # seat block
    else:
        parts.append(box(-s / 2, -s / 2, seat - 0.05, s / 2, s / 2, seat))
        for sx in (-1, 1):
            for sy in (-1, 1):
                parts.append(box(sx * s / 2 - (0.03 if sx > 0 else -0.03) - 0.015, sy * s / 2 - (0.03 if sy > 0 else -0.03) - 0.015, 0,
                                 sx * s / 2 - (0.03 if sx > 0 else -0.03) + 0.015, sy * s / 2 - (0.03 if sy > 0 else -0.03) + 0.015, seat - 0.05))
    parts.append(box(-s / 2, -s / 2, seat, s / 2, -s / 2 + 0.06, seat + back))
    return parts, (s / 2, s / 2)


def agv(rng):
    w, d, h = rng.uniform(0.7, 1.3), rng.uniform(0.5, 0.9), rng.uniform(0.2, 0.45)
    clearance = rng.uniform(0.03, 0.08)
    parts = [box(-w / 2, -d / 2, clearance, w / 2, d / 2, clearance + h)]
    top = clearance + h
    kind = rng.random()
    if kind < 0.4:
        parts.append(cylinder(rng.uniform(-w / 4, w / 4), 0, rng.uniform(0.08, 0.2), top, top + rng.uniform(0.1, 0.3)))  # lidar mast
    elif kind < 0.7:
        parts.append(box(-w / 2 + 0.1, -d / 2 + 0.1, top, w / 2 - 0.1, d / 2 - 0.1, top + rng.uniform(0.05, 0.2)))  # lift deck
    else:  # a small arm column
        parts.append(cylinder(w / 4, 0, 0.07, top, top + rng.uniform(0.3, 0.6)))
    r = clearance + 0.03
    for sx in (-1, 1):
        parts.append(cylinder(sx * (w / 2 - 0.12), -d / 2 + 0.02, 0.05, 0, r + 0.05))
        parts.append(cylinder(sx * (w / 2 - 0.12), d / 2 - 0.02, 0.05, 0, r + 0.05))
    return parts, (w / 2, d / 2)


def clutter(rng):
    kind = rng.random()
    if kind < 0.3:  # crate or box
        w, d, h = rng.uniform(0.2, 0.7), rng.uniform(0.2, 0.7), rng.uniform(0.15, 0.8)
        return [box(-w / 2, -d / 2, 0, w / 2, d / 2, h)], (w / 2, d / 2)
    if kind < 0.5:  # barrel or bin
        r, h = rng.uniform(0.12, 0.35), rng.uniform(0.3, 1.0)
        return [cylinder(0, 0, r, 0, h)], (r, r)
    if kind < 0.7:  # pallet, maybe loaded
        w, d = rng.uniform(0.8, 1.2), rng.uniform(0.6, 1.0)
        parts = [box(-w / 2, -d / 2, 0.1, w / 2, d / 2, 0.15)]
        for x in (-w / 2, -0.05, w / 2 - 0.1):
            parts.append(box(x, -d / 2, 0, x + 0.1, d / 2, 0.1))
        if rng.random() < 0.6:
            parts.append(box(-w / 2 + 0.05, -d / 2 + 0.05, 0.15, w / 2 - 0.05, d / 2 - 0.05, 0.15 + rng.uniform(0.2, 0.9)))
        return parts, (w / 2, d / 2)
    if kind < 0.85:  # cone or post
        r = rng.uniform(0.05, 0.15)
        return [box(-r * 1.5, -r * 1.5, 0, r * 1.5, r * 1.5, 0.03), cylinder(0, 0, r, 0.03, rng.uniform(0.4, 1.1))], (r * 1.5, r * 1.5)
    # a machine or a stack of boxes
    w, d = rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.0)
    h = rng.uniform(0.6, 1.8)
    parts = [box(-w / 2, -d / 2, 0, w / 2, d / 2, h * 0.6), box(-w / 3, -d / 3, h * 0.6, w / 3, d / 3, h)]
    return parts, (w / 2, d / 2)


MAKERS = {"workstation": workstation, "shelf": shelf, "cabinet": cabinet, "table": table, "chair": chair, "agv": agv, "clutter": clutter}
BASE_COLOURS = {
    "workstation": [200, 120, 40], "shelf": [90, 160, 70], "cabinet": [70, 90, 180], "table": [150, 100, 60],
    "chair": [190, 40, 60], "agv": [230, 200, 40], "clutter": None,
}
# How many of each, and whether it stands against a wall.
COUNTS = {"workstation": (0, 2), "shelf": (0, 2), "cabinet": (0, 2), "table": (0, 2), "chair": (0, 4), "agv": (0, 2), "clutter": (1, 5)}
AGAINST_WALL = {"workstation": 0.9, "shelf": 0.9, "cabinet": 0.8, "table": 0.1, "chair": 0.0, "agv": 0.0, "clutter": 0.4}


def layout(rng, textures):
    """One room: its scene fields except the camera and its free floor spots' test."""
    sx, sy, height = rng.uniform(4.0, 8.0), rng.uniform(3.5, 7.0), rng.uniform(2.4, 3.2)
    placed = []  # footprints (x0, y0, x1, y1)
    objects = []

    def free(x0, y0, x1, y1, gap=0.1):
        if x0 < 0.02 or y0 < 0.02 or x1 > sx - 0.02 or y1 > sy - 0.02:
            return False
        return all(x1 + gap < a or x0 - gap > c or y1 + gap < b or y0 - gap > d for a, b, c, d in placed)

    order = [c for c in MAKERS for _ in range(rng.randint(*COUNTS[c]))]
    rng.shuffle(order)
    if not any(c != "clutter" for c in order):
        order.append(rng.choice(["workstation", "shelf", "cabinet", "table", "agv"]))
    counter = {}
    for cls in order:
        parts, (hx, hy) = MAKERS[cls](rng)
        for _ in range(40):
            turns = rng.randint(0, 3)
            if rng.random() < AGAINST_WALL[cls]:
                wall = rng.randint(0, 3)  # back to the wall: south, east, north, west
                turns = wall
                ex, ey = (hx, hy) if wall % 2 == 0 else (hy, hx)
                along = rng.uniform(ex + 0.05, (sx if wall % 2 == 0 else sy) - ex - 0.05) if (sx if wall % 2 == 0 else sy) > 2 * ex + 0.1 else None
                if along is None:
                    continue
                if wall == 0:
                    cx, cy = along, ey + 0.01
                elif wall == 1:
                    cx, cy = sx - ex - 0.01, along
                elif wall == 2:
                    cx, cy = along, sy - ey - 0.01
                else:
                    cx, cy = ex + 0.01, along
                # a wall on the south side (y = 0) wants the object's back (-y) there: no turn;
                # east: back towards +x (turn 1 = +90 degrees takes -y to +x), ...
            else:
                ex, ey = (hx, hy) if turns % 2 == 0 else (hy, hx)
                cx, cy = rng.uniform(ex + 0.3, sx - ex - 0.3), rng.uniform(ey + 0.3, sy - ey - 0.3)
            if free(cx - ex, cy - ey, cx + ex, cy + ey):
                placed.append((cx - ex, cy - ey, cx + ex, cy + ey))
                moved = []
                for p in rotate_parts(parts, 0.0, 0.0, turns):
                    if "box" in p:
                        (x0, y0, z0), (x1, y1, z1) = p["box"]["min"], p["box"]["max"]
                        moved.append(box(x0 + cx, y0 + cy, z0, x1 + cx, y1 + cy, z1))
                    else:
                        c = p["cylinder"]
                        moved.append(cylinder(c["centre"][0] + cx, c["centre"][1] + cy, c["radius"], c["z"][0], c["z"][1]))
                counter[cls] = counter.get(cls, 0) + 1
                objects.append({
                    "name": f"{cls}_{counter[cls]}", "class": cls, "colour": colour(rng, BASE_COLOURS[cls]),
                    "texture": rng.choice(textures), "texture_scale": round(rng.uniform(0.5, 2.0), 2), "parts": moved,
                })
                break
    room = {
        "size": [round(sx, 3), round(sy, 3)], "height": round(height, 3),
        "floor_colour": colour(rng, [150, 150, 140], 70), "floor_texture": rng.choice(textures),
        "wall_colours": [colour(rng, [185, 190, 190], 60) for _ in range(4)], "wall_texture": rng.choice(textures),
    }

    def spot_is_free(x, y, margin=0.45):
        if not (margin < x < sx - margin and margin < y < sy - margin):
            return False
        return all(x < a - margin or x > c + margin or y < b - margin or y > d + margin for a, b, c, d in placed)

    return room, objects, spot_is_free, (sx, sy)


def object_centre(rng, obj):
    """A random point inside an object's bounds."""
    lo = [min(p["box"]["min"][k] if "box" in p else (p["cylinder"]["centre"][k] - p["cylinder"]["radius"] if k < 2 else p["cylinder"]["z"][0]) for p in obj["parts"]) for k in range(3)]
    hi = [max(p["box"]["max"][k] if "box" in p else (p["cylinder"]["centre"][k] + p["cylinder"]["radius"] if k < 2 else p["cylinder"]["z"][1]) for p in obj["parts"]) for k in range(3)]
    return [rng.uniform(lo[k], hi[k]) for k in range(3)]


def camera_scene(rng, name, room, objects, spot_is_free, size, width, height):
    """One frame: a camera at a free spot looking at an object (or the floor), with the light
    and sensor of this shot."""
    sx, sy = size
    for _ in range(400):
        eye = [rng.uniform(0, sx), rng.uniform(0, sy), rng.uniform(0.6, 2.0)]
        if not spot_is_free(eye[0], eye[1]):
            continue
        if objects and rng.random() < 0.8:
            target = object_centre(rng, rng.choice(objects))
        else:
            target = [rng.uniform(0.3, sx - 0.3), rng.uniform(0.3, sy - 0.3), rng.uniform(0.0, 1.2)]
        horizontal = math.hypot(target[0] - eye[0], target[1] - eye[1])
        pitch = math.degrees(math.atan2(eye[2] - target[2], horizontal))
        if horizontal >= 0.8 and -10 <= pitch <= 60:
            break
    else:
        eye, target = [sx / 2, 0.5, 1.4], [sx / 2, sy / 2, 0.5]
    fx = width / 640 * 525 * rng.uniform(0.75, 1.3)
    light = [rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.3, 1.0)]
    return {
        "name": name,
        "classes": CLASSES,
        "room": room,
        "objects": objects,
        "camera": {
            "width": width, "height": height, "fx": round(fx, 2), "fy": round(fx, 2), "frames": 1, "fps": 30,
            "path": {"waypoints": [{"position": [round(v, 3) for v in eye], "look_at": [round(v, 3) for v in target]}]},
        },
        "sensor": {
            "noise_k": 0.0015, "dropout": 0.005, "edge_holes": 0.5, "colour_noise": round(rng.uniform(0, 8), 2),
            "blur": round(rng.choice([0.0, rng.uniform(0.3, 1.5)]), 2), "seed": rng.randint(0, 2**31),
        },
        "lighting": {
            "direction": [round(v, 3) for v in light], "ambient": round(rng.uniform(0.4, 0.9), 3),
            "diffuse": round(rng.uniform(0.1, 0.6), 3), "exposure": round(rng.uniform(0.65, 1.45), 3),
            "white_balance": [round(rng.uniform(0.8, 1.2), 3) for _ in range(3)],
        },
    }


def write_scenes(folder, seed, layouts, shots, width, height, textures):
    """Writes `layouts` x `shots` one-frame scene files (JSON is YAML) and returns their paths."""
    rng = random.Random(seed)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(layouts):
        room, objects, spot_is_free, size = layout(rng, textures)
        for j in range(shots):
            scene = camera_scene(rng, f"layout{i:04d}_{j}", room, objects, spot_is_free, size, width, height)
            path = folder / f"layout{i:04d}_{j}.yaml"
            path.write_text(json.dumps(scene) + "\n")
            paths.append(path)
    return paths


if __name__ == "__main__":
    import pathlib
    import sys

    out = pathlib.Path(sys.argv[1])
    print(len(write_scenes(out, 1, 4, 3, 320, 240, TRAIN_TEXTURES)), "scenes in", out)
