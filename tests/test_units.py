"""eval/units.py and resumable evaluation: blocks equal one rollout, finished units are reused, other
settings are refused, damaged units are named, and a run killed (SIGKILL) at random points and
resumed writes the results of an uninterrupted run.

Kill-and-resume trials (`test_a_killed_run_resumes_to_the_results_of_an_uninterrupted_one`):
TRIALS = 4 runs, each killed once at a random point (after a random number of finished units, drawn
from its quarter of the run, plus a random delay of up to 0.4 s), then resumed to the end; each
compared with one uninterrupted run: 0 differences expected on the CPU.
"""

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from a3_jax import integrity, strategies
from a3_jax.eval import results, units
from a3_jax.eval.evaluate import blocks, evaluate
from toy_env import PointPolicy, PointReach

ROOT = pathlib.Path(__file__).parents[1]
ENV, POLICY = PointReach(episode_length=16), PointPolicy(horizon=4, scatter_from=2)
NAMES = ("fixed-grid", "a3:num_samples=4:num_steps=4:verify_steps=2")
WASTE = ("spent", "needed", "waste")  # the only fields that depend on the block size


def values():
    return [strategies.parse(name, POLICY) for name in NAMES]


def run(**kwargs):
    lines = []
    rows, traces, timings = evaluate(ENV, None, values(), episodes=6, key=jax.random.key(0),
                                     time_decisions=False, trace_envs=2, progress=lines.append,
                                     **kwargs)
    return rows, traces, lines


def without(rows, fields):
    return [{k: v for k, v in r.items() if k not in fields} for r in rows]


def test_block_ranges():
    assert blocks(6, None) == [(0, 6)] and blocks(6, 4) == [(0, 4), (4, 6)]
    assert blocks(4, 2) == [(0, 2), (2, 4)] and blocks(3, 10) == [(0, 3)]
    with pytest.raises(ValueError, match="block_episodes"):
        blocks(3, 0)


@pytest.fixture(scope="module")
def whole():
    return run()


def test_blocks_play_the_episodes_of_one_rollout(whole):
    rows, traces, _ = whole
    blocked, blocked_traces, _ = run(block_episodes=4)  # blocks of 4 and 2 episodes
    assert without(blocked, WASTE) == without(rows, WASTE)
    assert [r["strategy"] for r in rows] == ["fixed:1", "fixed:2", "fixed:3", "fixed:4", NAMES[1]]
    for name in traces:
        for field in traces[name]:
            np.testing.assert_array_equal(blocked_traces[name][field], traces[name][field])


def test_finished_units_are_reused_and_other_settings_refused(whole, tmp_path):
    store = tmp_path / "r.partial"
    first, first_traces, _ = run(block_episodes=4, resume_dir=store, settings={"policy": "toy"})
    assert sorted(p.name for p in store.iterdir()) == [
        "settings.json", "unit-000-0000.json", "unit-000-0001.json", "unit-001-0000.json",
        "unit-001-0001.json"]
    (store / "unit-001-0001.json").unlink()  # as if killed while computing A³'s second block
    again, again_traces, lines = run(block_episodes=4, resume_dir=store, settings={"policy": "toy"})
    assert again == first and lines[0].endswith("2 of 2 blocks resumed")
    assert lines[1].endswith("1 of 2 blocks resumed")
    for name in first_traces:
        for field in first_traces[name]:
            np.testing.assert_array_equal(again_traces[name][field], first_traces[name][field])
    with pytest.raises(ValueError, match=r"other settings \(block_episodes: 4 there, 2 now\)"):
        run(block_episodes=2, resume_dir=store, settings={"policy": "toy"})
    with pytest.raises(ValueError, match=r'policy: "toy" there, "other" now.*delete'):
        run(block_episodes=4, resume_dir=store, settings={"policy": "other"})


