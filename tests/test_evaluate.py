"""eval/evaluate.py: strategies evaluated on the same episodes, the grid in one rollout."""

import jax
import pytest

from a3_jax import A3Config, strategies
from a3_jax.eval.evaluate import (best_fixed, choose_on_even, default_verdict, evaluate,
                                  held_out_verdict, verdict)
from a3_jax.strategies import A3, Fixed
from toy_env import PointPolicy, PointReach


def _parsed(policy, names):
    return [strategies.parse(name, policy) for name in names]


def test_grid_rows_match_separate_fixed_runs_on_the_same_episodes():
    env, policy = PointReach(episode_length=12), PointPolicy(horizon=4)
    lines = []
    rows, traces, timings = evaluate(env, None, _parsed(policy, ["fixed-grid", "fixed:2", "a3"]), episodes=6,
                                     key=jax.random.key(0), time_decisions=False, trace_envs=2,
                                     fields={"task": "point"}, progress=lines.append)
    names = [r["strategy"] for r in rows]
    assert names == ["fixed:1", "fixed:2", "fixed:3", "fixed:4", "fixed:2", "a3"]
    assert [(r["kind"], r.get("horizon")) for r in rows] == [
        ("fixed", 1), ("fixed", 2), ("fixed", 3), ("fixed", 4), ("fixed", 2), ("a3", None)]
    assert rows[0]["num_steps"] == 10 and rows[-1]["config"] == {}
    grid_2, alone_2 = rows[1], rows[4]
    for field in ("success_rate", "forward_calls", "mean_steps", "mean_horizon", "outcomes"):
        assert grid_2[field] == alone_2[field], field
    assert all(r["episodes"] == 6 and r["task"] == "point" for r in rows)
    assert set(traces) == {"fixed:2", "a3"} and traces["a3"]["horizon"].shape == (2, 12)
    assert rows[-1]["waste"] >= 1.0 and len(lines) == 3 and set(timings) == {"fixed-grid", "fixed:2", "a3"}
    # Each strategy's line is its first result: its success and mean l* (the grid's are in the table).
    assert f"{100 * rows[-1]['success_rate']:.1f} % success, l* {rows[-1]['mean_horizon']:.2f}" in lines[2]
    assert lines[0].startswith("fixed-grid: 24 episodes in ") and "success" not in lines[0]
    # Shorter horizons replan more often.
    calls = [r["forward_calls"] for r in rows[:4]]
    assert calls == sorted(calls, reverse=True)
    assert best_fixed(rows)["strategy"].startswith("fixed:")


def test_latency_is_measured_and_gives_inference_time():
    env, policy = PointReach(episode_length=8), PointPolicy(horizon=4)
    rows, _, _ = evaluate(env, None, [Fixed(policy, 4)], episodes=2, key=jax.random.key(1),
                          progress=lambda line: None)
    assert rows[0]["latency_ms"] > 0
    assert rows[0]["inference_s_per_episode"] == pytest.approx(
        rows[0]["latency_ms"] / 1e3 * rows[0]["forward_calls"])


def test_strategy_line_comes_before_its_latency_is_measured(monkeypatch, tmp_path):
    """The line is a strategy's first result on screen, so the latency column (a compile and 20 timed
    calls) waits until it is printed; the resumable last block is saved with its latency."""
    from a3_jax.eval import evaluate as module
    events, measure = [], module.decision_latency
    monkeypatch.setattr(module, "decision_latency",
                        lambda *a, **k: events.append("latency") or measure(*a, **k))
    env, policy = PointReach(episode_length=8), PointPolicy(horizon=4)
    rows, _, _ = evaluate(env, None, [Fixed(policy, 2), Fixed(policy, 4)], episodes=4, key=jax.random.key(1),
                          block_episodes=2, resume_dir=tmp_path, progress=lambda line: events.append(line[:7]))
    assert events == ["fixed:2", "latency", "fixed:4", "latency"]
    again, _, _ = evaluate(env, None, [Fixed(policy, 2), Fixed(policy, 4)], episodes=4, key=jax.random.key(1),
                           block_episodes=2, resume_dir=tmp_path, progress=lambda line: events.append(line))
    assert "latency" not in events[4:] and all("2 of 2 blocks resumed" in line for line in events[4:])
    assert [r["latency_ms"] for r in again] == [r["latency_ms"] for r in rows]


