"""Frustum occupancy of each synthetic benchmark's 10 validation scans (sequence 05, every 4th
of 40) on the frnet-cpu preset's grid, in full and subsampled to 20,000 points (numpy, seed 0):
the share of frustums holding a point and the points per occupied frustum. The same
independent spherical projection as occupancy.py, with each sensor's FOV (frnet/src/data/profile.rs).
    python3 occupancy_datasets.py SYNTH_DIR   (e.g. /work/mainjob/data/synth)"""
import glob, sys
import numpy as np
from occupancy import occupancy
SETS = [  # name, folder, FOV up/down (deg), frnet-cpu grid (half the paper's H x W)
    ("kitti64", "kitti64-6x40-s0", 3.0, -25.0, 32, 256),
    ("nuscenes32", "nuscenes32-6x40-s0", 10.0, -30.0, 16, 240),
    ("poss40", "poss40-6x40-s0", 7.0, -16.0, 20, 240),
]
for name, folder, up_deg, down_deg, H, W in SETS:
    fs = sorted(glob.glob(f"{sys.argv[1]}/{folder}/sequences/05/velodyne/*.bin"))[::4][:10]
    rng = np.random.default_rng(0)
    occ = {"full": [], "20k": []}; ppf = {"full": [], "20k": []}; npts = []
    for f in fs:
        p = np.fromfile(f, dtype=np.float32).reshape(-1, 4); npts.append(len(p))
        for key, q in [("full", p), ("20k", p[rng.choice(len(p), min(20000, len(p)), replace=False)])]:
            o, n = occupancy(q, H, W, up_deg, down_deg); occ[key].append(o); ppf[key].append(n)
    print(f"{name} {H}x{W} ({len(fs)} scans, {np.mean(npts):.0f} points, {np.mean(npts)/20000:.1f}x the budget): "
          f"occupied full {100*np.mean(occ['full']):.1f}% 20k {100*np.mean(occ['20k']):.1f}%  "
          f"points/occupied frustum full {np.mean(ppf['full']):.1f} 20k {np.mean(ppf['20k']):.1f}")
