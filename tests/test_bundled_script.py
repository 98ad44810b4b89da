"""`benchmarks/train_bundled.py` end to end on synthetic datasets (slow: two short trainings)."""

import jax
import pytest

from a3_jax import models
from a3_jax.data import save
from a3_jax.train import synthetic
import benchmark_scripts


@pytest.mark.slow
def test_train_bundled_script(tmp_path, monkeypatch):
    for i, task in enumerate(("push", "lift")):
        save(synthetic.linear_demos(jax.random.key(i), 12, 20, task=task),
                  tmp_path / "data" / task)
    script = benchmark_scripts.load("train_bundled")
    code = script.main(["--tasks", "push,lift", "--preset", "tiny", "--steps", "40",
                        "--data-root", str(tmp_path / "data"), "--work", str(tmp_path / "work"),
                        "--bundle-root", str(tmp_path / "bundle"), "--no-progress"])
    assert code == 0
    monkeypatch.setattr(models.bundle, "bundled_root", lambda: tmp_path / "bundle")
    assert models.available() == ["lift", "multi", "push"]
    policy, params = models.load("multi")
    assert policy.module.config.num_tasks == 2
    record = models.info("multi")["training"]
    assert record["steps"] == 80 and record["tasks"] == ["push", "lift"]
    assert "train_bundled.py" in record["command"]
    # Each exported policy declares its default horizon and its calibrated A³ mode scale.
    assert policy.default_horizon == policy.horizon // 2 and policy.mode_scale > 0
