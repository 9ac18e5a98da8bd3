#!/usr/bin/env bash
# A fuzzing campaign: each target in turn for SECONDS (or the targets named after it), with the
# limits issue 19 sets (an input taking over 10 s is a hang, an allocation over 2 GiB or a resident
# size over 3 GiB is a bug), new inputs kept in corpus-work/ (not committed) beside the committed
# seeds in corpus/. One line per target goes to campaign.log: executions, seconds, and how it
# ended. A crash's input lands in artifacts/TARGET/; copy it to corpus/TARGET/regress-NAME with
# the fix so that tests/tests/fuzz_corpus.rs replays it from then on.
#
#   cd fuzz && ./campaign.sh 300                # every target, 5 minutes each
#   cd fuzz && ./campaign.sh 600 mixers checkpoint
set -uo pipefail
cd "$(dirname "$0")"
seconds=${1:?usage: campaign.sh SECONDS [TARGET ...]}
shift
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    mapfile -t targets < <(sed -n 's/^name = "\(.*\)"$/\1/p' Cargo.toml | grep -v frnet-fuzz)
fi
for t in "${targets[@]}"; do
    mkdir -p "corpus-work/$t" "artifacts/$t"
    log="corpus-work/$t.log"
    cargo +nightly fuzz run -O "$t" "corpus-work/$t" "corpus/$t" -- \
        -max_total_time="$seconds" -timeout=10 -rss_limit_mb=3072 -malloc_limit_mb=2048 \
        -print_final_stats=1 >"$log" 2>&1
    rc=$?
    runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    secs=$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' "$log" | tail -1)
    how=ok
    if [ "$rc" -ne 0 ]; then
        how=$(grep -v "^ *Running" "$log" | grep -m1 -E "panicked at|ERROR: libFuzzer|==ERROR|out-of-memory|timeout" | cut -c1-160)
    fi
    printf '%s\t%s\t%s runs\t%s s\t%s\n' "$(date -u +%FT%TZ)" "$t" "${runs:-?}" "${secs:-?}" "$how" | tee -a campaign.log
done
