#!/usr/bin/env bash
# `commit` and a plain sample of a bundled policy on this CPU, one process per XLA setting (XLA reads
# its flags once per process), each with the lax.scan and the unrolled Euler loops:
#   default        the flags `a3` sets on jaxlib 0.10 (a3_jax.set_cpu_flags: fusion emitters and the
#                  concurrency-optimised scheduler off)
#   xla-defaults   XLA's own defaults (both of those on)
#   one-thread     the default flags and Eigen single-threaded (--xla_cpu_multi_thread_eigen=false)
#   bfloat16       the default flags, the policy computing in bf16 from the same weights
#   xnnpack        the default flags and XNNPACK for XLA's dots (--xla_cpu_use_xnnpack, dot fusions)
#   onednn         the default flags and oneDNN (--xla_cpu_use_onednn; its dot fusions fail to compile here)
#   fast-math      the default flags and LLVM fast math (--xla_cpu_enable_fast_math)
#   two-devices    the default flags, each decision unsplit and split over two host devices
#                  (A3Config.devices=2, a3_jax.spread: both cores on one decision), side by side
#   two-devices-one-thread  the same with Eigen single-threaded (one thread a device, no oversubscription)
# Usage, from the repository root:  bash benchmarks/cpu_latency.sh [POLICY] [REPEATS] [OUT_DIR] [SETTINGS]
# (default pick_place, `a3 demo`'s task; 100 timed calls after 2 warm-up calls; one JSON a setting;
# SETTINGS, e.g. "default two-devices": only those, default all).
set -euo pipefail
POLICY=${1:-pick_place}
REPEATS=${2:-100}
OUT=${3:-benchmarks/results/perf_cpu_latency}
ONLY=${4:-}
mkdir -p "$OUT"
run() {  # NAME XLA_FLAGS [extra arguments of commit_latency.py]
  local name=$1 flags=$2
  shift 2
  [ -n "$ONLY" ] && [[ " $ONLY " != *" $name "* ]] && return 0
  echo "== $name (load $(cut -d' ' -f1 /proc/loadavg))"
  PYTHONPATH=".${PYTHONPATH:+:$PYTHONPATH}" XLA_FLAGS="$flags" JAX_PLATFORMS=cpu python benchmarks/commit_latency.py --policy "$POLICY" --samples 8 \
    --repeats "$REPEATS" --unroll 0,1 --out "$OUT/$name.json" "$@"
}
run default ""
run xla-defaults "--xla_cpu_use_fusion_emitters=true --xla_cpu_enable_concurrency_optimized_scheduler=true"
run one-thread "--xla_cpu_multi_thread_eigen=false"
run bfloat16 "" --dtype bfloat16
run xnnpack "--xla_cpu_use_xnnpack=true --xla_cpu_experimental_xnn_fusion_type=LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT"
run onednn "--xla_cpu_use_onednn=true"
run fast-math "--xla_cpu_enable_fast_math=true"
run two-devices "" --devices 1,2
run two-devices-one-thread "--xla_cpu_multi_thread_eigen=false" --devices 1,2
