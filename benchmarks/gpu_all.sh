#!/usr/bin/env bash
# Every GPU result of the README in one device call, inside a deadline:
#   phase 1 (compile-bound, run in parallel): the main table at 1000 episodes per cell, one process
#     per task; the push/stack ablation; and, on the image's CPU, whether jax 0.11 still needs the
#     XLA:CPU flags (batched MJX at batch 512/1024 with none set);
#   phase 2 (timed, the device to itself, one benchmark at a time): env throughput (pick_place at
#     every batch size 1 … 32768, then the other nominal tasks), eval throughput with the policy in
#     the loop at 1024/8192/32768.
# Every benchmark rewrites its results after each row or task, so a cut run keeps what it measured.
# On the GPU machine, from the repository root with the MuJoCo wheels carried in .whl/:
#     bash benchmarks/gpu_all.sh OUT [SECONDS]        (default 570 s in all; phase 2 gets the last 230)
# Rebuild the tables here afterwards: main_table.py --table-only / ablation.py --tasks "" --out DIR.
source benchmarks/gpu_env.sh
OUT=${1:?usage: gpu_all.sh OUT [SECONDS]}
END=$((SECONDS + ${2:-570}))
PHASE1_END=$((END - 230))
mkdir -p "$OUT/logs"
left() { echo $(( $1 - SECONDS > 1 ? $1 - SECONDS : 1 )); }

echo "phase 1: $(left $PHASE1_END) s"
(
  export XLA_PYTHON_CLIENT_PREALLOCATE=false XLA_PYTHON_CLIENT_MEM_FRACTION=0.07
  for task in $(python3 -c "from a3_jax import envs; print(*envs.names())" 2>/dev/null | tail -n 1); do
    timeout "$(left $PHASE1_END)" python3 benchmarks/main_table.py --episodes 1000 --no-timing --tasks "$task" \
      --out "$OUT/main_table" > "$OUT/logs/main_table_$task.log" 2>&1 &
  done
  for task in push stack; do
    timeout "$(left $PHASE1_END)" python3 benchmarks/ablation.py --tasks "$task" --episodes 1000 --no-timing \
      --specs a3,a3:max_horizon=1,a3-released,a3:delta_scale=0.5,fixed:1 \
      --out "$OUT/ablation" > "$OUT/logs/ablation_$task.log" 2>&1 &
  done
  JAX_PLATFORMS=cpu timeout "$(left $PHASE1_END)" python3 benchmarks/env_throughput.py --tasks pick_place \
    --batch-sizes 512 1024 --steps 5 --repeats 1 --cpu-steps 0 --compile-workers 2 \
    --out "$OUT/env_throughput_cpu_jax011_noflags.json" > "$OUT/logs/cpu_noflags.log" 2>&1 &
  wait
)
tail -n 3 "$OUT"/logs/*.log

echo "phase 2: $(left $END) s"
timeout "$(left $((END - 170)))" python3 benchmarks/env_throughput.py --tasks pick_place --repeats 5 \
  --cpu-steps 200 --out "$OUT/env_throughput.json"
timeout "$(left $((END - 50)))" python3 benchmarks/eval_throughput.py --batch-sizes 1024,8192,32768 \
  --out "$OUT/eval_throughput.json"
timeout "$(left $END)" python3 benchmarks/env_throughput.py --tasks reach push stack peg_insert \
  --batch-sizes 1 16 256 4096 32768 --repeats 5 --cpu-steps 200 --merge --out "$OUT/env_throughput.json"
echo "done with $(left $END) s left"
