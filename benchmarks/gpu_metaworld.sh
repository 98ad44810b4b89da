#!/usr/bin/env bash
# MetaWorld on the GPU machine: its CPU cores simulate (one worker process each), the GPU runs the
# policy. One phase per device call (each fits a 10-minute call; a warm machine keeps WORK):
#   train       the bundled MetaWorld policies on the GPU: metaworld_mt10 (STEPS, default 8000, at BATCH,
#               default 512, on EPISODES successful demonstrations a task, default 500) and, from the
#               same data and recipe, BID's weak policy (the same run stopped at 5 % of its steps,
#               beside it) and, once it is exported, its MoH and AdaHorizon variants (at once; BASELINES=0
#               skips the three) into WORK/checkpoints/<name>/ with training.json.
#   table       the MT10 main table (benchmarks/metaworld_table.py, EVAL_EPISODES a cell, default
#               100) with WORK's policy if trained here, else the bundled one; skips finished tasks.
#   throughput  benchmarks/metaworld_throughput.py at 1, 2, 4, … workers (the machine to itself).
# Usage, from the repository root with the wheels carried in .whl_mw/ (python 3.12: metaworld 3.1.1,
# mujoco 3.3.0, gymnasium, farama-notifications, cloudpickle, glfw, pyopengl):
#     bash benchmarks/gpu_metaworld.sh PHASE OUT [SECONDS]
# or, for training (the way to train: collecting here is no faster than on a 2-core CPU and eats the
# call; on an H100 machine, 16 workers, 2026-12-24, 3 of the 10 tasks in 525 s), with the datasets
# carried instead of the wheels (`a3 collect --task mt10 --episodes 500 --workers 2 --out
# runs/metaworld/data` in the MetaWorld environment: 16 MB, about 1.5 minutes a task on 2 cores; no
# MetaWorld needed on the GPU machine then):
#     DATA=runs/metaworld/data bash benchmarks/gpu_metaworld.sh train OUT [SECONDS]
# Results are packed into OUT/metaworld_results.tgz, each trained policy into OUT/policy_<name>.tgz.
PHASE=${1:?usage: gpu_metaworld.sh train|table|throughput OUT [SECONDS]}
OUT=${2:?usage: gpu_metaworld.sh train|table|throughput OUT [SECONDS]}
END=$((SECONDS + ${3:-560}))
WORK=/tmp/a3_metaworld
mkdir -p "$WORK/logs"
set -e
export PYTHONPATH="$PWD" PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
if [ -d .whl_mw ]; then
  python3 -m pip install -q --no-index --no-deps --no-cache-dir --target /tmp/mwsite .whl_mw/*.whl
  # The simulator workers run `python -I`, which ignores PYTHONPATH: a .pth file in site-packages
  # makes the wheels visible to them (this machine has no other MuJoCo).
  echo /tmp/mwsite > "$(python3 -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/a3_metaworld.pth"
  python3 -c "import metaworld, mujoco, jax; print('mujoco', mujoco.__version__, jax.devices())"
fi
set +e
CORES=$(nproc)
left() { echo $(( END - 15 - SECONDS > 1 ? END - 15 - SECONDS : 1 )); }
pack() {
  tar -czf "$OUT/metaworld_results.tgz" -C "$WORK" --exclude=./checkpoints --exclude=./train .
  for dir in "$WORK"/checkpoints/*/; do
    name=$(basename "$dir")
    [ -f "$dir/training.json" ] && tar -czf "$OUT/policy_$name.tgz" -C "$WORK/checkpoints" "$name"
  done
  return 0
}
POLICY=metaworld_mt10
[ -f "$WORK/checkpoints/metaworld_mt10/training.json" ] && POLICY="$WORK/checkpoints/metaworld_mt10"
case "$PHASE" in
train)
  # DATA=DIR: train on datasets collected elsewhere (DIR/<name>/, e.g. runs/metaworld/data carried
  # from the machine that collected them): no MetaWorld needed here, so no wheels either.
  if [ -z "${DATA:-}" ]; then
    DATA=$WORK/train/data
    timeout "$(left)" python3 -m a3_jax.cli collect --task mt10 --episodes "${EPISODES:-500}" --workers "$CORES" \
      --envs $((2 * CORES)) --no-progress --out "$DATA" > "$WORK/logs/collect.log" 2>&1 || { tail "$WORK/logs/collect.log"; exit 1; }
  fi
  STEPS=${STEPS:-8000}
  train() {  # train NAME ARGS...: one train_metaworld.py run on DATA into WORK/checkpoints/NAME
    local name=$1; shift
    timeout "$(left)" python3 benchmarks/train_metaworld.py --data-root "$DATA" --work "$WORK/train" --name "$name" \
      --bundle-root "$WORK/checkpoints" --no-progress "$@" > "$WORK/logs/train_$name.log" 2>&1
  }
  sizes="--steps $STEPS --batch-size ${BATCH:-512}"
  train metaworld_mt10 $sizes &
  [ "${BASELINES:-1}" = 1 ] && train metaworld_mt10_weak $sizes --until-step $(( (STEPS / 20 + 99) / 100 * 100 )) &
  wait
  pack
  if [ "${BASELINES:-1}" = 1 ] && [ -f "$WORK/checkpoints/metaworld_mt10/training.json" ]; then
    for kind in moh adahorizon; do  # the reference's recipe and data (its training.json), one option changed
      train "metaworld_mt10_$kind" --baseline "$kind" --reference "$WORK/checkpoints/metaworld_mt10" &
    done
    wait
  fi
  tail -n 2 "$WORK"/logs/train_*.log ;;
table)
  timeout "$(left)" python3 benchmarks/metaworld_table.py --episodes "${EVAL_EPISODES:-100}" --workers "$CORES" \
    --policy "$POLICY" --out "$WORK/table" > "$WORK/logs/table.log" 2>&1
  tail -30 "$WORK/logs/table.log" ;;
throughput)
  timeout "$(left)" python3 benchmarks/metaworld_throughput.py --envs 64 --steps 100 --policy "$POLICY" \
    --out "$WORK/throughput/throughput.json" > "$WORK/logs/throughput.log" 2>&1
  tail -20 "$WORK/logs/throughput.log" ;;
esac
pack
