"""`benchmarks/torch_reference.py`: the PyTorch peer gives a3_jax's velocities and decisions.

Skipped without PyTorch (a benchmark dependency only: `pip install torch==2.13.0`)."""

import jax
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from a3_jax import A3Config  # noqa: E402
import benchmark_scripts


@pytest.fixture(scope="module")
def ref():
    module = benchmark_scripts.load("torch_reference")
    torch.set_num_threads(2)
    return module


@pytest.fixture(scope="module")
def tiny(ref):
    cfg, policy, params = ref.random_model("tiny", 8, seed=8)
    return cfg, policy, params, ref.torch_model(cfg, params)


# Random weights re-decode far from the draft; this δ (in σ) spreads the horizons over 1 … H.
CONFIG = A3Config(delta_scale=3.5)


def test_velocity_matches_flax(ref, tiny):
    cfg, policy, params, model = tiny
    assert ref.velocity_error(cfg, policy, params, model, count=4) < 1e-5


def test_converter_fills_every_weight(ref, tiny):
    cfg, _, params, model = tiny
    assert set(ref.state_dict_from_flax(params, cfg)) == set(model.state_dict())


def test_noises_are_commits(ref, tiny):
    """Injecting `decision_noises(key)` into the PyTorch decision reproduces `commit(key)`; the
    noises of another key give other actions (the comparison can fail)."""
    cfg, policy, params, model = tiny
    config = CONFIG
    obs = ref.random_observations(cfg, 1, 3)[0]
    decide = ref.make_decision(model, config, None)
    ours = ref.a3_jax.commit(params, obs, jax.random.key(7), policy=policy, config=config)
    for seed, same in ((7, True), (8, False)):
        sample, verify = ref.decision_noises(jax.random.key(seed), config, cfg.horizon, cfg.action_dim)
        with torch.no_grad():
            actions = decide(*ref._torch_obs(obs), torch.from_numpy(sample), torch.from_numpy(verify))[0]
        assert np.allclose(actions.numpy(), np.asarray(ours.actions), atol=1e-4) == same


def test_same_decisions(ref, tiny):
    cfg, policy, params, model = tiny
    result = ref.compare(policy, params, model, CONFIG, ref.random_observations(cfg, 10, 1))
    assert len(result["horizons"]) > 1, result["horizons"]  # not only the floor l* = 1
    assert result["mismatches"] == []
    assert result["same_horizon"] == result["same_draft"] == 10
    assert result["max_action_diff"] < 1e-4


def test_rejects_options_it_does_not_implement(ref, tiny):
    with pytest.raises(ValueError, match="verification"):
        ref.make_decision(tiny[3], A3Config(verification="released"), None)


@pytest.mark.parametrize("values", [[3.0, np.inf, 1.0, 2.0], [4.0, 1.0, np.nan, 2.0, 8.0], [np.inf, np.nan],
                                    [5.0]])
def test_finite_median_is_nanmedian(ref, values):
    finite = [v for v in values if np.isfinite(v)]
    want = np.median(finite) if finite else np.nan
    got = float(ref.finite_median(torch.tensor(values, dtype=torch.float32)))
    assert got == pytest.approx(want, nan_ok=True)


def test_decision_compiles_whole(ref, tiny):
    """`torch.compile(fullgraph=True)` of the timed decision captures it without a graph break
    (the GPU timing compiles the decision whole; a data-dependent op there would raise)."""
    cfg, policy, params, model = tiny
    modes = ref.torch_modes(model, CONFIG, None, "cpu", "default", "velocity")
    captured = torch.compile(modes["torch_eager"](), backend="eager", fullgraph=True)
    with torch.inference_mode():
        actions, horizon = captured(*ref._torch_obs(ref.random_observations(cfg, 1, 2)[0]))[:2]
    assert actions.shape == (cfg.horizon, cfg.action_dim) and 1 <= int(horizon) <= cfg.horizon


def test_timing_runs_the_chosen_modes_and_reports_each_as_it_goes(ref):
    seen = []
    row = ref.time_horizon("tiny", 4, A3Config(), 2, "cpu", "default", "velocity", modes=("torch_eager",),
                           on_update=lambda r: seen.append(sorted(r)))
    assert row["torch_eager_ms"] > 0 and row["jax_commit_ms"] > 0 and row["jax_commit_tuned_ms"] > 0
    assert not any(key.startswith("torch_compile") for key in row)
    assert len(seen) == 2 and "torch_eager_ms" not in seen[0] and "torch_eager_ms" in seen[1]
