#!/usr/bin/env bash
# One lent-GPU call, stages chosen by STAGES (default "cfit fitness"). CPU work first.
#   cfit     bench_fitness.py: MuJoCo C on every host core (early exit), C_POPS, C_SETS
#            (default random and late-generation poses; the CPU work: run it first)
#   fitness  bench_fitness.py: MJX_ENGINES (default "mjx"; "mjx mjx-warp" with warp-lang) on
#            the GPU, the same poses, POPS
#   agree    engines_agree.py: MuJoCo C vs MJX-JAX vs MJX-Warp (IMPLS) on AGREE_POSES poses
#   calib    calibrate_ladder.py on the GPU (MJX): CALIB_POSES poses, box and ball, 12/15 cm
#   ga       bench_ga.py over GA_POPS (a whole generation vs the fitness alone)
#   evolve   python -m nao_mjx.evolve with EVOLVE_ARGS (the GPU preset by default); with
#            FRESH=1 in empty JAX and Warp caches of its own (a cold start on a warm machine)
#   evolve2  the same again, with the compilation cache the first run filled
#   profile  profile_step.py over PROF_POPS (mjx.step phase by phase)
#   sweep    sweep_physics.py: VARIANTS on SWEEP_POSES fixed poses, MJX and C
#   memory   bench_fitness.py --short over MEM_POPS (largest population that fits)
#   cases    python -m nao_mjx.evolve for each of CASES (default "ball:15 box:15 ball:12 box:12")
#            REPEAT times each (default 2: the second with warm caches), EVOLVE_EXTRA added;
#            one summary row per run in cases.txt (wall, verified F, generations, stop)
#   atlas    python -m nao_mjx.atlas --objects ATLAS_OBJECTS --heights ATLAS_HEIGHTS (default
#            box ball, 12:20, --step 1, --tries 2, ATLAS_EXTRA: --preset gpu --engine mjx) into /tmp/atlas-gpu, stopped (SIGINT, it
#            resumes) after ATLAS_LIMIT s (default 540); a later call on the warm machine
#            resumes it (a fresh one resumes from ATLAS_FROM/atlas.json, carried); atlas.json/.csv
#            and the log come back
#   buckets  python -m nao_mjx.evolve with EVOLVE_ARGS once for each smallest ladder bucket in
#            BUCKETS (default "8192 512": rollout.MIN_BUCKET, set before the run), each in an
#            empty JAX cache of its own; one row per run in buckets.txt (wall, verified F)
#   search   bench_search.py with SEARCH_ARGS on the host's cores (MuJoCo C, --jobs seeds at
#            a time, JAX on the CPU as on a laptop: the GPU stays free): the many-seed search
#            benchmark; its JSON-lines log comes back (search$SEARCH_TAG.jsonl)
# Logs (every row), gpu.txt and the run's result/history/pose come back under $OUT. STAMP=1:
# every logged line after its seconds since the stage began, with JAX's slow compile phases.
# Usage (repo root, wheels in .whl/ from shared/tools/gpu-wheels.sh, plus evosax, which the
# lent image lacks too and the cmaes presets need:
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 \
#     --implementation cp -d .whl evosax==0.3.2 dotmap tomli-w):
#   STAGES="fitness evolve" POPS="1024 4096" bash benchmarks/gpu_session.sh
set -uo pipefail
pipi() { python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
  --target /tmp/site "$@"; }
