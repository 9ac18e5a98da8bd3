"""Rank correlation of the paper's Tab. 7 mIoU with the hold-out measures (real_full.json).

    python3 spearman.py real_full.json
"""
import json, sys

PAPER = {"1x3": 67.6, "3x1": 67.4, "1x5": 67.5, "5x1": 67.4, "cross3x3": 67.5,
         "cross5x5": 67.4, "3x5": 67.1, "3x3": 66.8, "5x5": 66.6}

def ranks(v):
    # average ranks for ties
    order = sorted(range(len(v)), key=lambda i: v[i])
    r = [0.0] * len(v)
    i = 0
    while i < len(v):
        j = i
        while j + 1 < len(v) and v[order[j + 1]] == v[order[i]]:
            j += 1
        for k in range(i, j + 1):
            r[order[k]] = (i + j) / 2 + 1
        i = j + 1
    return r

def spearman(a, b):
    ra, rb = ranks(a), ranks(b)
    n = len(a); ma, mb = sum(ra) / n, sum(rb) / n
    cov = sum((x - ma) * (y - mb) for x, y in zip(ra, rb))
    va = sum((x - ma) ** 2 for x in ra) ** 0.5; vb = sum((y - mb) ** 2 for y in rb) ** 0.5
    return cov / (va * vb)

d = json.load(open(sys.argv[1]))
rows = d["windows"]
names = [r["window"] for r in rows]
miou = [PAPER[n] for n in names]
pts = d["points"]
measures = {
    "created share": [r["created"] / pts for r in rows],
    "mean range error": [r["mean_range_error_m"] for r in rows],
    "off-surface share": [r["score"]["off_surface"] / r["score"]["refilled"] for r in rows],
    "label kept share": [r["score"]["label_kept"] / r["score"]["scored"] for r in rows],
    "label wrong share": [r["label_wrong"] / r["score"]["scored"] for r in rows],
}
for k, v in measures.items():
    print(f"{k:>18}: Spearman rho with the paper's mIoU = {spearman(v, miou):+.2f}")
