"""The A³ decision against its floor: compile variants, the card's rates, the floor, a kernel profile.

`measure` times, for K samples and each H, on the reference action expert with random weights
(`--preset large` on a GPU: 77 M parameters, bf16), one jitted `commit` and one plain sample (the
fixed-horizon baseline's call) under each compile variant: the Euler loops as `lax.scan` or
unrolled (`A3Config.unroll`) × the depth loop as `nn.scan` or unrolled (`ModelConfig.unroll_depth`).
Each row records the compile time, XLA's own cost analysis, the median latency over `--repeats`
calls after warm-up, the stage split (K samples, clustering, verification by difference) and, where
the profiler sees device kernels, kernels per decision and the device's busy fraction. It also
measures the card: the bf16 matrix rate, the memory bandwidth, and the cost of one kernel launched
from a loop and from straight-line code. XLA flags (command buffers / CUDA graphs) cannot change
inside a process: run `measure` once per flag set with a `--label`, `--merge`d into one file.

`report` joins that file (and `benchmarks/torch_reference.py time`'s, for the PyTorch peer) into a
markdown table with the floor: per dependent step, max(weight bytes / bandwidth, FLOPs / matrix
rate) summed over the decision's `num_steps + verify_steps` dependent steps and its encode, and the
launch-bound floor, those dependent steps × the smallest per-step time any variant reached.

    python benchmarks/perf.py measure --label default --out benchmarks/results/perf.json
    XLA_FLAGS=--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL python benchmarks/perf.py measure \\
        --label graphs --merge --out benchmarks/results/perf.json
    python benchmarks/perf.py report --out benchmarks/results/perf.json \\
        --torch benchmarks/results/perf_torch_gpu.json           # writes perf.md
"""

import argparse
import collections
import dataclasses
import glob
import gzip
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import a3_jax
import jax
import jax.numpy as jnp
import numpy as np

from a3_jax import A3Config, cluster, commit, models, normalization
from a3_jax.models import cost
from a3_jax.provenance import provenance
from a3_jax.sample import sample_chunks

VARIANTS = {"scan": (False, False, False, "einsum", False), "unroll_euler": (True, False, False, "einsum", False),
            "unroll_depth": (False, True, False, "einsum", False), "unroll_both": (True, True, False, "einsum", False),
            "cast": (False, False, True, "einsum", False), "unroll_depth_cast": (False, True, True, "einsum", False),
            "unroll_depth_cast_cudnn": (False, True, True, "cudnn", False),
            "fused_cast": (False, False, True, "einsum", True)}
"""Compile variants: name → (A3Config.unroll: the Euler loops, ModelConfig.unroll_depth, the weights
stored in the computation dtype by `models.compute_params`, ModelConfig.attention,
ModelConfig.fused_blocks: the blocks as Pallas kernels, `a3_jax.models.fused`)."""


def median_ms(fn, args_for, repeats: int, warmup: int = 3) -> float:
    """Median milliseconds of `fn(*args_for(i))`, each call synced, after `warmup` calls."""
    for i in range(warmup):
        jax.block_until_ready(fn(*args_for(i)))
    times = []
    for i in range(repeats):
        args = args_for(warmup + i)
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def compiled(fn, *args) -> tuple:
    """(compiled `jax.jit(fn)` for `args`, compile seconds, XLA's cost analysis {flops, bytes})."""
    start = time.perf_counter()
    program = jax.jit(fn).lower(*args).compile()
    seconds = time.perf_counter() - start
    cost = program.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else (cost or {})
    return program, seconds, {"flops": float(cost.get("flops", 0.0)),
                              "bytes": float(cost.get("bytes accessed", 0.0))}


