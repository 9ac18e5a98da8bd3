"""Does the gain from scoring at the training density follow the change in frustum occupancy?
Tab. 5's eight grids on kitti64 plus Fast-FRNet (the same model as Tab. 5's 32x256 cell) on
nuscenes32 and poss40: occupied share in full minus at 20k (occupancy.txt,
occupancy_datasets.txt) against the mean re-scoring gain of the 3 seeds (rescore.csv).
    python3 occupancy_gain.py"""
import csv, collections, re, statistics as st
occ = {}
for line in open("occupancy.txt"):
    m = re.match(r"(\d+)x(\d+): occupied full ([\d.]+)% 20k ([\d.]+)%", line)
    occ[f"height={m[1]},width={m[2]}"] = float(m[3]) - float(m[4])
for line in open("occupancy_datasets.txt"):
    m = re.match(r"(\w+) \d+x\d+ .*occupied full ([\d.]+)% 20k ([\d.]+)%", line)
    occ[f"model=fast_frnet,data={m[1]}"] = float(m[2]) - float(m[3])
gain = collections.defaultdict(list)
for r in csv.DictReader(open("rescore.csv")):
    if r["cell"] in occ and r["grid"] in ("ablation_resolution_out", "benchmark_sup_out"):
        gain[r["cell"]].append(float(r["sub0"]) - float(r["full"]))
cells = [c for c in occ if c in gain and c != "model=fast_frnet,data=kitti64"]  # = 32x256
def ranks(v):
    order = sorted(range(len(v)), key=lambda i: v[i]); r = [0.0] * len(v)
    for k, i in enumerate(order): r[i] = k
    return r
x = [occ[c] for c in cells]; y = [st.mean(gain[c]) for c in cells]
rx, ry = ranks(x), ranks(y)
n = len(cells); rho = 1 - 6 * sum((a - b) ** 2 for a, b in zip(rx, ry)) / (n * (n * n - 1))
for c, a, b in sorted(zip(cells, x, y), key=lambda t: -t[1]):
    print(f"{c:32s} occupied share drop {a:5.1f} pp   gain {b:+.2f} ± {st.stdev(gain[c]):.2f}")
print(f"Spearman rho over {n} grids: {rho:+.2f}")
