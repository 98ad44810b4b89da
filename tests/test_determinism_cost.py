"""`benchmarks/determinism_cost.py`: the two modes joined setting by setting, and mixed-up files refused."""

import json

import pytest

import benchmark_scripts

FLAG = "--xla_gpu_deterministic_ops=true"


@pytest.fixture(scope="module")
def cost():
    return benchmark_scripts.load("determinism_cost")


def write_mode(directory, flags, steps_per_s, commit_ms, device="NVIDIA H100 80GB HBM3"):
    """One mode's two files as eval_throughput.py and commit_latency.py write them."""
    directory.mkdir(parents=True, exist_ok=True)
    meta = {"device": device, "xla_flags": flags, "date": "2026-12-17 18:00:00", "jax": "0.11.2"}
    throughput = [{"strategy": s, "num_envs": n, "sim_steps_per_s": steps_per_s[s] * n, "compile_s": 60.0}
                  for s in ("fixed:5", "a3") for n in (1024, 8192)]
    (directory / "eval_throughput.json").write_text(json.dumps(
        {"meta": {**meta, "task": "stack", "policy": "stack"}, "rows": throughput}))
    latency = [{"model": "stack", "unroll": False, "horizon": 10, "num_samples": 8, "commit_ms": commit_ms}]
    (directory / "commit_latency.json").write_text(json.dumps({"meta": {**meta, "preset": "stack"}, "rows": latency}))


def test_cost_gives_each_setting_in_both_modes_and_their_ratio(cost, tmp_path):
    write_mode(tmp_path / "a", "", {"fixed:5": 100.0, "a3": 40.0}, 8.0)
    write_mode(tmp_path / "b", FLAG, {"fixed:5": 90.0, "a3": 30.0}, 10.0)
    table = cost.cost(tmp_path / "a", tmp_path / "b")
    ratios = {(r["strategy"], r["num_envs"]): r["ratio"] for r in table["throughput"]}
    assert ratios == pytest.approx({("fixed:5", 1024): 0.9, ("fixed:5", 8192): 0.9,
                                    ("a3", 1024): 0.75, ("a3", 8192): 0.75})
    assert table["latency"][0]["ratio"] == pytest.approx(1.25)
    assert table["meta"]["device"] == "NVIDIA H100 80GB HBM3"
    cost.main(["--default", str(tmp_path / "a"), "--deterministic", str(tmp_path / "b"),
               "--out", str(tmp_path / "out" / "cost")])
    md = (tmp_path / "out" / "cost.md").read_text()
    assert "| a3 | 8192 | 327,680 | 245,760 | 0.75 |" in md and "| 8.00 | 10.00 | 1.25 |" in md
    assert json.loads((tmp_path / "out" / "cost.json").read_text())["latency"][0]["ratio"] == pytest.approx(1.25)


@pytest.mark.parametrize("default_flags, deterministic_flags, device, match", [
    ("", "", None, "lacks"),                       # the second run was not deterministic
    (FLAG, FLAG, None, "default run has"),         # the first one was
    ("", FLAG, "NVIDIA H200", "differ in device"),  # two cards
])
def test_cost_refuses_files_that_are_not_one_setting_in_two_modes(cost, tmp_path, default_flags,
                                                                   deterministic_flags, device, match):
    write_mode(tmp_path / "a", default_flags, {"fixed:5": 1.0, "a3": 1.0}, 1.0)
    write_mode(tmp_path / "b", deterministic_flags, {"fixed:5": 1.0, "a3": 1.0}, 1.0,
               **({"device": device} if device else {}))
    with pytest.raises(SystemExit, match=match):
        cost.cost(tmp_path / "a", tmp_path / "b")


def test_cost_names_a_missing_file(cost, tmp_path):
    write_mode(tmp_path / "a", "", {"fixed:5": 1.0, "a3": 1.0}, 1.0)
    with pytest.raises(SystemExit, match="b/eval_throughput.json: no such file"):
        cost.cost(tmp_path / "a", tmp_path / "b")
