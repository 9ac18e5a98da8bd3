"""Rows of one grid from rescore.csv: mIoU on full validation scans and at the training density,
and the paired per-seed Δ of each row against the previous (or --ref) row, both densities.

    python3 rescore_table.py rescore.csv GRID [--ref CELL] CELL...
"""
import csv, sys, statistics as st
args = sys.argv[1:]; path, grid = args[:2]; cells = args[2:]
ref = None
if cells and cells[0] == "--ref": ref = cells[1]; cells = cells[2:]
rows = [r for r in csv.DictReader(open(path)) if r["grid"] == grid]
def get(cell, col): return {r["seed"]: float(r[col]) for r in rows if r["cell"] == cell and r[col]}
def ms(v):
    v = list(v)
    return f"{st.mean(v):.1f} ± {st.stdev(v):.1f}" if len(v) > 1 else (f"{v[0]:.1f}" if v else "—")
def paired(a, b):
    s = sorted(set(a) & set(b)); d = [a[k] - b[k] for k in s]
    if not d: return ""
    m = st.mean(d); sd = st.stdev(d) if len(d) > 1 else float("nan")
    ag = sum(1 for x in d if (x > 0) == (m > 0))
    return f"{m:+.1f} ± {sd:.1f}{' *' if abs(m) > sd else ''} ({ag}/{len(d)})"
print("| cell | full scans | at budget | budget − full | Δ full | Δ at budget | per seed at budget |")
print("|---|---|---|---|---|---|---|")
prev = None
for c in cells:
    full, sub = get(c, "full"), get(c, "sub0")
    gain = paired(sub, full)
    against = ref if ref else prev
    df = paired(full, get(against, "full")) if against and against != c else ""
    ds = paired(sub, get(against, "sub0")) if against and against != c else ""
    print(f"| {c} | {ms(full.values())} | {ms(sub.values())} | {gain} | {df} | {ds} | " + " / ".join(f"{sub[k]:.1f}" for k in sorted(sub)) + " |")
    prev = c
