#!/usr/bin/env bash
# New candidate poses for atlas entries, one search a host core, side by side, on a lent
# machine's CPU cores or this one's (MuJoCo C, JAX on the CPU): what benchmarks/merge_tries.py
# merges into an atlas and benchmarks/wide_share.py can rank against the shipped entries.
#   JOBS: "OBJECT:HEIGHT:SEED:FROM[:CONFIG,CONFIG]" each; FROM "neighbours" (the atlas's
#   continuation: the entries around the height, carried, then the search from the best) or
#   "random" (--no-continuation). Each job runs `atlas --resume --tries 1` in a folder of its
#   own holding the shipped atlas less its entry at HEIGHT, so the try is always written
#   (with every check an entry passes: both checks, world shares, other contact models, the
#   independent check), pinned to one core (taskset), stopped after LIMIT s (default 560;
#   a try not done by then writes nothing). Folders' atlas.json and logs land under $OUT as
#   OBJECT_HEIGHT_SEED.{json,log}, and all of them in $OUT/candidates.tgz too (a lent
#   machine sends back at most 8 files: more than 4 jobs need the bundle).
#   JOBS="ball:14.25:100:neighbours ball:14.25:101:random" bash benchmarks/gpu_entry_candidates.sh
set -uo pipefail
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
# On a lent machine, the wheels into /tmp/site (elsewhere the installed packages serve).
command -v nvidia-smi >/dev/null && STAGES=none bash benchmarks/gpu_session.sh >/dev/null
export PYTHONPATH=/tmp/site:$PWD JAX_PLATFORMS=cpu PYTHONUNBUFFERED=1
# The cpu preset searches with CMA-ES (evosax): without it every job would fail at its first
# generation, after the machine's start was paid (forty-second session: two calls lost so).
python3 -c "import evosax" 2>/dev/null || { echo "error: evosax does not import (on a lent \
machine: carry its wheel in .whl/, gpu_session.sh's usage lines)" >&2; exit 1; }
cores=$(nproc); i=0; pids=(); dirs=()
for job in ${JOBS:?JOBS names the searches}; do
  IFS=: read -r obj h seed from configs <<<"$job"
  d=/tmp/cand/${obj}_${h}_${seed}; rm -rf "$d"; mkdir -p "$d"; touch "$d/.nao_mjx_run"
  python3 - "$obj" "$h" "$d/atlas.json" <<'PY' || exit 1
import json, sys
from nao_mjx import atlas
obj, h, out = sys.argv[1], float(sys.argv[2]), sys.argv[3]
data = json.loads(atlas.SHIPPED.read_text())
data["entries"] = [e for e in data["entries"] if not (
    e["object"] == obj and abs(e["height_cm"] - h) < atlas.SAME_HEIGHT_CM)]
json.dump(data, open(out, "w"), indent=1)
PY
  extra=(); [ "$from" = random ] && extra+=(--no-continuation)
  [ -n "${configs:-}" ] && extra+=(--config ${configs//,/ })
  taskset -c $(( i % cores )) timeout -s INT "${LIMIT:-560}" python3 -m nao_mjx.atlas \
    --objects "$obj" --heights "$h:$h" --step 0.125 --resume --tries 1 --seed "$seed" \
    --no-grid --out "$d" "${extra[@]}" > "$OUT/${obj}_${h}_${seed}.log" 2>&1 &
  pids+=($!); dirs+=("$d"); i=$(( i + 1 ))
done
wait "${pids[@]}"
for d in "${dirs[@]}"; do
  [ -f "$d/atlas.json" ] && cp "$d/atlas.json" "$OUT/$(basename "$d").json"
done
(cd "$OUT" && tar czf candidates.tgz --exclude candidates.tgz -- *.log $(ls *.json 2>/dev/null))
grep -H "the entry:" "$OUT"/*.log
for d in "${dirs[@]}"; do  # a try that ran out of LIMIT writes no entry line: say so
  grep -q "the entry:" "$OUT/$(basename "$d").log" || echo "$(basename "$d"): no entry (LIMIT?)"
done