# What `evaluate(env, policy, None, NAMES, episodes=6, key=jax.random.key(0), num_steps=N)` gave
# before strategies were values (commit 19fca11, the string path), N = 10 and N = 5: per row the
# outcomes, mean horizon, forward calls, NFE per episode, mean steps and horizon histogram.
_GRID = [("fixed:1", "101111", 1.0, 37 / 6, 37 / 6, [37, 0, 0, 0]),
         ("fixed:2", "101111", 2.0, 20 / 6, 37 / 6, [0, 20, 0, 0]),
         ("fixed:3", "101111", 3.0, 16 / 6, 41 / 6, [0, 0, 16, 0]),
         ("fixed:4", "001101", 4.0, 15 / 6, 53 / 6, [0, 0, 0, 15])]
STRING_PATH = {
    10: _GRID + [("fixed:2", "101111", 2.0, 20 / 6, 37 / 6, [0, 20, 0, 0]),
                 ("a3", "101111", 41 / 19, 19 / 6, 6.5, [0, 17, 1, 1]),
                 ("a3:num_samples=4:verify_steps=2", "101111", 42 / 19, 19 / 6, 41 / 6, [0, 16, 2, 1])],
}
STRING_PATH[5] = STRING_PATH[10]
STRING_NFE = {10: [370 / 6, 200 / 6, 160 / 6, 25.0, 200 / 6, 380.0, 1064 / 6],
              5: [185 / 6, 100 / 6, 80 / 6, 12.5, 100 / 6, 1520 / 6, 114.0]}


@pytest.mark.parametrize("num_steps", [10, 5])
def test_values_give_the_rows_the_string_path_gave(num_steps):
    """`evaluate` on values (built directly: the grid, a Fixed and two A3 objects) plays the same
    episodes with the same outcomes as the names did before; `num_steps` now travels in the values
    (`fixed:2:num_steps=5`, `a3:num_steps=5`)."""
    env, policy = PointReach(episode_length=12), PointPolicy(horizon=4, scatter_from=2)
    values = [Fixed(policy, None, num_steps), Fixed(policy, 2, num_steps), A3(policy, A3Config(num_steps=num_steps)),
              A3(policy, A3Config(num_samples=4, verify_steps=2, num_steps=num_steps))]
    rows, _, _ = evaluate(env, None, values, episodes=6, key=jax.random.key(0), time_decisions=False,
                          trace_envs=0, progress=lambda line: None)
    steps_option = "" if num_steps == 10 else f":num_steps={num_steps}"
    names = [f"fixed:{l}{steps_option}" for l in (1, 2, 3, 4, 2)] + [
        "a3" + steps_option, f"a3:num_samples=4{steps_option}:verify_steps=2"]
    assert [row["strategy"] for row in rows] == names  # canonical names of the values
    for row, (name, outcomes, horizon, calls, steps, hist), nfe in zip(rows, STRING_PATH[num_steps],
                                                                       STRING_NFE[num_steps]):
        assert row["outcomes"] == outcomes and row["horizon_hist"] == hist
        for field, value in (("mean_horizon", horizon), ("forward_calls", calls), ("mean_steps", steps),
                             ("nfe_per_episode", nfe)):
            assert row[field] == pytest.approx(value, rel=1e-12), (name, field)
    # The same values from their names give the same rows.
    parsed = _parsed(policy, [v.name for v in values])
    again, _, _ = evaluate(env, None, parsed, episodes=6, key=jax.random.key(0), time_decisions=False,
                           trace_envs=0, progress=lambda line: None)
    assert again == rows
    with pytest.raises(TypeError, match="strategies.parse"):
        evaluate(env, None, ["a3"], episodes=1, key=jax.random.key(0))


def _row(outcomes):
    from a3_jax.eval.results import wilson_interval

    wins, n = outcomes.count("1"), len(outcomes)
    lo, hi = wilson_interval(wins, n)
    return {"success_rate": wins / n, "ci95_low": lo, "ci95_high": hi, "outcomes": outcomes}


def test_verdict_is_paired_on_the_same_episodes():
    # 60 vs 50 % on 100 episodes, the 10 extra successes A³'s alone: the intervals overlap, the
    # paired test (10 discordant episodes, all one way) does not.
    fixed = _row("1" * 50 + "0" * 50)
    a3 = _row("1" * 60 + "0" * 40)
    assert a3["ci95_low"] < fixed["ci95_high"]
    outcome, p = verdict(a3, fixed)
    assert outcome == "A³ wins" and p == pytest.approx(2 / 2**10)
    assert verdict(fixed, a3)[0] == "A³ loses"
    # The same rates with the successes on different episodes (50 discordant, 30 vs 20): a tie.
    shuffled = _row("0" * 20 + "1" * 30 + "1" * 30 + "0" * 20)
    assert verdict(shuffled, fixed)[0] == "tie"
    # Without per-episode outcomes (older files): the intervals decide and p is None.
    bare = {k: v for k, v in a3.items() if k != "outcomes"}
    assert verdict(bare, fixed) == ("tie", None)
    assert verdict(_row("1" * 100) | {"outcomes": ""}, fixed) == ("A³ wins", None)


