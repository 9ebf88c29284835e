#!/usr/bin/env bash
# The atlas under today's protocol on a lent machine's host cores (MuJoCo C, JAX on the CPU),
# in as many calls as it takes (each resumes):
#   1. every entry checked again under the current protocol, once (recheck_atlas.py
#      --reverify --annotate: its verification settings and joint offsets; the folder's
#      .reverified marks it done; the rows come back as reverify.csv),
#   2. what the entries of OBJECTS lack then measured (atlas --resume --measure-only: world
#      shares, the other contact models; .measured marks it done),
#   3. each entry of OBJECTS (default ball) at MAX_CM (default 18.5) or below that now holds less
#      than F = 1 searched again (atlas --improve-below 1, TRIES tries, default 2, of BUDGET
#      minutes, default 1.5), one height a time through gpu_session.sh's atlas stage, whole
#      centimetres first; a height whose atlas call ended is listed in .searched, not tried again;
#      CONFIG: TOML files over the cpu preset for these searches, layered in order (e.g.
#      "benchmarks/configs/ahead3cm.toml benchmarks/configs/worlds8.toml").
# ATLAS_DIR: the folder on the machine (default /tmp/atlas-rv); ATLAS_FROM: a folder whose
# atlas.json (and .reverified, .searched) a fresh machine resumes from (default: the shipped
# atlas, nao_mjx/data). atlas.json, .reverified, .searched and the logs come back under $OUT.
set -uo pipefail
end=$(( $(date +%s) + ${LIMIT:-560} ))
o=${ATLAS_DIR:-/tmp/atlas-rv}; OUT=${OUT:-/tmp/out}; from=${ATLAS_FROM:-nao_mjx/data}
mkdir -p "$o" "$OUT"
if [ ! -f "$o/atlas.json" ]; then
  cp "$from/atlas.json" "$o/"; touch "$o/.nao_mjx_run" "$o/.searched"
  for f in .reverified .measured .searched; do [ -f "$from/$f" ] && cp "$from/$f" "$o/"; done
fi
STAGES=none bash benchmarks/gpu_session.sh >/dev/null  # the wheels into /tmp/site
export PYTHONPATH=/tmp/site:$PWD JAX_PLATFORMS=cpu PYTHONUNBUFFERED=1
back() { cp "$o/atlas.json" "$o/.searched" "$OUT/"; for f in .reverified .measured; do
  [ -f "$o/$f" ] && cp "$o/$f" "$OUT/"; done; }
if [ ! -f "$o/.reverified" ]; then
  t0=$(date +%s)
  timeout -s INT $(( end - t0 )) python3 benchmarks/recheck_atlas.py --atlas "$o/atlas.json" \
    --reverify --annotate --csv "$OUT/reverify.csv" 2>&1 | tee "$OUT/reverify.log" | tail -3
  # recheck exits 1 where a level changed (expected here): done is the protocol in atlas.json
  python3 -c "import json, sys; from nao_mjx import config; c = json.load(open(sys.argv[1]))[
    'config']; sys.exit(c['variation']['joint_offset_max_deg'] != config.Config().variation.\
joint_offset_max_deg)" "$o/atlas.json" && touch "$o/.reverified"
  echo "reverify: $(( $(date +%s) - t0 )) s wall" | tee -a "$OUT/reverify.log"
fi
back
[ -f "$o/.reverified" ] || exit 1
if [ ! -f "$o/.measured" ]; then  # the world shares and other contact models, searching nothing
  t0=$(date +%s)
  timeout -s INT $(( end - t0 )) python3 -m nao_mjx.atlas --objects ${OBJECTS:-ball} \
    --heights 12:20 --step 0.125 --resume --measure-only --no-grid --out "$o" 2>&1 \
    | grep -v -i 'import warp' | tee -a "$OUT/measure.log" | grep '^wrote' && touch "$o/.measured"
  echo "measure: $(( $(date +%s) - t0 )) s wall" | tee -a "$OUT/measure.log"
  back
fi
[ -f "$o/.measured" ] || exit 1
todo=$(python3 - "$o/atlas.json" "${MAX_CM:-18.5}" "${OBJECTS:-ball}" <<'PY'
import json, sys
entries, top, objects = json.load(open(sys.argv[1]))["entries"], float(sys.argv[2]), sys.argv[3]
low = [(e["height_cm"] % 1 != 0, e["height_cm"], e["object"]) for e in entries
       if e["object"] in objects.split() and e["verified_fitness"] < 1 - 1e-6
       and e["height_cm"] <= top]
print(" ".join(f"{o}:{h:g}" for _, h, o in sorted(low)))
PY
)
for case in $todo; do
  grep -qx "$case" "$o/.searched" && continue
  left=$(( end - $(date +%s) )); [ "$left" -lt 120 ] && break
  before=$(grep -c '^wrote' "$OUT/atlas.log" 2>/dev/null || true)
  STAGES=atlas ATLAS_DIR=$o ATLAS_LIMIT=$left ATLAS_TRIES=${TRIES:-2} ATLAS_OBJECTS=${case%%:*} \
    ATLAS_HEIGHTS=${case##*:}:${case##*:} ATLAS_EXTRA="--preset cpu --engine c --improve-below 1 \
--time-budget ${BUDGET:-1.5}${CONFIG:+ --config $CONFIG}" bash benchmarks/gpu_session.sh >/dev/null
  [ "$(grep -c '^wrote' "$OUT/atlas.log")" -gt "${before:-0}" ] && echo "$case" >> "$o/.searched"
  grep "the entry:" "$OUT/atlas.log" | tail -1
  back
done
echo "left to search: $(for c in $todo; do grep -qx "$c" "$o/.searched" || echo -n "$c "; done)"
