"""a3_jax/provenance.py: every results file the package writes carries the same provenance keys."""

import json

import jax
import pytest

from a3_jax import provenance as prov
from a3_jax.data import save
from a3_jax.eval import results
from a3_jax.eval.run import evaluate_task
from a3_jax.models.bundle import TRAINING_JSON
from a3_jax.train import recipe, synthetic


def test_provenance_keys_and_fields():
    record = prov.provenance(task="reach", seed=3)
    assert tuple(record)[:len(prov.KEYS)] == prov.KEYS
    assert record["task"] == "reach" and record["seed"] == 3
    assert record["device"] == jax.devices()[0].device_kind and record["jax"] == jax.__version__
    json.dumps(record)  # plain JSON
    assert isinstance(record["cpu"], str) and record["cpu"]
    with pytest.raises(ValueError, match="device"):
        prov.provenance(device="mine")


def test_cpu_model_names_the_model_and_its_widest_vector_extension(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse4_2 avx avx2 avx512f\n")
    assert prov.cpu_model(str(cpuinfo)) == "AMD EPYC (avx512f)"
    cpuinfo.write_text("model name\t: Intel Xeon\nflags\t\t: fpu sse4_2 avx avx2\n")
    assert prov.cpu_model(str(cpuinfo)) == "Intel Xeon (avx2)"
    assert prov.cpu_model(str(tmp_path / "missing")) == (prov.platform.processor() or prov.platform.machine())


@pytest.mark.slow
def test_evaluation_results_and_training_record_carry_the_same_provenance(tmp_path):
    path = evaluate_task("reach", ["fixed:2"], episodes=2, out_dir=tmp_path / "eval", timing=False,
                         trace_envs=0, progress=lambda line: None)
    evaluation = results.read(path)["meta"]
    save(synthetic.linear_demos(jax.random.key(0), 6, 12, task="toy"), tmp_path / "data")
    config = recipe.make_config("tiny", steps=4, batch_size=8, horizon=4)
    directory, _ = recipe.train_policy(None, out=tmp_path / "run", data_dirs=[tmp_path / "data"],
                                       config=config, progress=False)
    training = json.loads((directory / TRAINING_JSON).read_text())["meta"]
    assert set(training) == set(prov.KEYS)
    assert {k: evaluation[k] for k in prov.KEYS if k != "date"} == {
        k: training[k] for k in prov.KEYS if k != "date"}
    assert evaluation["task"] == "reach" and evaluation["episodes"] == 2  # and what was run