# The wheels this call carried (.whl/, from shared/tools/gpu-wheels.sh); a warm machine keeps
# /tmp/site from an earlier call, and installs again only where the carried wheels differ
# from those it installed (the marker lists them: a call that adds evosax gets it).
# warp-lang arrives in parts (shared/tools/warp-wheels.sh): once all are in /tmp/w,
# assemble, check and install it.
# Once a machine: calls running side by side (gpu_atlas.sh beside a search) share /tmp/site.
if compgen -G ".whl/*.whl" >/dev/null; then
  wheels=$(cd .whl && ls *.whl)
  if [ "$wheels" != "$(cat /tmp/site/.nao_mjx_wheels 2>/dev/null)" ]; then
    pipi .whl/*.whl || exit 1; echo "$wheels" > /tmp/site/.nao_mjx_wheels
  fi
fi
for d in .wc1 .wc2 .wc3; do [ -d "$d" ] && mkdir -p /tmp/w && cp "$d"/* /tmp/w/; done
if [ -f /tmp/w/name ] && [ -f /tmp/w/sha256 ] && [ ! -d /tmp/site/warp ]; then
  whl=/tmp/w/$(cat /tmp/w/name); cat /tmp/w/part_* > "$whl"
  if [ "$(sha256sum "$whl" | cut -d' ' -f1)" = "$(cat /tmp/w/sha256)" ]; then pipi "$whl" || exit 1
  else echo "warp-lang parts do not match their sha256" >&2; fi
fi
export PYTHONPATH=/tmp/site:$PWD
python3 -c "import evosax" 2>/dev/null || echo "warning: evosax is not installed (the cmaes \
strategy, default of the gpu preset, needs it): see the usage lines above" >&2
export PYTHONUNBUFFERED=1 NAO_MJX_JAX_CACHE=${NAO_MJX_JAX_CACHE:-$PWD/.cache/jax-gpu}
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
logged() {  # logged NAME CMD...: run CMD, drop MJX's "Failed to import warp", tee to $OUT/NAME
  local name=$1; shift
  if [ "${STAMP:-0}" = 1 ]; then  # each line after its seconds since the start; JAX's
    # compile log (JAX_LOG_COMPILES) kept where a phase took 0.5 s or more, and the search
    # step's cache hits
    PYTHONUNBUFFERED=1 JAX_LOG_COMPILES=1 "$@" 2>&1 | grep --line-buffered -v -i 'import warp' |
      python3 -u -c '
import re, sys, time
t0 = time.time()
for line in sys.stdin:
    bare = re.sub(r"^(WARNING|INFO|DEBUG):[\w.]+:", "", line)
    took = re.search(r"^Finished .* in ([0-9.e-]+) sec", bare)
    hit = bare.startswith("Persistent compilation cache hit")
    if bare.startswith("Compiling ") or (hit and "jit_step" not in bare) or (
            took and float(took.group(1)) < 0.5):
        continue
    print(f"{time.time() - t0:7.1f} {line}", end="")' | tee "$OUT/$name"
  else
    "$@" 2>&1 | grep -v -i 'import warp' | tee "$OUT/$name"
  fi
}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
nproc | tee -a "$OUT/gpu.txt"
for stage in ${STAGES:-cfit fitness}; do
  case $stage in
    cfit) logged c-${C_POPS:-256}.log python3 benchmarks/bench_fitness.py \
            --object ${OBJECT:-box} --height 15 --engines c --sets ${C_SETS:-random late} \
            --pops ${C_POPS:-256} --repeats 1 --csv "$OUT/c-${C_POPS:-256}.csv" ;;
    fitness) logged bench.log python3 benchmarks/bench_fitness.py --object ${OBJECT:-box} \
               --height 15 --engines ${MJX_ENGINES:-mjx} --sets ${MJX_SETS:-random late} \
               --pops ${POPS:-1024} --repeats ${REPEATS:-1} --csv "$OUT/mjx.csv" ;;
    agree) logged agree.log python3 benchmarks/engines_agree.py --object ${OBJECT:-box} \
             --height 15 --poses ${AGREE_POSES:-1024} --impls ${IMPLS:-jax} \
             --chunk ${AGREE_CHUNK:-1027} --csv "$OUT/agree.csv" ;;
    calib) logged calib.log python3 benchmarks/calibrate_ladder.py --engine mjx \
             --poses ${CALIB_POSES:-1024} --heights 12 15 --box-peaks ${BOX_PEAKS:-0.04} \
             --ball-peaks ${BALL_PEAKS:-25} --chunk ${CALIB_CHUNK:-1024} --csv "$OUT/calib.csv" ;;
    ga) logged ga.log python3 benchmarks/bench_ga.py --object box --height 15 --engine mjx \
          --pops ${GA_POPS:-256} ;;
    evolve) if [ "${FRESH:-0}" = 1 ]; then  # cold caches of its own
              fresh=$(mktemp -d); env NAO_MJX_JAX_CACHE="$fresh/jax" WARP_CACHE_PATH="$fresh/warp" \
                python3 -m nao_mjx.evolve ${EVOLVE_ARGS:---object box --height 15} \
                --out /tmp/run-fresh 2>&1 | grep -v -i 'import warp' | tee "$OUT/evolve-fresh.log"
              cp /tmp/run-fresh/result.json "$OUT/result-fresh.json"
            else
              logged evolve.log python3 -m nao_mjx.evolve ${EVOLVE_ARGS:---object box --height 15} \
                --out /tmp/run
              cp /tmp/run/result.json /tmp/run/history.csv /tmp/run/best_pose.png "$OUT/"
            fi ;;
    evolve2) # the same run again: the persistent compilation cache is now warm
            logged evolve2.log python3 -m nao_mjx.evolve \
              ${EVOLVE_ARGS:---object box --height 15} --out /tmp/run2
            cp /tmp/run2/result.json "$OUT/result2.json" ;;
    profile) logged profile.log python3 benchmarks/profile_step.py --object box --height 15 \
               --pops ${PROF_POPS:-1024} ;;
    sweep) logged sweep.log python3 benchmarks/sweep_physics.py --object box --height 15 \
             --poses ${SWEEP_POSES:-1024} --variants ${VARIANTS:-base ls8} --c-variants \
             --npz "$OUT/sweep.npz" ;;
    cases) for c in ${CASES:-ball:15 box:15 ball:12 box:12}; do
             for i in $(seq 1 ${REPEAT:-2}); do
               o=/tmp/case-${c/:/}-$i; rm -rf "$o"; t0=$(date +%s.%N)
               python3 -m nao_mjx.evolve --object ${c%%:*} --height ${c##*:} ${EVOLVE_EXTRA:-} \
                 --out "$o" 2>&1 | grep -v -i 'import warp' >> "$OUT/cases.log"
               t1=$(date +%s.%N)
               python3 - "$o/result.json" "$c${EVOLVE_EXTRA:+ $EVOLVE_EXTRA}" "$i" "$t0" "$t1" <<'PY' \
                 | tee -a "$OUT/cases.txt"
import json, sys
path, case, i, t0, t1 = sys.argv[1:]
wall = float(t1) - float(t0)
try:
    r = json.load(open(path))
except OSError:
    print(f"{case} run {i}: no result ({wall} s)"); sys.exit()
v = r["verification"]
print(f"{case} run {i}: {float(wall):.1f} s process wall, run {r['wall_time_s']} s, verified F "
      f"{v['verified_fitness']:.1f}, search F {r['best_fitness']:.1f}, generations "
      f"{r['generations']}, evaluations {r['evaluations']}, checks {r['checks']}, stop "
      f"{r['stop_reason']}, timings {r['timings_s']}, {r['engine_detail']}")
PY
             done
           done ;;
    atlas) o=${ATLAS_DIR:-/tmp/atlas-gpu}; resume=""
           # A fresh machine resumes from the atlas.json an earlier call brought back
           if [ ! -f "$o/atlas.json" ] && [ -f "${ATLAS_FROM:-/nonexistent}/atlas.json" ]; then
             mkdir -p "$o"; cp "$ATLAS_FROM/atlas.json" "$o/"; touch "$o/.nao_mjx_run"; fi
           [ -f "$o/atlas.json" ] && resume=--resume
           t0=$(date +%s.%N)
           timeout -s INT ${ATLAS_LIMIT:-540} python3 -m nao_mjx.atlas \
             --objects ${ATLAS_OBJECTS:-box ball} --heights ${ATLAS_HEIGHTS:-12:20} --step 1 \
             --tries ${ATLAS_TRIES:-2} ${ATLAS_EXTRA:---preset gpu --engine mjx} --no-grid \
             --out "$o" $resume 2>&1 \
             | grep -v -i 'import warp' | tee -a "$OUT/atlas.log"
           echo "atlas call: $(python3 -c "import sys; print(round(float(sys.argv[2]) - \
             float(sys.argv[1]), 1))" "$t0" "$(date +%s.%N)") s wall" | tee -a "$OUT/atlas.log"
           cp "$o/atlas.json" "$o/atlas.csv" "$OUT/" 2>/dev/null ;;
    search) logged search${SEARCH_TAG:-}.log env JAX_PLATFORMS=cpu python3 \
              benchmarks/bench_search.py ${SEARCH_ARGS:---seeds 8} \
              --log "$OUT/search${SEARCH_TAG:-}.jsonl" ;;
    buckets) for b in ${BUCKETS:-8192 512}; do  # fewer buckets: fewer lax.switch branches
               fresh=$(mktemp -d); t0=$(date +%s.%N)
               logged evolve-b$b.log env NAO_MJX_JAX_CACHE="$fresh/jax" python3 -c '
import runpy, sys
from nao_mjx import runtime
runtime.prepare_xla_env()  # before jax is imported, as evolve does
import nao_mjx.rollout
nao_mjx.rollout.MIN_BUCKET = int(sys.argv[1])
sys.argv = ["nao_mjx.evolve", *sys.argv[2:]]
runpy.run_module("nao_mjx.evolve", run_name="__main__")' "$b" \
                 ${EVOLVE_ARGS:---object box --height 15} --out /tmp/run-b$b
               python3 -c "import json, sys; r = json.load(open(sys.argv[1])); print(
                 f'min bucket {sys.argv[2]}: {float(sys.argv[4]) - float(sys.argv[3]):.1f} s wall,',
                 f'verified F {r[\"verification\"][\"verified_fitness\"]},',
                 f'{r[\"evaluations\"]} evaluations')" /tmp/run-b$b/result.json "$b" "$t0" \
                 "$(date +%s.%N)" | tee -a "$OUT/buckets.txt"
             done ;;
    memory) logged memory.log python3 benchmarks/bench_fitness.py --object box --height 15 \
              --engines mjx --short --pops ${MEM_POPS:-16384 32768} --repeats 1 ;;
  esac
done
