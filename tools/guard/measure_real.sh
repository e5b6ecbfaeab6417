#!/usr/bin/env bash
# The guard's figures of one pair of calibrated models, side by side runs for docs/BENCHMARKS.md:
#   bash tools/guard/measure_real.sh DATA HVO HAZARD TAG
# DATA holds v2-test, v1-test, ood (make_ood.py --seed 7), real-nonaerial{,-2,-3} and real-aerial{,-3}
# (real_pictures.py), real-nonaerial-4 (real_fourth.py) and, when present, real-nonaerial-5
# (real_fourth.py --list real-fifth.tsv). Writes DATA/m-TAG/ and prints a summary.
set -euo pipefail
S=${SAFEUAV:-$(cd "$(dirname "$0")/../.." && pwd)/target/release/safeuav}
cd "$1"
M=$(realpath "$2"); Z=$(realpath "$3"); T=$4
mkdir -p "m-$T"
REAL=(real-nonaerial real-nonaerial-2 real-nonaerial-3 real-nonaerial-4)
[ -d real-nonaerial-5 ] && REAL+=(real-nonaerial-5)
OOD=()
for set in "${REAL[@]}"; do OOD+=(--ood "$set"); done
O=$(mktemp -d)
trap 'rm -rf "$O"' EXIT
$S eval --model "$M" --data v2-test --ood ood "${OOD[@]}" --backend cpu --json "m-$T/eval-guard-v2.json" > "m-$T/eval-guard-v2.log" 2>&1
$S eval --model "$M" --data v1-test --ood ood --backend cpu --json "m-$T/eval-guard-v1.json" > "m-$T/eval-guard-v1.log" 2>&1
for set in "${REAL[@]}" ood; do
    $S land --backend cpu --model "$M" --hazard-model "$Z" --out "$O" --json "m-$T/land-$set.json" "$set"/*/*.png > "m-$T/land-$set.log" 2>&1
done
$S land --backend cpu --model "$M" --hazard-model "$Z" --out "$O" --json "m-$T/land-real-aerial.json" real-aerial/*.png real-aerial-3/*.png \
    > "m-$T/land-real-aerial.log" 2>&1
$S eval --landing --semantic --hazard-model "$Z" --model "$M" --data v2-test --backend cpu --json "m-$T/eval-landing-v2.json" \
    > "m-$T/eval-landing-v2.log" 2>&1
$S eval --landing --model "$M" --data v1-test --backend cpu --json "m-$T/eval-landing-v1.json" > "m-$T/eval-landing-v1.log" 2>&1
python3 - "$T" <<'PY'
import glob, json, sys
t = sys.argv[1]
for f in sorted(glob.glob(f"m-{t}/land-*.json")):
    rows = [json.loads(line) for line in open(f)]
    out = sum(1 for r in rows if r.get("domain") and not r["domain"]["in_domain"])
    sites = [(r["frame"], round(r["sites"][0]["confidence"], 2)) for r in rows if r.get("sites")]
    print(f"{f}: {len(rows)} pictures, {out} out of the domain, sites on {len(sites)}: {sites[:12]}")
PY
grep -h "refused" "m-$T"/eval-guard-v*.log "m-$T"/eval-landing-v*.log | grep -v "^  [a-z-]* *[0-9]* pictures" || true
