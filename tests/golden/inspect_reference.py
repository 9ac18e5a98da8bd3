"""Independent reference for `experiments inspect` on a real SemanticKITTI frame.

Computes the figures that tests/tests/inspect_real.rs checks, with numpy only and no code of
this project: eq. (1) of the FRNet paper in float32 as the authors' preprocessor does.
Run: python3 tests/golden/inspect_reference.py ../shared/data/semantickitti-sample/sequences/00 000000 [H W [UP DOWN]]
"""
import json
import sys

import numpy as np

seq, frame = sys.argv[1], sys.argv[2]
H, W = (int(sys.argv[3]), int(sys.argv[4])) if len(sys.argv) > 4 else (64, 512)
UP, DOWN = (float(sys.argv[5]), float(sys.argv[6])) if len(sys.argv) > 6 else (3.0, -25.0)
pts = np.fromfile(f"{seq}/velodyne/{frame}.bin", dtype=np.float32).reshape(-1, 4)
lab = np.fromfile(f"{seq}/labels/{frame}.label", dtype=np.uint32)
x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
d = np.sqrt(x * x + y * y + z * z)
yaw = -np.arctan2(y, x)
pitch = np.arcsin(np.clip(z / d, np.float32(-1), np.float32(1)))
fov_down = np.float32(np.deg2rad(abs(DOWN)))
fov = np.float32(np.deg2rad(abs(UP) + abs(DOWN)))
pi = np.float32(np.pi)
u = np.float32(0.5) * (yaw / pi + np.float32(1)) * np.float32(W)
v = (np.float32(1) - (pitch + fov_down) / fov) * np.float32(H)
u = np.clip(np.floor(u), 0, W - 1).astype(np.int64)
v = np.clip(np.floor(v), 0, H - 1).astype(np.int64)
counts = np.bincount(v * W + u, minlength=H * W)
occ = int((counts > 0).sum())
n = len(pts)
sem = lab & 0xFFFF
ids, cnt = np.unique(sem, return_counts=True)
print(json.dumps({
    "points": n,
    "cells_occupied": occ,
    "empty_fraction": (H * W - occ) / (H * W),
    "max_points_per_cell": int(counts.max()),
    "mean_points_per_cell": n / occ,
    "points_lost_range_image": (n - occ) / n,
    "class_histogram": {str(int(i)): int(c) for i, c in zip(ids, cnt)},
    "instances": int(len(np.unique(lab[(lab >> 16) > 0]))),
    "bounds_min": [float(pts[:, k].min()) for k in range(4)],
    "bounds_max": [float(pts[:, k].max()) for k in range(4)],
    "rows_occupied": int(len(np.unique(v))),
}))
