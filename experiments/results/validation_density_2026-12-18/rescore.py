"""Re-score every finished cell of the given grid folders at the training density.

    python3 rescore.py OUT.csv GRID_DIR...
For each cell's checkpoints/last: `experiments eval` on its own validation split in full (which
must reproduce the mIoU its result.json recorded; the check of the protocol) and with
`--max-points` = its dataset.max_points (draws --seed 0..DRAWS-1). Appends rows to OUT.csv;
cells already in it are skipped (resumable)."""
import csv, glob, json, os, subprocess, sys, tomllib
B = os.environ.get("B", "experiments")
DRAWS = int(os.environ.get("DRAWS", "1"))
out = sys.argv[1]
done = set()
if os.path.exists(out):
    done = {(r["grid"], r["cell"], r["seed"]) for r in csv.DictReader(open(out))}
new = not os.path.exists(out)
f = open(out, "a", newline=""); w = csv.writer(f)
if new:
    w.writerow(["grid", "cell", "seed", "recorded", "full", "max_points"] + [f"sub{d}" for d in range(DRAWS)]); f.flush()

def miou(args):
    r = subprocess.run([B, "eval", *args, "--json", "--quiet"], capture_output=True, text=True, cwd=os.environ.get("RUNS_ROOT", "."))
    if r.returncode != 0:
        raise RuntimeError(r.stderr.strip())
    return 100 * json.loads(r.stdout)["points"]["miou_present"]

for grid in sys.argv[2:]:
    for rj in sorted(glob.glob(f"{grid}/cells/*/seed-*/result.json")):
        d = os.path.dirname(rj); cell = d.split("/")[-2]; seed = d.split("-")[-1]
        key = (os.path.basename(grid.rstrip("/")), cell, seed)
        if key in done: continue
        rec = json.load(open(rj)); cfg = tomllib.load(open(f"{d}/config.toml", "rb"))
        ds = cfg["dataset"]
        root = ds.get("root") or f"data/synth/{ds['synthetic']}-{ds['sequences']}x{ds['scans_per_sequence']}-s{ds.get('seed', 0)}" + ("-scribble" if ds.get("scribble") else "")
        val = ds.get("val_sequences") or [f"{ds['sequences'] - 1:02d}"]
        args = ["--checkpoint", f"{d}/checkpoints/last", "--data", root, "--sequences", ",".join(val),
                "--max-scans", str(ds.get("max_val_scans", 10))]
        ev = cfg.get("eval", {})
        if ev.get("tta"): args += ["--tta"]
        try:
            full = miou(args + ["--seed", str(ev.get("seed", 0))])
        except RuntimeError as e:
            print(f"{key}: {e}", file=sys.stderr); continue
        mp = ds.get("max_points")
        subs = [miou(args + ["--max-points", str(mp), "--seed", str(s)]) for s in range(DRAWS)] if mp else []
        w.writerow([*key, f"{100*rec['metrics']['miou']:.3f}", f"{full:.3f}", mp, *[f"{x:.3f}" for x in subs]]); f.flush()
        print(*key, f"recorded {100*rec['metrics']['miou']:.2f} full {full:.2f} sub", " ".join(f"{x:.2f}" for x in subs), flush=True)