def test_a_damaged_or_misplaced_unit_is_named(whole, tmp_path):
    store = tmp_path / "r.partial"
    run(block_episodes=4, resume_dir=store)
    unit = store / "unit-001-0000.json"
    raw = unit.read_text()
    unit.write_text(raw.replace('"wall_s": ', '"wall_s": 1'))
    with pytest.raises(integrity.FileError, match=f"^{unit}: checksum mismatch"):
        run(block_episodes=4, resume_dir=store)
    os.replace(store / "unit-000-0000.json", unit)
    with pytest.raises(integrity.FileError, match="a unit of 'fixed-grid' block 0, not of 'a3:"):
        run(block_episodes=4, resume_dir=store)
    (store / "settings.json").write_text("{")
    with pytest.raises(integrity.FileError, match="settings.json: evaluation settings is not valid JSON"):
        run(block_episodes=4, resume_dir=store)


def test_a_reading_store_writes_nothing(tmp_path):
    """`write=False` (the processes of a multi-process run but the writing one): no settings.json,
    no temporaries of the writer cleared, other settings still refused."""
    reader = units.UnitStore.open(tmp_path / "r.partial", {"seed": 0}, write=False)
    assert not reader.directory.exists()
    units.UnitStore.open(tmp_path / "r.partial", {"seed": 0})
    in_flight = tmp_path / "r.partial" / ".unit-000-0000.json.abc.tmp"
    in_flight.write_text("{")
    units.UnitStore.open(tmp_path / "r.partial", {"seed": 0}, write=False)
    assert in_flight.exists()
    with pytest.raises(ValueError, match="seed: 0 there, 1 now"):
        units.UnitStore.open(tmp_path / "r.partial", {"seed": 1}, write=False)


def test_the_results_file_names_the_weights_it_measured(tmp_path):
    """The identity a resumed run must match (the policy's digest) is in the results file's meta too."""
    from a3_jax.eval import run as runner
    from a3_jax.eval.tasks import TaskSetup

    path = runner.evaluate_setup(TaskSetup(ENV, POLICY, None, None, "toy"), values()[:1], tmp_path / "r.json",
                                 episodes=2, timing=False, trace_envs=0,
                                 settings={"policy": "toy", "policy_digest": "d1gest"}, progress=lambda line: None)
    meta = results.read(path)["meta"]
    assert meta["policy_digest"] == "d1gest" and meta["policy"] == "toy" and meta["episodes"] == 2


# ------------------------------------------------------------------------------------- SIGKILL
DRIVER = """
import pathlib, sys
sys.path[:0] = [{root!r}, {tests!r}]
from a3_jax import strategies
from a3_jax.eval import run
from a3_jax.eval.tasks import TaskSetup
from toy_env import PointPolicy, PointReach
env, policy = PointReach(episode_length=16), PointPolicy(horizon=4, scatter_from=2)
values = [strategies.parse(name, policy) for name in {names!r}]
run.evaluate_setup(TaskSetup(env, policy, None, None, "toy"), values, pathlib.Path(sys.argv[1]),
                   episodes=8, block_episodes=2, timing=False, trace_envs=2, fields={{"task": "point"}},
                   settings={{"policy": "toy"}}, progress=lambda line: None)
"""
TRIALS = 4
UNITS = len(NAMES) * 4  # 2 strategies × 4 blocks of 2 episodes


