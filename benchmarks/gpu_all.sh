#!/usr/bin/env bash
# The README's GPU results, one phase per device call (each fits a 10-minute call):
#   tables      the main table at 1000 episodes per cell (one process per task, in parallel: it is
#               compile-bound); no timing, so sharing the device is fine.
#   throughput  timed, the device to itself: env throughput of pick_place at batch 1 … 32768, then
#               eval throughput with the policy in the loop at 8192 and 32768 (EVAL_STRATEGIES, default
#               fixed:1,fixed:H,a3; e.g. add a3:num_steps=5:verify_steps=3, the cheaper A³).
#   loop        timed: eval throughput at 1024, 8192, 32768 (EVAL_STRATEGIES, default with the cheaper
#               A³) with peak memory, then the CLI's start-up (benchmarks/startup.py) on the GPU.
#   scale       timed: env throughput of the other nominal tasks at batch 1 … 32768.
#   sweep       the retrained policies: the fixed grid and A³ variants, every task, 1000 episodes
#               (results already in the work folder are skipped, so a warm machine resumes).
#   paper       train, then sweep, in one call (the grid and A³ first).
#   determinism whether two runs with one seed give the same episodes, with and without
#               --xla_gpu_deterministic_ops (four processes at once).
#   ablation    the released options of the authors' code, one at a time, on push and stack (1000 episodes).
#   baselines   every commitment rule (BASELINE_SPECS) on every task at 1000 episodes beside the main
#               table's grid and A³ (benchmarks/baselines.py builds baselines.md), after A³ at wider δ,
#               with the paper's W4A4 verifier and with fewer steps (SWEEP_SPECS).
#   perturbed   the fixed grid, A³ and the baselines under each observation perturbation (noise, mask,
#               stale) and unperturbed on the nominal tasks, 1000 episodes (baselines_P.md per
#               perturbation, robustness.md side by side).
#   perf        timed, the device to itself: a3_jax's decision under its compile variants (with and
#               without bfloat16-stored weights, command buffers, dynamic-slice fusion), the card's
#               rates and a kernel profile (benchmarks/perf.py), large preset, H = 10, 20, 50, K = 8.
#   latency     timed, the device to itself: each (policy, method) pair's decision latency at batch 1 of
#               the baselines table (BASELINE_SPECS on the nominal tasks' policies, benchmarks/decision_latency.py),
#               for baselines.py's inference column (decision_latency.json; copy it beside the tables).
#   fused       timed, the device to itself: the fused Pallas blocks (ModelConfig.fused_blocks) against
#               the XLA ones: their error and the bundled push policy's decisions (fused_blocks.py check),
#               commit and the plain sample beside the straight-line XLA blocks under each kernel setting
#               at H = 10 and the fastest at H = 50 (fused_blocks.py time), then the kernel profile of
#               the fused decision at H = 10 (perf.py, perf_fused.json).
#   torch       timed: its PyTorch peer (benchmarks/torch_reference.py: eager, torch.compile, CUDA
#               graphs; needs torch on the machine), then perf.md joining both.
# The timed phases add to the results files (--merge: same device kept, another device starts a new
# file). A warm machine keeps the work folder between calls, so the files measured by an earlier call
# are kept; on a fresh machine the copies of benchmarks/results/ that travel with the checkout start
# it, so unpack each call's archive there before the next call if the machine may have gone back.
#   determinism_cost  timed, the device to itself: `commit` latency and eval throughput with default and
#               with deterministic GPU ops, one process after the other (benchmarks/determinism_cost.py).
#   delay       success against inference delay (benchmarks/delay.py): fixed:L, rtc:L and A³ at d = 0, 1,
#               2, 4 on the contact tasks and their dynamic variants, 1000 episodes, one process per
#               (task, d) at once; untimed; files already in the work folder are kept.
#   moh         push_moh trained here from the carried push demonstrations (runs/baselines/push/data),
#               then moh, A³ and fixed:5 on it at 1000 episodes (carry .whl and that folder; MOH_STEPS=N
#               overrides the recipe's steps, for a smoke run).
#   train       the bundled policies, one process per policy at once (each nominal task and `multi`):
#               EPISODES expert episodes (default 2000) a task, STEPS optimiser steps (default 30000; multi twice that) at
#               batch BATCH (default 512); the exported policies go to WORK/checkpoints/<name>/ with training.json.
# Usage, on the GPU machine from the repository root with the MuJoCo wheels carried in .whl/:
#     bash benchmarks/gpu_all.sh PHASE OUT [SECONDS]        (default 560 s)
# Results go to a work folder and are packed into OUT/gpu_results.tgz after every step (the device
# returns few files and refuses names with '+', which results files have); unpack it here and
# rebuild the tables with main_table.py --table-only / ablation.py --tasks "" --out DIR.
source benchmarks/gpu_env.sh
PHASE=${1:?usage: gpu_all.sh train|paper|tables|throughput|loop|scale|ablation|sweep|determinism|determinism_cost|baselines|perturbed|latency|perf|fused|torch|delay|moh OUT [SECONDS]}
OUT=${2:?usage: gpu_all.sh train|paper|tables|throughput|loop|scale|ablation|sweep|determinism|determinism_cost|baselines|perturbed|latency|perf|fused|torch|delay|moh OUT [SECONDS]}
END=$((SECONDS + ${3:-560}))
WORK=/tmp/a3_gpu_results
SIZES="1 8 64 512 4096 16384 32768"
mkdir -p "$WORK/logs"
left() { echo $(( ${1:-$END} - SECONDS > 1 ? ${1:-$END} - SECONDS : 1 )); }
pack() {  # the results in one archive, each finished policy in its own (returned files: 16 MiB at most)
  tar -czf "$OUT/gpu_results.tgz.part" -C "$WORK" --exclude=./checkpoints . && mv "$OUT/gpu_results.tgz.part" "$OUT/gpu_results.tgz"
  for dir in "$WORK"/checkpoints/*/; do
    name=$(basename "$dir")
    [ -f "$dir/training.json" ] && [ ! -f "$OUT/policy_$name.tgz" ] && tar -czf "$OUT/policy_$name.tgz" -C "$WORK/checkpoints" "$name"
  done
  return 0
}
wait_packing() { while [ -n "$(jobs -r)" ]; do sleep 20; pack; done; }  # until the background runs end
TASKS=${TASKS:-$(python3 -c "from a3_jax import envs; print(*envs.names())" 2>/dev/null | tail -n 1)}
NOMINAL=${NOMINAL:-$(python3 -c "from a3_jax import envs; print(*envs.nominal_names())" 2>/dev/null | tail -n 1)}
EVAL_EPISODES=${EVAL_EPISODES:-1000}
ablate() {  # ablate "TASK ..." SPECS DIR: one 1000-episode, untimed ablation.py process per task, at once
  for task in $1; do
    timeout "$(left $((END - 15)))" python3 benchmarks/ablation.py --tasks "$task" --episodes 1000 --no-timing \
      --specs "$2" --out "$WORK/$3" > "$WORK/logs/$3_$task.log" 2>&1 &
  done
  wait_packing
}

train_all() {  # the bundled policies, one process each, in the background (MULTI=0: no multi-task one); SINGLES: the single-task pids
  STEPS=${STEPS:-30000} EPISODES=${EPISODES:-2000} BATCH=${BATCH:-512} SINGLES=""
  for task in $NOMINAL; do
    timeout "$(left $((END - 20)))" python3 benchmarks/train_bundled.py --tasks "$task" --no-multi --no-progress \
      --episodes "$EPISODES" --steps "$STEPS" --batch-size "$BATCH" --work /tmp/a3_train/$task \
      --bundle-root "$WORK/checkpoints" > "$WORK/logs/train_$task.log" 2>&1 &
    SINGLES="$SINGLES $!"
  done
  [ "${MULTI:-1}" = 0 ] && return
  timeout "$(left $((END - 20)))" python3 benchmarks/train_bundled.py --tasks pick_place,stack,peg_insert --no-single \
    --no-progress --episodes "$EPISODES" --steps "$STEPS" --multi-steps $((2 * STEPS)) --batch-size "$BATCH" \
    --work /tmp/a3_train/multi --bundle-root "$WORK/checkpoints" > "$WORK/logs/train_multi.log" 2>&1 &
}
evaluate_wave() {  # evaluate_wave "TASK ..." "SPEC ..." [DIR] [PERTURB] [POLICY]: EVAL_EPISODES (1000) episodes into WORK/DIR (sweep), one process per task and spec (A,B,…: one process for the group), on the task's policy or POLICY, skipping done ones
  local dir=${3:-sweep} perturb=${4:-} policy=${5:-} part="" spec
  [ -n "$perturb" ] && part="${perturb//[^A-Za-z0-9_.+-]/-}__"
  for task in $1; do
    for spec in $2; do
      local group=${spec//,/+}
      local name="${task}__$part${group//[^A-Za-z0-9_.+-]/-}"
      [ -f "$WORK/$dir/$name.json" ] && continue
      timeout "$(left $((END - 15)))" python3 -m a3_jax.cli eval --task "$task" ${policy:+--policy "$policy"} --strategy "$spec" \
        --episodes "$EVAL_EPISODES" ${perturb:+--perturb "$perturb"} --no-timing --out "$WORK/$dir" \
        > "$WORK/logs/${dir//\//_}_$name.log" 2>&1 &
    done
  done
}
NOMINAL_SPECS="a3:inpainting=guided a3:mode_scale=decision a3-released"
BASELINE_SPECS=${BASELINE_SPECS:-"ensemble autohorizon bid:weak=none a3:checks=invariance a3:cluster_method=none a3:consensus=mahalanobis a3:suffix_rounds=1 a3-released"}

case "$PHASE" in
train)
  export XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_PYTHON_CLIENT_MEM_FRACTION=0.12
  train_all
  wait_packing
  grep -h "val loss" "$WORK"/logs/train_*.log ;;
paper)
  # train (STEPS default 12000 here), then, as soon as the single-task policies are exported, the
  # main table's runs (grid and A³ on every task), then the paper-literal A³ and the nominal variants.
  export XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_PYTHON_CLIENT_MEM_FRACTION=0.05
  STEPS=${STEPS:-12000}
  train_all
  for pid in $SINGLES; do while kill -0 "$pid" 2>/dev/null; do sleep 10; pack; done; done
  grep -h "val loss" "$WORK"/logs/train_*.log
  cp -r "$WORK/checkpoints/." a3_jax/checkpoints/
  # Waves, most needed first (each waits for the one before, so something finishes in time): the
  # nominal tasks' main table, then the dynamic variants' and the paper-literal A³, then the variants.
  evaluate_wave "$NOMINAL" "fixed-grid a3"
  while [ "$(jobs -r | wc -l)" -gt "$([ "${MULTI:-1}" = 0 ] && echo 0 || echo 1)" ]; do sleep 10; pack; done
  evaluate_wave "$TASKS" "fixed-grid a3"
  evaluate_wave "$NOMINAL" "a3-paper"
  while [ "$(jobs -r | wc -l)" -gt "$([ "${MULTI:-1}" = 0 ] && echo 0 || echo 1)" ]; do sleep 10; pack; done
  evaluate_wave "$NOMINAL" "$NOMINAL_SPECS"
  wait_packing
  ls "$WORK/sweep" | wc -l ;;
tables)
  export XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_PYTHON_CLIENT_MEM_FRACTION=0.07
  for task in $TASKS; do
    timeout "$(left $((END - 15)))" python3 benchmarks/main_table.py --episodes 1000 --no-timing --tasks "$task" \
      --out "$WORK/main_table" > "$WORK/logs/main_table_$task.log" 2>&1 &
  done
  wait_packing
  grep -h "^[a-z_]*: [0-9]* s$" "$WORK"/logs/*.log ;;
throughput)
  cp -n benchmarks/results/env_throughput.json benchmarks/results/eval_throughput.json "$WORK/" 2>/dev/null
  timeout "$(left $((END - 360)))" python3 benchmarks/env_throughput.py --tasks pick_place --repeats 5 \
    --batch-sizes $SIZES --cpu-steps 200 --merge --out "$WORK/env_throughput.json"
  pack
  timeout "$(left $((END - 10)))" python3 benchmarks/eval_throughput.py --batch-sizes 8192,32768 --merge \
    ${EVAL_STRATEGIES:+--strategies "$EVAL_STRATEGIES"} --out "$WORK/eval_throughput.json" ;;
loop)
  # Timed, the device to itself: eval throughput of pick_place with the policy in the loop at 1024,
  # 8192 and 32768 environments (EVAL_STRATEGIES, default fixed:1, fixed:H, A³ and the cheaper A³),
  # peak memory per 1000 environments included; then the CLI's start-up on this machine (startup.py:
  # the first `a3 eval` result with a cold and a warm compilation cache).
  timeout "$(left $((END - 150)))" python3 benchmarks/eval_throughput.py --batch-sizes 1024,8192,32768 --no-progress \
    --strategies "${EVAL_STRATEGIES:-fixed:1,fixed:10,a3,a3:num_steps=5:verify_steps=3}" --out "$WORK/eval_throughput_loop.json"
  pack
  timeout "$(left $((END - 10)))" python3 benchmarks/startup.py --source now=. --repeats 3 --platform cuda \
    --eval "--task pick_place --strategy a3 --episodes 1000" --out "$WORK/startup_gpu.json" ;;
scale)
  cp -n benchmarks/results/env_throughput.json "$WORK/" 2>/dev/null
  timeout "$(left $((END - 10)))" python3 benchmarks/env_throughput.py --tasks push stack peg_insert reach \
    --batch-sizes $SIZES --repeats 5 --cpu-steps 200 --merge --out "$WORK/env_throughput.json" ;;
ablation)
  export XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_PYTHON_CLIENT_MEM_FRACTION=0.3
  ablate "push stack" a3,a3-released,a3:consensus=mahalanobis,a3:verification=released,a3:bonus_action=true \
    ablation_released ;;
sweep)
  # The retrained policies (this machine's train phase, when it ran here) against the fixed grid,
  # 1000 episodes, one process per task and strategy: every task gets the grid, A³'s default and
  # the paper-literal A³; nominal tasks also guided verification, the decision's own mode scale and
  # the released code. Each results file is TASK__SPEC.json (main_table.py --table-only joins them).
  if [ -d "$WORK/checkpoints" ]; then cp -r "$WORK/checkpoints/." a3_jax/checkpoints/; fi
  export XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_PYTHON_CLIENT_MEM_FRACTION=0.05
  evaluate_wave "$TASKS" "fixed-grid a3 a3-paper"
  evaluate_wave "$NOMINAL" "$NOMINAL_SPECS"
  wait_packing
  ls "$WORK/sweep" | wc -l ;;
baselines)
  # Every method on the main table's episodes (untimed, one process per task and method at once), beside
  # its fixed grid and A³ (same seed, same episodes: copied from benchmarks/results/main_table_gpu/);
  # first A³ at two wider thresholds, with the W4A4 verifier (issue #13's open question) and the two
  # cheaper A³ of benchmarks/results/agreement_cpu/ into the sweep (SWEEP_SPECS="" skips them), then
  # the nominal tasks, then the dynamic ones (TASKS="$NOMINAL"
  # … skips those: files already made are not made again).
  mkdir -p "$WORK/baselines"
  cp -n benchmarks/results/main_table_gpu/*__{fixed-grid,a3,a3-released}.json "$WORK/baselines/"  # the sweep ran a3-released
  cp -n benchmarks/results/baselines_gpu/*__*.json "$WORK/baselines/"  # cells measured before: not again
  export XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_PYTHON_CLIENT_MEM_FRACTION=0.03
  evaluate_wave "$NOMINAL" "${SWEEP_SPECS-a3:delta_scale=1.5 a3:delta_scale=2 a3:verifier_bits=4 a3:verify_steps=3 a3:num_steps=5:verify_steps=3}"
  evaluate_wave push "bid:weak=push_weak" baselines
  evaluate_wave "$NOMINAL" "$BASELINE_SPECS" baselines
  while [ "$(jobs -r | wc -l)" -gt 8 ]; do sleep 10; pack; done
  evaluate_wave "$TASKS" "$BASELINE_SPECS" baselines
  wait_packing
  python3 benchmarks/baselines.py --out "$WORK/baselines" --specs "a3,${BASELINE_SPECS// /,}" > /dev/null
  ls "$WORK/baselines" | wc -l ;;
perturbed)
  # The methods under each observation perturbation (PERTURBS, default "noise:0.005 stale:2 mask:0.1"):
  # PERTURB_SPECS (the fixed grid, A³ and the baselines that need no model of their own) on
  # PERTURB_TASKS (default the nominal tasks), 1000 episodes, untimed, one process per (perturbation,
  # task, method), about PERTURB_JOBS (default 30) at once, and the same methods unperturbed (copied
  # from main_table_gpu/ and baselines_gpu/: the same seed, so the same episodes; what is missing is
  # run); then benchmarks/baselines.py --perturb none,P,…: baselines_P.md per perturbation and
  # robustness.md. The cells of perturbed_gpu/ start the work folder, so a fresh machine runs only the
  # new ones (e.g. PERTURB_TASKS="$TASKS" or more PERTURB_SPECS: the ablation rows, a3:max_horizon=5,
  # whose unperturbed cells come from cap_gpu/).
  mkdir -p "$WORK/perturbed"
  cp -n benchmarks/results/main_table_gpu/*__{fixed-grid,a3}.json benchmarks/results/perturbed_gpu/*__*.json "$WORK/perturbed/"
  cp -rn benchmarks/results/perturbed_gpu/*_policy "$WORK/perturbed/" 2>/dev/null
  PERTURB_SPECS=${PERTURB_SPECS:-"fixed-grid a3 ensemble autohorizon bid:weak=none a3:checks=invariance"}
  PERTURB_TASKS=${PERTURB_TASKS:-$NOMINAL}
  for task in $PERTURB_TASKS; do
    for spec in $PERTURB_SPECS; do
      cp -n benchmarks/results/{baselines_gpu,cap_gpu}/"${task}__${spec//[^A-Za-z0-9_.+-]/-}.json" "$WORK/perturbed/" 2>/dev/null
    done
  done
  export XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_PYTHON_CLIENT_MEM_FRACTION=0.02
  PERTURBS=${PERTURBS:-"noise:0.005 stale:2 mask:0.1"}
  # The rules with models of their own on push, first (PERTURB_OWN=0 skips them): BID with its weak
  # checkpoint, and MoH and AdaHorizon each on its model beside A³ and fixed:5 on that model, one
  # process each into perturbed/<kind>_policy/ (benchmarks/paired.py --perturb P pairs them).
  if [ "${PERTURB_OWN:-1}" = 1 ]; then
    cp -n benchmarks/results/baselines_gpu/push__bid-weak-push_weak.json "$WORK/perturbed/"
    for perturb in $PERTURBS; do
      evaluate_wave push "bid:weak=push_weak" perturbed "$perturb"
      for kind in moh adahorizon; do
        evaluate_wave push "$kind,a3,fixed:5" "perturbed/${kind}_policy" "$perturb" "push_$kind"
      done
    done
  fi
  for perturb in $PERTURBS; do
    for task in $PERTURB_TASKS; do
      while [ "$(jobs -r | wc -l)" -gt "${PERTURB_JOBS:-30}" ]; do sleep 10; pack; done
      evaluate_wave "$task" "$PERTURB_SPECS" perturbed "$perturb"
    done
  done
  evaluate_wave "$PERTURB_TASKS" "$PERTURB_SPECS" perturbed
  wait_packing
  specs=$(echo "a3 $PERTURB_SPECS" | tr ' ' '\n' | grep -vx fixed-grid | awk '!seen[$0]++' | paste -sd,)  # A³ the reference
  python3 benchmarks/baselines.py --out "$WORK/perturbed" --perturb "none,${PERTURBS// /,}" --specs "$specs" \
    --tasks "${PERTURB_TASKS// /,}" > /dev/null
  ls "$WORK/perturbed" | wc -l ;;
latency)
  mkdir -p "$WORK/latency"
  cp -n benchmarks/results/baselines_gpu/*__*.json "$WORK/latency/"
  timeout "$(left $((END - 10)))" python3 benchmarks/decision_latency.py --out "$WORK/latency" \
    --specs "a3,${BASELINE_SPECS// /,}" --tasks "${NOMINAL// /,}" > "$WORK/logs/decision_latency.log" 2>&1
  tail -n 3 "$WORK/logs/decision_latency.log" ;;
perf)
  # a3_jax's compile variants under XLA's default flags (H = 10, then H = 20, 50 the two that matter),
  # then with command buffers that capture the loops too (CUDA graphs through XLA; H = 10), one
  # process per flag set; each step gets its share of the time (rows are written as measured).
  # unroll_both is left out: on an H200 its HLO passed XLA's 2 GB protobuf limit and never compiled.
  T=$((END - SECONDS))
  timeout "$(left $((END - T * 60 / 100)))" python3 benchmarks/perf.py measure --label default --merge --horizons 10 \
    --variants scan,unroll_depth_cast,unroll_depth_cast_cudnn,unroll_depth,cast --out "$WORK/perf.json" > "$WORK/logs/perf_default.log" 2>&1
  pack
  timeout "$(left $((END - T * 25 / 100)))" python3 benchmarks/perf.py measure --label default --merge --horizons 20,50 \
    --variants scan,unroll_depth_cast --out "$WORK/perf.json" >> "$WORK/logs/perf_default.log" 2>&1
  pack
  XLA_FLAGS="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL" timeout "$(left $((END - T * 12 / 100)))" \
    python3 benchmarks/perf.py measure --label graphs --merge --variants scan,unroll_depth_cast --horizons 10 \
    --out "$WORK/perf.json" > "$WORK/logs/perf_graphs.log" 2>&1
  pack
  # Whether XLA's dynamic-slice fusion lets the scanned blocks' gemms read their layer of the stacked
  # bfloat16 weights in place (the `cast` variant copies each slice: memcpy128, 1.5 ms a decision).
  XLA_FLAGS="--xla_gpu_enable_dynamic_slice_fusion=true" timeout "$(left $((END - 10)))" \
    python3 benchmarks/perf.py measure --label slice_fusion --merge --variants cast --horizons 10 \
    --out "$WORK/perf.json" > "$WORK/logs/perf_slice_fusion.log" 2>&1
  python3 benchmarks/perf.py report --out "$WORK/perf.json" > /dev/null
  tail -n 20 "$WORK"/logs/perf_*.log ;;
fused)
  timeout "$(left $((END - 460)))" python3 benchmarks/fused_blocks.py check --horizons 10 --decisions 100 \
    --out "$WORK/fused_check.json" > "$WORK/logs/fused_check.log" 2>&1
  pack
  timeout "$(left $((END - 90)))" python3 benchmarks/fused_blocks.py time --horizons ${PERF_HORIZONS:-10,50} \
    --out "$WORK/fused_time.json" > "$WORK/logs/fused_time.log" 2>&1
  pack
  timeout "$(left $((END - 10)))" python3 benchmarks/perf.py measure --label default --merge --horizons 10 \
    --variants fused_cast --out "$WORK/perf_fused.json" > "$WORK/logs/perf_fused.log" 2>&1
  pack
  tail -n 12 "$WORK"/logs/fused_*.log "$WORK/logs/perf_fused.log" ;;
torch)
  # The PyTorch peer (needs torch on the machine), then the report joining it to the perf phase's file.
  # TORCH_SCOPE=decision TORCH_MODES=… compiles the whole decision too (its inductor build had not
  # finished H = 10 after five minutes on an H200); the check runs apart (CHECK=0 skips it) and loads the
  # bundled push policy, so keep a3_jax/checkpoints/push in the checkout when slimming it for the carry.
  [ "${CHECK:-1}" = 1 ] && timeout "$(left $((END - 300)))" python3 benchmarks/torch_reference.py check \
    --check-count 20 > "$WORK/logs/perf_torch_check.log" 2>&1
  timeout "$(left $((END - 20)))" python3 benchmarks/torch_reference.py time --preset large --horizons ${PERF_HORIZONS:-10,50,20} \
    --check-count 0 --compile-scope "${TORCH_SCOPE:-velocity}" --modes "${TORCH_MODES:-torch_eager,torch_compile,torch_cudagraph}" \
    --out "$WORK/perf_torch_gpu" > "$WORK/logs/perf_torch.log" 2>&1
  [ -f "$WORK/perf.json" ] && python3 benchmarks/perf.py report --out "$WORK/perf.json" \
    --torch "$WORK/perf_torch_gpu.json" > /dev/null
  tail -n 20 "$WORK/logs/perf_torch.log" ;;
determinism)
  # Same seed, four runs of A³ on stack at once: two as is, two with deterministic GPU ops.
  export XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_PYTHON_CLIENT_MEM_FRACTION=0.2
  for mode in default deterministic; do
    flags=""; [ "$mode" = deterministic ] && flags="--xla_gpu_deterministic_ops=true"
    for run in 1 2; do
      XLA_FLAGS="$flags" timeout "$(left $((END - 15)))" python3 -m a3_jax.cli eval --task stack --strategy a3 \
        --episodes 1000 --no-timing --out "$WORK/determinism/${mode}_$run" > "$WORK/logs/determinism_${mode}_$run.log" 2>&1 &
    done
  done
  wait_packing
  for mode in default deterministic; do
    python3 benchmarks/reproducibility.py "$WORK/determinism/${mode}"_[12]/stack__a3.json --out "$WORK/determinism/$mode.json"
  done
  python3 benchmarks/reproducibility.py "$WORK"/determinism/{default,deterministic}_1/stack__a3.json ;;
determinism_cost)
  # Timed, the device to itself: the price of deterministic ops, one process at a time. Per mode:
  # `commit` of the stack policy at batch 1 (about a minute each), then eval throughput of fixed:5 and
  # a3 on stack at 1024 and 8192 environments (half the remaining time each); then
  # benchmarks/determinism_cost.py joins the two modes.
  cost() {  # cost MODE SCRIPT UNTIL ARGS...: one measurement under MODE's XLA_FLAGS
    local mode=$1 script=$2 until=$3 flags=""; shift 3
    [ "$mode" = deterministic ] && flags="--xla_gpu_deterministic_ops=true"
    mkdir -p "$WORK/determinism/cost_$mode"
    XLA_FLAGS="$flags" timeout "$(left "$until")" python3 "benchmarks/$script.py" "$@" \
      --out "$WORK/determinism/cost_$mode/$script.json" >> "$WORK/logs/cost_$mode.log" 2>&1
    pack
  }
  for mode in default deterministic; do
    cost "$mode" commit_latency $((SECONDS + 75)) --policy stack --samples 8 --unroll 0 --repeats 100
  done
  HALF=$(( (END - 20 - SECONDS) / 2 ))
  cost default eval_throughput $((SECONDS + HALF)) --task stack --strategies fixed:5,a3 --batch-sizes "${COST_SIZES:-1024,8192}" --no-progress
  cost deterministic eval_throughput $((END - 20)) --task stack --strategies fixed:5,a3 --batch-sizes "${COST_SIZES:-1024,8192}" --no-progress
  python3 benchmarks/determinism_cost.py --default "$WORK/determinism/cost_default" \
    --deterministic "$WORK/determinism/cost_deterministic" --out "$WORK/determinism/cost"
  pack
  tail -n 8 "$WORK"/logs/cost_*.log ;;
delay)
  # The cells already measured (benchmarks/results/delay_gpu/, 13 of 24 on 2026-12-24) start the work
  # folder, so a fresh machine runs only the missing ones (delay.py skips a finished (task, d)).
  # DELAY_A3 (default a3) is delay.py's --a3: e.g. DELAY_A3=a3,a3:max_horizon=5 adds the end-position
  # cap, every (task, d) then run anew with it (a file of other strategies is not a finished cell).
  mkdir -p "$WORK/delay"
  cp -n benchmarks/results/delay_gpu/*__*.json "$WORK/delay/" 2>/dev/null
  export XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_PYTHON_CLIENT_MEM_FRACTION=0.03
  for task in pick_place stack peg_insert pick_place_dynamic stack_dynamic peg_insert_dynamic; do
    for d in 0 1 2 4; do
      timeout "$(left $((END - 30)))" python3 benchmarks/delay.py --tasks "$task" --delays "$d" --episodes "$EVAL_EPISODES" \
        --a3 "${DELAY_A3:-a3}" --no-timing --out "$WORK/delay" > "$WORK/logs/delay_${task}_$d.log" 2>&1 &
    done
  done
  wait_packing
  python3 benchmarks/delay.py --tasks "" --out "$WORK/delay" > /dev/null
  ls "$WORK/delay" | wc -l ;;
moh)
  # push_moh on the GPU (train_baselines.py, push's recipe, from the push demonstrations carried in
  # runs/baselines/push/data), then moh, A³ and fixed:5 on it, 1000 episodes each (seed 0: the
  # baselines table's push episodes). The policy comes back as policy_push_moh.tgz.
  mkdir -p /tmp/a3_moh_work/push "$WORK/moh_policy"
  [ -d runs/baselines/push/data ] && [ ! -d /tmp/a3_moh_work/push/data ] && cp -r runs/baselines/push/data /tmp/a3_moh_work/push/
  export XLA_PYTHON_CLIENT_PREALLOCATE=false
  timeout "$(left $((END - 240)))" python3 benchmarks/train_baselines.py --task push --kinds moh --work /tmp/a3_moh_work ${MOH_STEPS:+--steps $MOH_STEPS} \
    --bundle-root "$WORK/checkpoints" --no-progress > "$WORK/logs/train_moh.log" 2>&1
  pack
  export XLA_PYTHON_CLIENT_MEM_FRACTION=0.25
  for spec in moh a3 fixed:5; do
    [ -f "$WORK/checkpoints/push_moh/training.json" ] || break
    timeout "$(left $((END - 15)))" python3 -m a3_jax.cli eval --task push --policy "$WORK/checkpoints/push_moh" \
      --strategy "$spec" --episodes "$EVAL_EPISODES" --no-timing --out "$WORK/moh_policy" > "$WORK/logs/moh_eval_${spec//:/-}.log" 2>&1 &
  done
  wait_packing
  tail -n 3 "$WORK"/logs/train_moh.log; ls "$WORK/moh_policy" ;;
*) echo "unknown phase $PHASE (train, paper, tables, throughput, loop, scale, ablation, sweep, determinism, determinism_cost, baselines, perturbed, latency, perf, torch, delay, moh)"; exit 2 ;;
esac
pack
echo "$PHASE done with $(left) s left"
