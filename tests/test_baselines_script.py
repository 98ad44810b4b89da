"""`benchmarks/train_baselines.py` and the recipes it runs: each variant is the reference run with one
change (read from a bundled policy's real training.json), wired to `train_policy` as documented."""

import dataclasses
from types import SimpleNamespace

import pytest

from a3_jax import models
from a3_jax.train import recipe
import benchmark_scripts


def test_moh_horizons():
    assert recipe.moh_horizons(10) == (2, 4, 6, 8, 10)
    assert recipe.moh_horizons(30, 10) == tuple(range(3, 31, 3))  # MoH's released set
    assert recipe.moh_horizons(3) == (1, 2, 3)


def test_variants_change_one_thing_of_the_reference_run():
    ref = recipe.reference_recipe(models.info("push")["training"])
    assert ref["num_episodes"] == 1500 and ref["seed"] == 0 and ref["tasks"] == ["push"]
    config = ref["config"]
    assert (config.steps, config.batch_size) == (6000, 1024)
    moh, until = recipe.baseline_recipe(config, "moh")
    assert until is None and moh.model.horizons == (2, 4, 6, 8, 10)
    assert dataclasses.replace(moh, model=config.model) == config
    ada, until = recipe.baseline_recipe(config, "adahorizon")
    assert until is None and ada.model.action_bins == recipe.DISCRETE_BINS
    assert dataclasses.replace(ada, model=config.model) == config
    weak, until = recipe.baseline_recipe(config, "weak")
    assert until == 300 and weak.result_dict() == config.result_dict()  # the same run, stopped early
    assert recipe.baseline_recipe(config, "weak", weak_fraction=0.051)[1] == 400  # call boundaries
    with pytest.raises(ValueError, match="unknown baseline kind"):
        recipe.baseline_recipe(config, "bid")
    with pytest.raises(ValueError, match="not a training record"):
        recipe.reference_recipe({"seed": 0})


def test_script_trains_each_kind_with_the_reference_recipe(tmp_path, monkeypatch):
    script = benchmark_scripts.load("train_baselines")
    calls, collected = [], []
    monkeypatch.setattr(recipe, "collect_demos", lambda task, n, seed, out, progress: collected.append((task, n, seed)))
    monkeypatch.setattr(script, "content_hash", lambda dataset: "other")
    monkeypatch.setattr(script, "as_dataset", lambda path: None)

    def train_policy(tasks, **kwargs):
        calls.append((tasks, kwargs))
        return kwargs["policy_dir"], {"step": kwargs["until_step"] or kwargs["config"].steps, "final_train_loss": 0.5}

    monkeypatch.setattr(recipe, "train_policy", train_policy)
    argv = ["--task", "push", "--kinds", "moh,weak", "--work", str(tmp_path), "--bundle-root",
            str(tmp_path / "bundle"), "--no-progress"]
    assert script.main(argv) == 0
    assert collected == [("push", 1500, 0)]
    (tasks, moh), (_, weak) = calls
    assert tasks == ["push"] and moh["policy_dir"] == tmp_path / "bundle" / "push_moh"
    assert moh["config"].model.horizons == (2, 4, 6, 8, 10) and moh["until_step"] is None
    assert weak["until_step"] == 300 and weak["policy_dir"].name == "push_weak"
    assert weak["record"]["reference"] == {"policy": "push", "same_data": False, "overrides": {}}
    assert weak["record"]["baseline"] == "weak" and "train_baselines.py" in weak["record"]["command"]
    assert weak["data_sources"] == ["collected by the scripted expert, 1500 episodes, seed 0"]
    calls.clear()
    assert script.main(argv[:3] + ["adahorizon", "--steps", "20", "--episodes", "4"] + argv[4:]) == 0
    (_, ada), = calls
    assert ada["config"].steps == 20 and ada["config"].steps_per_call == 20
    assert ada["record"]["reference"]["overrides"] == {"steps": 20, "episodes": 4}
    calls.clear()
    assert script.main(argv[:3] + ["moh", "--checkpoint-every", "200"] + argv[4:]) == 0
    (_, moh), = calls  # kept more often, computed the same: the recorded recipe is the reference's
    assert moh["config"].checkpoint_every == 200 and moh["record"]["reference"]["overrides"] == {}
    assert moh["config"].result_dict() == recipe.baseline_recipe(
        recipe.reference_recipe(models.info("push")["training"])["config"], "moh")[0].result_dict()
    for bad in ("150", "0"):  # not a multiple of the 100 steps per call
        with pytest.raises(SystemExit):
            script.main(argv[:3] + ["moh", "--checkpoint-every", bad] + argv[4:])
    with pytest.raises(SystemExit):
        script.main(["--task", "push", "--kinds", "bid"])
    with pytest.raises(SystemExit):
        script.main(["--task", "reach", "--reference", "push"])