def kernel_profile(fn, args_for, calls: int = 5) -> dict | None:
    """Device kernels per call and the device's busy time per call (ms), from a profiler trace of
    `calls` synced calls; None where the trace shows no device streams (the CPU)."""
    with tempfile.TemporaryDirectory() as logdir:
        with jax.profiler.trace(logdir, create_perfetto_trace=True):
            for i in range(calls):
                jax.block_until_ready(fn(*args_for(i)))
        files = glob.glob(f"{logdir}/**/*.trace.json.gz", recursive=True)
        if not files:
            return None
        with gzip.open(files[0]) as f:
            trace = json.load(f)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    devices = {e["pid"] for e in events if e.get("ph") == "M" and e.get("name") == "process_name"
               and "/device:GPU" in str(e.get("args", {}).get("name", ""))}
    streams = {(e["pid"], e["tid"]) for e in events if e.get("ph") == "M" and e.get("name") == "thread_name"
               and e.get("pid") in devices and str(e.get("args", {}).get("name", "")).startswith("Stream")}
    kernels = [e for e in events if e.get("ph") == "X" and (e.get("pid"), e.get("tid")) in streams]
    if not kernels:
        return None
    by_name = collections.Counter()
    for e in kernels:
        by_name[e["name"]] += float(e.get("dur", 0.0))
    return {"kernels_per_call": len(kernels) / calls,
            "device_busy_ms": sum(float(e.get("dur", 0.0)) for e in kernels) / calls / 1e3,
            "top_kernels_ms": {name: us / calls / 1e3 for name, us in by_name.most_common(6)}}


def card_rates(repeats: int) -> dict:
    """The device's bf16 matrix rate (TFLOP/s on an n³ product), its memory bandwidth (GB/s read +
    written by an elementwise pass over 1 GiB, or 64 MiB on a CPU), and one small kernel's cost (µs)
    launched 100 times from a `fori_loop` and from straight-line code."""
    gpu = jax.devices()[0].platform != "cpu"
    n = 8192 if gpu else 1024
    a = jax.random.normal(jax.random.key(0), (n, n), jnp.bfloat16)
    matmul_ms = median_ms(jax.jit(lambda x: x @ x), lambda i: (a,), repeats)
    words = (1 << 28) if gpu else (1 << 24)
    x = jnp.ones((words,), jnp.float32)
    copy_ms = median_ms(jax.jit(lambda v: v * 2.0), lambda i: (x,), repeats)
    small = jnp.ones((64, 64), jnp.float32)

    def chain(unroll):
        return jax.jit(lambda m: jax.lax.fori_loop(0, 100, lambda _, v: jnp.tanh(v @ m), m, unroll=unroll))

    loop_ms = median_ms(chain(1), lambda i: (small,), repeats)
    straight_ms = median_ms(chain(100), lambda i: (small,), repeats)
    return {"matmul_n": n, "matrix_tflops": 2 * n ** 3 / matmul_ms / 1e9,
            "bandwidth_gbs": 2 * 4 * words / copy_ms / 1e6,
            "kernel_in_loop_us": 10 * loop_ms, "kernel_straight_line_us": 10 * straight_ms}


def workload(config: models.ModelConfig, a3: A3Config) -> dict:
    """The decision's network work counted from the architecture (`a3_jax.models.cost.chunk_cost`:
    FLOPs of one chunk evaluation, the weight bytes a dependent step streams) and its dependent steps."""
    return {**cost.chunk_cost(config), "dependent_steps": a3.num_steps + a3.verify_steps,
            "nfe": a3.nfe(config.horizon), "sample_batch": a3.num_samples, "verify_batch": 2 * config.horizon}


def floor_ms(work: dict, rates: dict, num_steps: int, verify_steps: int) -> float:
    """Bandwidth/compute floor of one decision (ms): per dependent step the larger of streaming its
    weights and computing its batch of chunk evaluations, summed over sampling and verification."""
    def step(batch):
        flops = batch * work["block_flops"] + work["time_path_flops"]
        return max(work["step_weight_bytes"] / (rates["bandwidth_gbs"] * 1e6),
                   flops / (rates["matrix_tflops"] * 1e9))
    return num_steps * step(work["sample_batch"]) + verify_steps * step(work["verify_batch"])


