"""`benchmarks/perf.py`: its work count against XLA's, its floor arithmetic, its report."""

import jax
import pytest

from a3_jax import A3Config, models
import benchmark_scripts


@pytest.fixture(scope="module")
def perf():
    return benchmark_scripts.load("perf")


def test_chunk_flops_match_xla_cost_analysis(perf):
    from a3_jax.models.cost import chunk_cost

    """The architecture count of one chunk evaluation is what XLA counts for the unrolled velocity
    (matmuls dominate; XLA adds the elementwise work, a few per cent at this width)."""
    config = models.preset("small", horizon=8, action_dim=4, obs_dim=6, num_tasks=1, unroll_depth=True)
    policy, params = models.make_policy(config), models.init_params(config, jax.random.key(0))
    ctx = policy.encode(params, models.make_obs(jax.numpy.zeros(6)))
    _, _, cost = perf.compiled(lambda x: policy.velocity(params, ctx, x, 0.5), jax.numpy.zeros((8, 4)))
    work = perf.workload(config, A3Config())
    assert work["chunk_flops"] == chunk_cost(config)["chunk_flops"]
    assert 0.9 < work["chunk_flops"] / cost["flops"] < 1.1


def test_floor_takes_the_slower_of_bandwidth_and_compute_per_step(perf):
    work = {"block_flops": 1e9, "time_path_flops": 0.0, "step_weight_bytes": 1e8, "sample_batch": 8,
            "verify_batch": 20}
    rates = {"bandwidth_gbs": 1000.0, "matrix_tflops": 100.0}   # 0.1 ms a weight stream, 0.01 ms a GFLOP
    # Sampling: max(0.1, 0.08) = 0.1 ms a step; verification: max(0.1, 0.2) = 0.2 ms a step.
    assert perf.floor_ms(work, rates, num_steps=10, verify_steps=5) == pytest.approx(10 * 0.1 + 5 * 0.2)


CARD = {"matrix_tflops": 100.0, "bandwidth_gbs": 1000.0, "kernel_in_loop_us": 5.0,
        "kernel_straight_line_us": 2.0, "xla_flags": ""}


def measured(variant: str, commit: float, plain: float) -> dict:
    """A measured row of H = 10 at the work of the floor test above."""
    work = {"work_chunk_flops": 1e9, "work_block_flops": 1e9, "work_time_path_flops": 0.0,
            "work_step_weight_bytes": 1e8, "work_dependent_steps": 15, "work_nfe": 180,
            "work_sample_batch": 8, "work_verify_batch": 20}
    return {"label": "default", "variant": variant, "horizon": 10, "num_samples": 8, "num_steps": 10,
            "verify_steps": 5, "repeats": 100, "parameters": 7.7e7, "dtype": "bfloat16", "commit_ms": commit,
            "plain_ms": plain, "commit_over_plain": commit / plain, "verify_ms_estimate": 1.0,
            "commit_compile_s": 3.0, **work}


def test_report_states_the_ratios(perf):
    result = {"meta": {"device": "card", "jax": "0", "preset": "large", "date": "today"},
              "card": {"default": CARD}, "rows": [measured("scan", 8.0, 4.0), measured("unroll_depth", 4.0, 2.0)]}
    torch_result = {"rows": [{"horizon": 10, "torch_eager_ms": 20.0, "torch_cudagraph_ms": 5.0,
                              "jax_commit_ms": 8.0}]}
    text = perf.report(result, torch_result)
    # Floor 2.0 ms (see the test above); launch-bound floor 15 steps × 0.2 ms = 3.0 ms.
    assert "Best a3_jax `commit` (default, unroll_depth): 4.00 ms = 2.0× the floor, 1.33× the " \
           "launch-bound floor, 2.00× its plain sample" in text
    # The peer's own run (jax_commit 8.0 ms): eager 20 / 8 = 2.5×, cudagraph 5 / 8 = 0.62×; the best
    # variant of the perf run (4.0 ms) against the peer's best: 5 / 4 = 1.25×.
    assert "a3_jax's default `commit` took 8.00 ms: 2.5× faster than eager, 0.62× the speed of the best " \
           "PyTorch variant (cudagraph); the best variant above (unroll_depth, 4.00 ms, another process) " \
           "would be 1.25×" in text
    only_torch = perf.report(result, {"rows": [*torch_result["rows"], {**torch_result["rows"][0], "horizon": 50}]})
    assert "## H = 50" in only_torch  # a horizon the peer timed alone still gets its line
    torch_result["rows"][0]["jax_commit_tuned_ms"] = 4.0
    assert "tuned (straight-line blocks, bfloat16 weights) 4.00 ms, 1.25× the best PyTorch variant" in perf.report(result, torch_result)


def test_a_variant_that_cannot_build_is_reported_not_fatal(perf):
    """cuDNN attention needs a 16-bit model: on the CPU's float32 preset the variant fails before
    compiling, and the report names what did not run and why."""
    with pytest.raises(ValueError, match="16-bit dtype"):
        perf.measure_variant("small", 8, 2, "unroll_depth_cast_cudnn", repeats=1, profile=False)
    failure = {"label": "default", "horizon": 10, "variant": "unroll_depth_cast_cudnn",
               "error": "ValueError: needs a 16-bit dtype"}
    result = {"meta": {"device": "card", "jax": "0", "preset": "large", "date": "today"},
              "card": {"default": CARD}, "rows": [measured("scan", 8.0, 4.0)], "failures": [failure]}
    assert "- Did not run: unroll_depth_cast_cudnn (default): ValueError: needs a 16-bit dtype" in \
        perf.report(result, None)