def test_shortened_keeps_the_recipe_and_divides_its_periods():
    config = recipe.reference_recipe(models.info("push")["training"])["config"]
    assert recipe.shortened(config) == (config, {})
    short, overrides = recipe.shortened(config, steps=30, batch_size=8)
    assert overrides == {"steps": 30, "batch_size": 8}
    assert (short.steps, short.batch_size, short.steps_per_call, short.eval_every, short.checkpoint_every) == (
        30, 8, 30, 30, 30)
    assert short.warmup_steps == 3 and short.model == config.model and short.learning_rate == config.learning_rate


def test_metaworld_script_trains_a_baseline_of_the_mt10_recipe(tmp_path, monkeypatch):
    """`train_metaworld.py --baseline KIND`: the bundled MT10 policy's tasks, seed and TrainConfig with
    the one model option changed, named `metaworld_mt10_KIND`, data compared with the reference's."""
    script = benchmark_scripts.load("train_metaworld")
    ref = recipe.reference_recipe(models.info("metaworld_mt10")["training"])
    names = [task.split("/")[1] for task in ref["tasks"]]
    hashes = dict(zip(names, ref["content_hashes"]))
    for name in names:  # the datasets are read, not collected
        (tmp_path / "data" / name).mkdir(parents=True)
        (tmp_path / "data" / name / "meta.json").write_text("{}")
    monkeypatch.setattr(script.data, "load", lambda path: SimpleNamespace(meta={"num_episodes": 50}, name=path.name))
    monkeypatch.setattr(script.data, "content_hash", lambda dataset: hashes[dataset.name])
    calls, declared = [], []
    monkeypatch.setattr(script.bundle, "declare", lambda path, **kw: declared.append((path, kw)))
    monkeypatch.setattr(script.bundle, "seal", lambda path: None)

    def train_policy(tasks, **kwargs):
        calls.append((tasks, kwargs))
        return kwargs["policy_dir"], {"step": kwargs["config"].steps, "num_parameters": 1, "final_val_loss": 0.5}

    monkeypatch.setattr(recipe, "train_policy", train_policy)
    argv = ["--data-root", str(tmp_path / "data"), "--bundle-root", str(tmp_path / "bundle"), "--no-progress"]
    assert script.main(argv + ["--baseline", "moh"]) == 0
    (tasks, moh), = calls
    assert tasks == ref["tasks"] and moh["seed"] == ref["seed"] == 0
    assert moh["config"].model.horizons == (1, 2, 3, 4, 5)
    assert dataclasses.replace(moh["config"], model=ref["config"].model) == ref["config"]
    assert moh["policy_dir"] == tmp_path / "bundle" / "metaworld_mt10_moh"
    assert moh["record"]["baseline"] == "moh"
    assert moh["record"]["reference"] == {"policy": "metaworld_mt10", "same_data": True, "overrides": {}}
    assert declared == [(str(tmp_path / "bundle" / "metaworld_mt10_moh"), {"default_horizon": 3})]
    calls.clear()
    hashes[names[0]] = "other"
    assert script.main(argv + ["--baseline", "adahorizon", "--steps", "20", "--name", "ada"]) == 0
    (_, ada), = calls
    assert ada["config"].model.action_bins == recipe.DISCRETE_BINS and ada["config"].steps == 20
    assert ada["policy_dir"].name == "ada"
    assert ada["record"]["reference"] == {"policy": "metaworld_mt10", "same_data": False, "overrides": {"steps": 20}}
    with pytest.raises(SystemExit):  # a baseline keeps the reference's tasks
        script.main(argv + ["--baseline", "moh", "--tasks", "reach-v3"])
    with pytest.raises(SystemExit):
        script.main(argv + ["--baseline", "bid"])
