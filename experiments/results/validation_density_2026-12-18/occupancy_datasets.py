"""Frustum occupancy of each synthetic benchmark's 10 validation scans (sequence 05, every 4th
of 40) on the frnet-cpu preset's grid, in full and subsampled to 20,000 points (numpy, seed 0):
the share of frustums holding a point and the points per occupied frustum. The same
independent spherical projection as occupancy.py, with each sensor's FOV (frnet/src/data/profile.rs).
    python3 occupancy_datasets.py SYNTH_DIR   (e.g. /work/mainjob/data/synth)"""
import glob, sys
import numpy as np
SETS = [  # name, folder, FOV up/down (deg), frnet-cpu grid (half the paper's H x W)
    ("kitti64", "kitti64-6x40-s0", 3.0, -25.0, 32, 256),
    ("nuscenes32", "nuscenes32-6x40-s0", 10.0, -30.0, 16, 240),
    ("poss40", "poss40-6x40-s0", 7.0, -16.0, 20, 240),
]
for name, folder, up_deg, down_deg, H, W in SETS:
    fs = sorted(glob.glob(f"{sys.argv[1]}/{folder}/sequences/05/velodyne/*.bin"))[::4][:10]
    rng = np.random.default_rng(0)
    up, down = np.radians(up_deg), np.radians(down_deg)
    occ = {"full": [], "20k": []}; ppf = {"full": [], "20k": []}; npts = []
    for f in fs:
        p = np.fromfile(f, dtype=np.float32).reshape(-1, 4); npts.append(len(p))
        for key, q in [("full", p), ("20k", p[rng.choice(len(p), min(20000, len(p)), replace=False)])]:
            r = np.linalg.norm(q[:, :3], axis=1)
            yaw = np.arctan2(q[:, 1], q[:, 0]); pitch = np.arcsin(q[:, 2] / np.maximum(r, 1e-6))
            u = np.clip(np.floor(0.5 * (1 - yaw / np.pi) * W), 0, W - 1).astype(int)
            v = np.clip(np.floor((1 - (pitch - down) / (up - down)) * H), 0, H - 1).astype(int)
            n = len(np.unique(v * W + u)); occ[key].append(n / (H * W)); ppf[key].append(len(q) / n)
    print(f"{name} {H}x{W} ({len(fs)} scans, {np.mean(npts):.0f} points, {np.mean(npts)/20000:.1f}x the budget): "
          f"occupied full {100*np.mean(occ['full']):.1f}% 20k {100*np.mean(occ['20k']):.1f}%  "
          f"points/occupied frustum full {np.mean(ppf['full']):.1f} 20k {np.mean(ppf['20k']):.1f}")
