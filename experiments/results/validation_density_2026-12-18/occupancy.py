"""Frustum occupancy of the 10 validation scans (synthetic kitti64 sequence 05, every 4th of 40),
in full and subsampled to 20,000 points (numpy, seed 0), for Tab. 5's grids: the share of
frustums holding a point and the points per occupied frustum. A spherical projection with the
kitti64 sensor's FOV (+3 to -25 deg), written here independently of mixing's.
    python3 occupancy.py DATA_ROOT   (e.g. data/synth/kitti64-6x40-s0)"""
import glob, sys
import numpy as np

def occupancy(q, H, W, up_deg, down_deg):
    """(share of the H x W frustums holding a point, points per occupied frustum) of points q."""
    up, down = np.radians(up_deg), np.radians(down_deg)
    r = np.linalg.norm(q[:, :3], axis=1)
    yaw = np.arctan2(q[:, 1], q[:, 0]); pitch = np.arcsin(q[:, 2] / np.maximum(r, 1e-6))
    u = np.clip(np.floor(0.5 * (1 - yaw / np.pi) * W), 0, W - 1).astype(int)
    v = np.clip(np.floor((1 - (pitch - down) / (up - down)) * H), 0, H - 1).astype(int)
    n = len(np.unique(v * W + u))
    return n / (H * W), len(q) / n

if __name__ == "__main__":
    fs = sorted(glob.glob(f"{sys.argv[1]}/sequences/05/velodyne/*.bin"))[::4][:10]
    rng = np.random.default_rng(0)
    for H, W in [(32,1024),(32,512),(16,1024),(32,256),(16,512),(32,128),(16,256),(16,128),(64,512)]:
        occ = {"full": [], "20k": []}; ppf = {"full": [], "20k": []}
        for f in fs:
            p = np.fromfile(f, dtype=np.float32).reshape(-1, 4)
            for name, q in [("full", p), ("20k", p[rng.choice(len(p), min(20000, len(p)), replace=False)])]:
                o, n = occupancy(q, H, W, 3.0, -25.0); occ[name].append(o); ppf[name].append(n)
        print(f"{H}x{W}: occupied full {100*np.mean(occ['full']):.1f}% 20k {100*np.mean(occ['20k']):.1f}%  "
              f"points/occupied frustum full {np.mean(ppf['full']):.1f} 20k {np.mean(ppf['20k']):.1f}")