def measure_variant(preset: str, horizon: int, k: int, variant: str, repeats: int, profile: bool) -> dict:
    """One row: compile, cost, latency and profile of `commit` and the plain sample for one variant."""
    unroll_euler, unroll_depth, cast, attention, fused_blocks = VARIANTS[variant]
    config = models.preset(preset, horizon=horizon, action_dim=7, obs_dim=32, num_tasks=1,
                           unroll_depth=unroll_depth, attention=attention, fused_blocks=fused_blocks)
    policy, params = models.make_policy(config), models.init_params(config, jax.random.key(0))
    if cast:
        params = models.compute_params(policy, params)
    a3 = A3Config(num_samples=k, unroll=unroll_euler)
    keys = jax.random.split(jax.random.key(1), repeats + 8)
    observations = [models.make_obs(jax.random.normal(kk, (config.obs_dim,))) for kk in keys]

    def samples(o, kk, count):
        ctx = policy.encode(params, o)
        return sample_chunks(lambda x, t: policy.velocity(params, ctx, x, t), kk, count, horizon,
                             config.action_dim, a3.num_steps, unroll_euler)

    def plain(o, kk):  # the fixed-horizon baseline's call: encode, one chunk, denormalised
        return normalization(policy, params).denormalize(samples(o, kk, 1)[0])

    programs = {"commit": lambda o, kk: commit(params, o, kk, policy=policy, config=a3), "plain": plain,
                "k_samples": lambda o, kk: samples(o, kk, k)}
    row = {"variant": variant, "unroll_euler": unroll_euler, "unroll_depth": unroll_depth,
           "cast_weights": cast, "attention": attention, "fused_blocks": fused_blocks, "preset": preset,
           "dtype": config.dtype, "horizon": horizon, "num_samples": k, "num_steps": a3.num_steps,
           "verify_steps": a3.verify_steps, "repeats": repeats, "parameters": models.num_parameters(params),
           **{f"work_{key}": value for key, value in workload(config, a3).items()}}
    args_for = lambda i: (observations[i], keys[i])  # noqa: E731
    for name, fn in programs.items():
        program, seconds, cost = compiled(fn, *args_for(0))
        row[f"{name}_compile_s"], row[f"{name}_xla_flops"], row[f"{name}_xla_bytes"] = seconds, cost["flops"], cost["bytes"]
        row[f"{name}_ms"] = median_ms(program, args_for, repeats)
        if profile and name != "k_samples":
            found = kernel_profile(program, args_for)
            if found:
                row.update({f"{name}_{key}": value for key, value in found.items()})
    states = jax.random.normal(keys[0], (k, horizon, config.action_dim - 1))
    consensus = jax.jit(lambda s: cluster.mode_consensus(s, window=a3.window, threshold=a3.cluster_threshold,
                                                         temperature=a3.temperature))
    row["cluster_ms"] = median_ms(consensus, lambda i: (states,), repeats)
    row["verify_ms_estimate"] = max(0.0, row["commit_ms"] - row["k_samples_ms"] - row["cluster_ms"])
    row["commit_over_plain"] = row["commit_ms"] / row["plain_ms"]
    return row


def run_measure(args) -> None:
    out = Path(args.out)
    result = {"meta": None, "card": {}, "rows": []}
    if args.merge and out.exists():
        result = json.loads(out.read_text())
    preset = args.preset or ("large" if jax.devices()[0].platform != "cpu" else "small")
    meta = provenance(preset=preset)
    if result["meta"] and result["meta"].get("device") != meta["device"]:
        raise SystemExit(f"{out} holds {result['meta']['device']}'s numbers; this is {meta['device']}: "
                         "write another file")
    result["meta"] = result["meta"] or meta
    result["card"][args.label] = {**card_rates(args.repeats), "xla_flags": meta["xla_flags"]}
    print(f"[{args.label}] card: " + ", ".join(f"{k} {v:.3g}" for k, v in result["card"][args.label].items()
                                               if isinstance(v, float)), flush=True)
    horizons, variants = [int(h) for h in args.horizons.split(",")], args.variants.split(",")
    remeasured = {(args.label, h, v) for h in horizons for v in variants}
    for name in ("rows", "failures"):  # remeasured rows and failures go
        result[name] = [r for r in result.get(name, []) if (r["label"], r["horizon"], r["variant"]) not in remeasured]
    for horizon in horizons:
        for variant in variants:
            try:
                row = {"label": args.label, **measure_variant(preset, horizon, args.samples, variant, args.repeats,
                                                              not args.no_profile)}
            except Exception as error:  # a variant this backend cannot build: recorded, the others go on
                message = f"{type(error).__name__}: {error}".splitlines()[0][:300]
                result["failures"].append({"label": args.label, "horizon": horizon, "variant": variant,
                                           "error": message})
                print(f"[{args.label}] H={horizon} {variant}: failed: {message}", flush=True)
            else:
                result["rows"].append(row)
                print(f"[{args.label}] H={horizon} {variant}: commit {row['commit_ms']:.2f} ms, plain "
                      f"{row['plain_ms']:.2f} ms, ratio {row['commit_over_plain']:.2f}, compile "
                      f"{row['commit_compile_s']:.1f} s, kernels {row.get('commit_kernels_per_call', '-')}",
                      flush=True)
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(result, indent=1))


