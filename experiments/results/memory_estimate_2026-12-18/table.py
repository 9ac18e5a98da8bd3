"""Estimate vs measured train-step peak: reads measured*.jsonl, asks `experiments params` for the
estimate of each configuration, writes table.md. Run from this folder after measure.sh."""
import json, subprocess

BIN = "../../../target/debug/experiments"
rounds = {}
for name in ["measured.jsonl", "measured_round2.jsonl"]:
    for line in open(name):
        d = json.loads(line)
        b = d["bench"]
        key = (d["preset"], d["batch"], b["points"] // d["batch"])
        rounds.setdefault(key, {})[name] = b["train_peak_rss_mib"]
rows = []
for (preset, batch, n), got in rounds.items():
    out = subprocess.run([BIN, "params", "--model", preset, "--points", str(n), "--batch", str(batch), "--json"],
                         capture_output=True, text=True, check=True).stdout
    est = json.loads(out)["train_step_memory"]["total_bytes"] / 2**20
    r1, r2 = got.get("measured.jsonl"), got.get("measured_round2.jsonl")
    cell = lambda m: "—" if m is None else f"{m:,.0f} ({est / m:.2f})"
    rows.append(f"| `{preset}` | {batch} | {n:,} | {est:,.0f} | {cell(r1)} | {cell(r2)} |")
with open("table.md", "w") as f:
    f.write("| preset | batch | points per scan | estimate MiB | measured MiB, round 1 (ratio) | round 2 (ratio) |\n")
    f.write("|---|---|---|---|---|---|\n")
    f.write("\n".join(rows) + "\n")
print(open("table.md").read())