def _start(driver, path, cache):
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_COMPILATION_CACHE_DIR": str(cache),
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
           "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"}
    return subprocess.Popen([sys.executable, str(driver), str(path)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _finish(process):
    _, err = process.communicate(timeout=600)
    assert process.returncode == 0, err.decode()[-2000:]


def _comparable(path):
    payload = results.read(path)
    meta = {k: v for k, v in payload["meta"].items() if k not in ("date", "wall_s")}
    return {**payload, "meta": meta}


@pytest.mark.slow  # a driver process killed and rerun: ~45 s; in-process resuming is tested above
def test_a_killed_run_resumes_to_the_results_of_an_uninterrupted_one(tmp_path):
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER.format(root=str(ROOT), tests=str(ROOT / "tests"), names=NAMES))
    cache = tmp_path / "jax-cache"  # compiled once, by the uninterrupted run: the trials start fast
    reference = tmp_path / "reference" / "r.json"
    _finish(_start(driver, reference, cache))
    expected = _comparable(reference)
    assert not units.partial_dir(reference).exists()
    rng = np.random.default_rng(18)
    left = []
    for trial in range(TRIALS):
        path = tmp_path / f"trial{trial}" / "r.json"
        store = units.partial_dir(path)
        after = int(rng.integers(trial * UNITS // TRIALS, (trial + 1) * UNITS // TRIALS))
        delay = float(rng.uniform(0, 0.4))
        process = _start(driver, path, cache)
        while process.poll() is None and len(list(store.glob("unit-*.json"))) < after:
            time.sleep(0.02)
        time.sleep(delay)
        process.send_signal(signal.SIGKILL)
        process.wait()
        # Whatever the moment: no results file but a complete one, and every unit on disk complete.
        assert not path.exists() or _comparable(path) == expected
        finished = sorted(store.glob("unit-*.json")) if store.exists() else []
        for unit in finished:
            integrity.check_seal(json.loads(unit.read_text()), unit)
        left.append(len(finished))
        _finish(_start(driver, path, cache))
        assert _comparable(path) == expected, f"trial {trial}: killed after {left[-1]} units"
        assert not store.exists()
    assert any(0 < n < UNITS for n in left), left  # some trial resumed from a partial run


# ------------------------------------------------------------------------------------- Ctrl-C
INTERRUPT_DRIVER = """
import pathlib, sys
sys.path[:0] = [{root!r}, {tests!r}]
from a3_jax import cli, strategies
from a3_jax.eval import run
from a3_jax.eval.tasks import TaskSetup
from toy_env import PointPolicy, PointReach
env, policy = PointReach(episode_length=60000), PointPolicy(horizon=4, stall=True)
values = [strategies.parse(name, policy) for name in ("fixed:4", "a3:num_samples=16:num_steps=16:verify_steps=10")]
cli._interruptible(lambda: run.evaluate_setup(
    TaskSetup(env, policy, None, None, "toy"), values, pathlib.Path(sys.argv[1]), episodes=32,
    timing=False, trace_envs=0, fields={{"task": "point"}}, settings={{"policy": "toy"}},
    progress_bar=True))
"""


def test_ctrl_c_stops_at_once_and_keeps_the_finished_strategies(tmp_path):
    """SIGINT while the second strategy (a long A³ rollout: 336 evaluations a decision, about 25 s on
    an idle 2-core CPU, so it is still running 5 s in) runs: the process exits within 3 s with
    status 130 and one `a3: interrupted` line, the first strategy's unit stays on disk (sealed),
    and there is neither a results file nor any other file in the store. The driver runs the
    evaluation as `a3 eval` does (`cli._interruptible`: in a worker thread, so the signal is handled
    even while XLA compiles; a signal during a compile otherwise waits for it, 5-6 s here under
    load). (Exiting by `sys.exit` instead of `cli._interrupted` fails the bound too: shutdown waits
    for the rollout.)"""
    driver = tmp_path / "driver.py"
    driver.write_text(INTERRUPT_DRIVER.format(root=str(ROOT), tests=str(ROOT / "tests")))
    path = tmp_path / "r.json"
    store = units.partial_dir(path)
    process = subprocess.Popen([sys.executable, str(driver), str(path)],
                               env={**os.environ, "JAX_PLATFORMS": "cpu"},
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    while process.poll() is None and not list(store.glob("unit-000-*.json")):
        time.sleep(0.05)
    time.sleep(5)  # into the second strategy's compilation or rollout
    assert process.poll() is None, process.stderr.read().decode()[-2000:]
    process.send_signal(signal.SIGINT)
    sent = time.perf_counter()
    _, err = process.communicate(timeout=60)
    assert time.perf_counter() - sent < 3.0
    assert process.returncode == 130
    lines = [line for line in err.decode().splitlines() if line.startswith("a3: ")]  # not the bar
    assert len(lines) == 1 and lines[0].startswith("a3: interrupted")
    assert not path.exists()
    kept = sorted(p.name for p in store.iterdir())
    assert kept[0] == units.SETTINGS and len(kept) == 2 and kept[1].startswith("unit-000-")
    integrity.check_seal(json.loads((store / kept[1]).read_text()), store / kept[1])
