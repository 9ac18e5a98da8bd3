"""How many frustums does each mixer fill from both scans? (Fig. 9's mechanism, paper §3.3:
point-level mixing "causes two distinct scenes to mix within the same frustum region".)

For each mixer and seed, `experiments augment --op MIXER` mixes real SemanticKITTI frames A
and B; each output point is traced back to A or B by its exact float32 coordinates; the
output is projected onto a frustum grid (eq. (1), KITTI's +3/-25 degree FOV) and we count the
occupied frustums holding points of both scans. Each mix runs with `--grid` set to the grid it
is counted on, as training runs FrustumMix on the model's grid.

    python3 mixed_frustums.py EXPERIMENTS_BIN SEQUENCE_DIR > mixed_frustums.txt
"""
import subprocess, sys, tempfile, os
import numpy as np

exe, seq = sys.argv[1], sys.argv[2]
PAIRS = [("000000", "000002"), ("000001", "000000"), ("000002", "000001")]
SEEDS = range(5)
GRIDS = [(64, 512), (32, 256)]  # the paper's KITTI grid, our CPU preset's

def load(name):
    return np.fromfile(f"{seq}/velodyne/{name}.bin", dtype=np.float32).reshape(-1, 4)

def cells(p, h, w, up=3.0, down=-25.0):
    x, y, z = p[:, 0].astype(np.float64), p[:, 1].astype(np.float64), p[:, 2].astype(np.float64)
    r = np.sqrt(x * x + y * y + z * z)
    yaw = -np.arctan2(y, x)
    pitch = np.arcsin(np.clip(z / np.maximum(r, 1e-9), -1, 1))
    fov = np.radians(up) - np.radians(down)
    u = np.floor(0.5 * (yaw / np.pi + 1.0) * w).clip(0, w - 1)
    v = np.floor((1.0 - (pitch - np.radians(down)) / fov) * h).clip(0, h - 1)
    return (v * w + u).astype(np.int64)

print(f"{'mixer':<12} {'grid':>7} {'mixed frustums % of occupied':>30} {'points from B %':>16}")
with tempfile.TemporaryDirectory() as tmp:
    for mixer in ["frustum_mix", "laser_mix", "polar_mix"]:
        stats = {g: [] for g in GRIDS}
        fromb = {g: [] for g in GRIDS}
        for (h, w), a, b in [(g, a, b) for g in GRIDS for a, b in PAIRS]:
            A, B = load(a), load(b)
            akeys = set(map(bytes, A[:, :3].copy().view(np.uint8).reshape(-1, 12)))
            for seed in SEEDS:
                out = os.path.join(tmp, "out.bin")
                subprocess.run([exe, "augment", "--op", mixer, "--input", f"{seq}/velodyne/{a}.bin",
                                "--labels", f"{seq}/labels/{a}.label", "--other", f"{seq}/velodyne/{b}.bin",
                                "--other-labels", f"{seq}/labels/{b}.label", "--out", out,
                                "--seed", str(seed), "--grid", f"{h}x{w}"], check=True, capture_output=True)
                O = np.fromfile(out, dtype=np.float32).reshape(-1, 4)
                keys = map(bytes, O[:, :3].copy().view(np.uint8).reshape(-1, 12))
                is_a = np.fromiter((k in akeys for k in keys), dtype=bool, count=len(O))
                fromb[(h, w)].append(100.0 * (~is_a).mean())
                c = cells(O, h, w)
                has_a = np.zeros(h * w, bool); has_a[c[is_a]] = True
                has_b = np.zeros(h * w, bool); has_b[c[~is_a]] = True
                occ = has_a | has_b
                stats[(h, w)].append(100.0 * (has_a & has_b).sum() / occ.sum())
        for g in GRIDS:
            v = np.array(stats[g])
            print(f"{mixer:<12} {g[0]:>3}x{g[1]:<3} {v.mean():>22.2f} ± {v.std(ddof=1):.2f} {np.mean(fromb[g]):>16.1f}")
