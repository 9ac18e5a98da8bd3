#!/bin/sh
# Round 1. Peak resident memory (VmHWM) of real train steps, one fresh process per configuration:
# two train steps (so the AdamW moments exist) after the evaluation forwards, no gemm reference.
# Usage: sh measure.sh OUT.jsonl [BINARY]   (from the repository root)
OUT=${1:-measured.jsonl}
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
for p in frnet-tiny frnet-cpu fast-frnet frnet; do
  for n in full 60000; do run $p 1 $n; done
done
for p in frnet-tiny frnet-cpu; do run $p 2 full; done
run fast-frnet 2 30000
