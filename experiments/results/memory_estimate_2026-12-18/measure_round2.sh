#!/bin/sh
# Round 2 (after the bench fix): the small presets again and the range-view baselines, as measure.sh.
# Usage: sh measure_round2.sh OUT.jsonl [BINARY]   (from the repository root)
OUT=${1:-measured_round2.jsonl}
BIN=${2:-target/debug/experiments}
S=../shared/data/semantickitti-sample/sequences/00/velodyne/000000.bin
run() { # preset batch max_points
  extra=""
  [ "$3" != full ] && extra="--max-points $3"
  printf '{"preset":"%s","batch":%s,"max_points":"%s","bench":' "$1" "$2" "$3" >>"$OUT"
  "$BIN" --quiet bench --model "$1" --input "$S" --iters 2 --warmup 0 --gemm-runs 0 --batch "$2" $extra --json \
    | tr -d '\n' >>"$OUT"
  echo '}' >>"$OUT"
}
run range-view-cpu 1 full; run range-view 1 full; run frnet-tiny 1 full
run frnet-tiny 1 60000; run frnet-cpu 1 full; run frnet-cpu 1 60000
run frnet-tiny 2 full; run frnet-cpu 2 full; run range-view-cpu 1 60000
