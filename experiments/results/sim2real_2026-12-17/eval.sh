#!/bin/bash
# Sim-to-real probe: each checkpoint on the real sample scans and on the synthetic validation
# sequence, clean and with one property moved toward the other domain (make.py).
# usage: eval.sh OUTDIR CKPT...
cd /work/mainjob
B=./experiments-dev; S=/work/mainjob/sim2real; out=$1; shift; mkdir -p $out
for ck in "$@"; do
  tag=$(echo $ck | sed 's#runs/##; s#/cells/#_#; s#/checkpoints/.*##; s#/#_#g')
  $B eval --checkpoint $ck --data /work/shared/data/semantickitti-sample --sequences 00 --quiet --json > $out/$tag.real.json
  $B eval --checkpoint $ck --data data/synth/kitti64-6x40-s0 --sequences 05 --max-scans 10 --quiet --json > $out/$tag.syn.json
  for v in $S/syn_*; do $B eval --checkpoint $ck --data $v --sequences 05 --max-scans 10 --quiet --json > $out/$tag.$(basename $v).json; done
  for v in $S/real_*; do $B eval --checkpoint $ck --data $v --sequences 00 --quiet --json > $out/$tag.$(basename $v).json; done
done