def _outcomes(n, successes):
    return "".join("1" if i in successes else "0" for i in range(n))


def test_held_out_verdict_chooses_l_on_even_episodes_and_compares_on_odd():
    odd, even = set(range(1, 20, 2)), set(range(0, 20, 2))
    # fixed:1 is lucky on the odd episodes, fixed:2 is the better choice on the even ones.
    f1 = _row(_outcomes(20, odd | {0, 2})) | {"strategy": "fixed:1", "forward_calls": 20.0}
    f2 = _row(_outcomes(20, set(list(even)[:8]))) | {"strategy": "fixed:2", "forward_calls": 10.0}
    a3 = _row(_outcomes(20, odd)) | {"strategy": "a3", "forward_calls": 5.0}
    rows = [f1, f2, a3]
    assert best_fixed(rows)["strategy"] == "fixed:1"  # 12 of 20, chosen on the episodes it is judged on
    outcome, p, chosen = held_out_verdict(rows)
    assert chosen == "fixed:2"  # 8 of the 10 even episodes against fixed:1's 2
    assert outcome == "A³ wins" and p == pytest.approx(2 / 2**10)  # odd episodes: 10 against 0
    # A tie in the choice goes to fewer calls; without outcomes there is no held-out verdict.
    f3 = f2 | {"strategy": "fixed:3", "forward_calls": 5.0}
    assert held_out_verdict([f2, f3, a3])[2] == "fixed:3"
    assert held_out_verdict([{k: v for k, v in r.items() if k != "outcomes"} for r in rows]) is None


def test_default_verdict_pairs_a3_with_the_declared_horizon():
    a3 = _row(_outcomes(30, set(range(20)))) | {"strategy": "a3"}
    f5 = _row(_outcomes(30, set(range(5)))) | {"strategy": "fixed:5"}
    f3 = _row(_outcomes(30, set(range(25)))) | {"strategy": "fixed:3"}
    assert default_verdict([a3, f5, f3], 5)[0] == "A³ wins"
    assert default_verdict([a3, f5, f3], 3) == ("tie", pytest.approx(0.0625))  # 5 discordant pairs
    assert default_verdict([a3, f3], 5) is None
    assert default_verdict([a3 | {"strategy": "a3-paper"}, f5], 5, a3="a3-paper")[0] == "A³ wins"


def test_choose_on_even_chooses_and_reports_on_disjoint_episodes():
    even, odd = set(range(0, 40, 2)), set(range(1, 40, 2))
    # "a" is better on the even episodes of both tasks, "b" on the odd ones: the choice is "a",
    # and the report shows what "a" does on episodes the choice never saw.
    rows = {task: [_row(_outcomes(40, even)) | {"strategy": "a", "forward_calls": 9.0},
                   _row(_outcomes(40, odd)) | {"strategy": "b", "forward_calls": 3.0}]
            for task in ("push", "stack")}
    chosen, summary = choose_on_even(rows, ["a", "b"])
    assert chosen == "a"
    a = summary[0]
    assert (a["even_successes"], a["odd_successes"], a["odd_episodes"]) == (40, 0, 40)
    assert a["per_task"]["push"] == (1.0, 0.0)
    # A tie on the even episodes goes to fewer forward calls.
    tied = {t: [r | {"outcomes": _outcomes(40, even)} for r in rs] for t, rs in rows.items()}
    assert choose_on_even(tied, ["a", "b"])[0] == "b"
    with pytest.raises(ValueError, match="no per-episode outcomes"):
        choose_on_even(rows, ["a", "c"])


def test_nonfinite_episodes_are_counted_in_the_rows_and_the_progress_lines():
    from toy_policies import NonFiniteMidway

    env, policy = PointReach(episode_length=30), NonFiniteMidway(PointPolicy(horizon=5))
    lines = []
    rows, _, _ = evaluate(env, None, [Fixed(policy, 2), Fixed(policy, None)], episodes=16,
                          key=jax.random.key(4), time_decisions=False, progress=lines.append)
    fixed_2, grid_2 = rows[0], rows[2]  # the grid's l = 2 plays the same episodes
    assert fixed_2["failed_episodes"] > 0 and fixed_2["failures"] == grid_2["failures"]
    assert all(fixed_2["outcomes"][i] == "0" for i in fixed_2["failures"]["nonfinite_action"])
    assert "stopped: the policy emitted non-finite actions" in lines[0]