def report(result: dict, torch_result: dict | None) -> str:
    """The markdown report: per H, every (label, variant) row, the PyTorch peer, the floors, ratios."""
    meta, rows = result["meta"], result["rows"]
    card = next(iter(result["card"].values()))
    lines = ["# The A³ decision against its floor", "",
             f"Device: {meta['device']}; jax {meta['jax']}; preset `{meta['preset']}` "
             f"({rows[0]['parameters'] / 1e6:.1f} M parameters, {rows[0]['dtype']}), K = {rows[0]['num_samples']}, "
             f"{rows[0]['num_steps']} sampling and {rows[0]['verify_steps']} verification steps; medians of "
             f"{rows[0]['repeats']} calls after warm-up; {meta['date']}.", "",
             "Card, measured: " + "; ".join(
                 f"`{label}`: bf16 matmul {c['matrix_tflops']:.0f} TFLOP/s, bandwidth {c['bandwidth_gbs']:.0f} GB/s, "
                 f"a small kernel {c['kernel_in_loop_us']:.1f} µs in a loop / {c['kernel_straight_line_us']:.1f} µs "
                 f"in straight-line code (XLA_FLAGS `{c['xla_flags'] or 'none'}`)"
                 for label, c in result["card"].items()), ""]
    torch_rows = {r["horizon"]: r for r in (torch_result or {}).get("rows", [])}
    for horizon in sorted({r["horizon"] for r in rows} | set(torch_rows)):
        at_h = [r for r in rows if r["horizon"] == horizon]
        torch_row = torch_rows.get(horizon, {})
        lines += [f"## H = {horizon}", ""]
        best = None
        if at_h:
            best_step = min(r["plain_ms"] / r["num_steps"] for r in at_h)
            work = {key[5:]: value for key, value in at_h[0].items() if key.startswith("work_")}
            floor = floor_ms(work, card, at_h[0]["num_steps"], at_h[0]["verify_steps"])
            launch_floor = work["dependent_steps"] * best_step
            best = min(at_h, key=lambda r: r["commit_ms"])
            lines += [f"NFE {work['nfe']}, {work['dependent_steps']} dependent steps, "
                      f"{work['nfe'] * work['chunk_flops'] / 1e9:.0f} GFLOP a decision.", "",
                      "| XLA flags | loops | commit ms | plain ms | commit / plain | verify ms | compile s "
                      "| kernels / decision | device busy |", "|---|---|---|---|---|---|---|---|---|"]
            for r in at_h:
                busy = (f"{r['commit_device_busy_ms'] / r['commit_ms']:.0%}" if "commit_device_busy_ms" in r else "–")
                kernels = f"{r['commit_kernels_per_call']:.0f}" if "commit_kernels_per_call" in r else "–"
                lines.append(f"| {r['label']} | {r['variant']} | {r['commit_ms']:.2f} | {r['plain_ms']:.2f} | "
                             f"{r['commit_over_plain']:.2f} | {r['verify_ms_estimate']:.2f} | "
                             f"{r['commit_compile_s']:.1f} | {kernels} | {busy} |")
            lines += ["", f"- Floor (bandwidth/compute): {floor:.2f} ms; launch-bound floor "
                      f"({work['dependent_steps']} steps × {best_step:.3f} ms, the fastest plain step): "
                      f"{launch_floor:.2f} ms. Best a3_jax `commit` ({best['label']}, {best['variant']}): "
                      f"{best['commit_ms']:.2f} ms = {best['commit_ms'] / floor:.1f}× the floor, "
                      f"{best['commit_ms'] / launch_floor:.2f}× the launch-bound floor, "
                      f"{best['commit_over_plain']:.2f}× its plain sample."]
        timed = {key[:-3]: value for key, value in torch_row.items()  # the PyTorch modes the peer timed
                 if key.startswith("torch_") and key.endswith("_ms")}
        if timed:
            peer = min(timed, key=timed.get)
            ours = torch_row["jax_commit_ms"]
            line = ("- PyTorch peer (same weights and decision, `torch_reference.py`, its own process): "
                    + ", ".join(f"{m[6:]} {v:.2f} ms" for m, v in timed.items())
                    + f"; in that run a3_jax's default `commit` took {ours:.2f} ms: "
                    f"{timed.get('torch_eager', float('nan')) / ours:.1f}× faster than eager, "
                    f"{timed[peer] / ours:.2f}× the speed of the best PyTorch variant ({peer[6:]})")
            if "jax_commit_tuned_ms" in torch_row:
                straight = torch_row["jax_commit_tuned_ms"]
                line += (f"; tuned (straight-line blocks, bfloat16 weights) {straight:.2f} ms, "
                         f"{timed[peer] / straight:.2f}× the best PyTorch variant")
            if "jax_commit_fused_ms" in torch_row:
                kernels = torch_row["jax_commit_fused_ms"]
                line += (f"; with the fused Pallas blocks (bfloat16 weights) {kernels:.2f} ms, "
                         f"{timed[peer] / kernels:.2f}× the best PyTorch variant")
            if best:
                line += (f"; the best variant above ({best['variant']}, {best['commit_ms']:.2f} ms, another "
                         f"process) would be {timed[peer] / best['commit_ms']:.2f}×")
            lines.append(line + ".")
        if best and "commit_top_kernels_ms" in best:
            lines.append("- Where the best variant's device time goes (ms a decision): " + ", ".join(
                f"`{name[:48]}` {ms:.3f}" for name, ms in best["commit_top_kernels_ms"].items()) + ".")
        for failure in (f for f in result.get("failures", []) if f["horizon"] == horizon):
            lines.append(f"- Did not run: {failure['variant']} ({failure['label']}): {failure['error']}")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=("measure", "report"))
    parser.add_argument("--out", default="benchmarks/results/perf.json")
    parser.add_argument("--label", default="default", help="names this process's XLA flag set in the rows")
    parser.add_argument("--merge", action="store_true", help="add to --out (other labels kept)")
    parser.add_argument("--preset", default=None, help="model preset (default: large on GPU, small on CPU)")
    parser.add_argument("--horizons", default="10,20,50")
    parser.add_argument("--samples", type=int, default=8)
    gpu_only = () if jax.default_backend() == "gpu" else ("fused_cast",)  # elsewhere Pallas interprets it
    parser.add_argument("--variants", default=",".join(v for v in VARIANTS if v not in gpu_only),
                        help=f"of {', '.join(VARIANTS)} (default: all; fused_cast on a GPU only)")
    parser.add_argument("--repeats", type=int, default=100)
    parser.add_argument("--no-profile", action="store_true", help="skip the profiler's kernel count")
    parser.add_argument("--torch", default=None, help="report: torch_reference.py's results JSON")
    args = parser.parse_args()
    unknown = set(args.variants.split(",")) - set(VARIANTS)
    if unknown:
        parser.error(f"unknown variants {sorted(unknown)}; choose from {', '.join(VARIANTS)}")
    if args.command == "measure":
        run_measure(args)
        return
    result = json.loads(Path(args.out).read_text())
    torch_result = json.loads(Path(args.torch).read_text()) if args.torch else None
    text = report(result, torch_result)
    Path(args.out).with_suffix(".md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
