"""The process pool that loses nothing (common/pool.py), through `evaluate` (common/evaluation.py)
and the Fetch dataset generator's run_episodes (diagrams/fetch/dataset.py): a worker killed in
the middle of a batch costs one retry of its own run and nothing else."""
import os
import signal

import pytest

from common.evaluation import comparable, evaluate, spec_key
from common.pool import TEST_KILL_KEY, TEST_KILL_ONCE, death_message, in_order, run_pool


def toy_worker(spec: dict) -> dict:
    """A stand-in for a simulation: a deterministic function of the spec (and timing)."""
    if spec.get("fail"):
        raise RuntimeError(f"seed {spec['seed']} breaks")
    return {"success": spec["seed"] % 2 == 0, "value": 1.5 * spec["seed"], "wall_time": 0.01 * os.getpid()}


def specs(n=6):
    return [{"robot": "toy", "scenario": "toy/a", "seed": s} for s in range(n)]


def square(x):
    return x * x


def raise_on_three(x):
    if x == 3:
        raise ValueError("three")
    return x


def fake_episode(seed, *, kill_seed, marker=None):
    """A stand-in for episode_samples: kills its worker on `kill_seed` (every time, or once
    with `marker`)."""
    if seed == kill_seed and not (marker and os.path.exists(marker)):
        if marker:
            open(marker, "w").close()
        os.kill(os.getpid(), signal.SIGKILL)
    return {"seed": seed, "completed": True, "reason": "", "decisions": seed % 3, "cpu_seconds": 0.0}


def failing_initializer():
    raise RuntimeError("this worker cannot start")


@pytest.fixture
def clean_rows():
    return [comparable(r) for r in evaluate(specs(), toy_worker, in_process=True, progress=False)["runs"]]


def test_a_run_whose_worker_is_killed_once_is_run_again_and_gives_the_clean_result(tmp_path, monkeypatch,
                                                                                  clean_rows):
    marker = tmp_path / "killed"
    monkeypatch.setenv(TEST_KILL_KEY, spec_key(specs()[2]))
    monkeypatch.setenv(TEST_KILL_ONCE, str(marker))
    rows = evaluate(specs(), toy_worker, workers=2, progress=False)["runs"]
    assert marker.exists()  # the worker really died once
    assert [r["seed"] for r in rows] == list(range(6))
    assert not [r for r in rows if r.get("runner_error")]
    assert [comparable(r) for r in rows] == clean_rows


def test_a_run_whose_worker_dies_every_time_is_one_row_naming_the_signal_and_the_others_are_clean(
        monkeypatch, clean_rows):
    monkeypatch.setenv(TEST_KILL_KEY, spec_key(specs()[2]))
    rows = evaluate(specs(), toy_worker, workers=2, progress=False)["runs"]
    assert [r["seed"] for r in rows] == list(range(6))
    assert rows[2]["success"] is False
    assert rows[2]["runner_error"] == "worker died (signal 9: SIGKILL), 2 attempts"
    others = [comparable(r) for i, r in enumerate(rows) if i != 2]
    assert others == [r for i, r in enumerate(clean_rows) if i != 2]


def test_resume_runs_again_the_rows_with_a_runner_error_and_keeps_failed_results(tmp_path):
    out = tmp_path / "r.json"
    batch = specs(4)
    batch[1]["fail"] = True  # a runner error
    first = evaluate(batch, toy_worker, out=out, progress=False, in_process=True)["runs"]
    assert first[1].get("runner_error") and first[3]["success"] is False  # seed 3: a failed result
    calls = []

    def counting(spec):
        calls.append(spec["seed"])
        return toy_worker({**spec, "fail": False})

    rows = evaluate(batch, counting, out=out, resume=True, progress=False, in_process=True)["runs"]
    assert calls == [1]
    assert "runner_error" not in rows[1] and rows[1]["value"] == 1.5
    assert [r["seed"] for r in rows] == [0, 1, 2, 3] and rows[3]["success"] is False


def test_resume_runs_again_the_episodes_whose_agent_server_never_answered(tmp_path):
    out = tmp_path / "r.json"
    batch = specs(3)

    def server_down_for_seed_1(spec):
        row = toy_worker(spec)
        return {**row, "success": False, "agent_unavailable": True} if spec["seed"] == 1 else row

    evaluate(batch, server_down_for_seed_1, out=out, progress=False, in_process=True)
    calls = []

    def counting(spec):
        calls.append(spec["seed"])
        return toy_worker(spec)

    rows = evaluate(batch, counting, out=out, resume=True, progress=False, in_process=True)["runs"]
    assert calls == [1]
    assert not rows[1].get("agent_unavailable") and rows[1]["value"] == 1.5


def test_pool_yields_every_item_once_and_in_order_restores_item_order():
    pairs = list(run_pool(square, range(7), workers=2, tasks_per_worker=2))
    assert sorted(i for i, _ in pairs) == list(range(7))
    assert list(in_order(pairs)) == [x * x for x in range(7)]
    assert list(in_order([(1, "b"), (2, "c"), (0, "a")])) == ["a", "b", "c"]


def test_an_exception_of_the_task_is_raised_in_the_caller():
    with pytest.raises(ValueError, match="three"):
        list(run_pool(raise_on_three, range(5), workers=2))


def test_workers_that_cannot_start_stop_the_pool():
    with pytest.raises(RuntimeError, match="died before their first task"):
        list(run_pool(square, range(4), workers=1, initializer=failing_initializer))


def test_death_message_names_the_signal_or_the_exit_code():
    assert death_message(-9) == "worker died (signal 9: SIGKILL)"
    assert death_message(-11) == "worker died (signal 11: SIGSEGV)"
    assert death_message(3) == "worker died (exit code 3)"


@pytest.mark.parametrize("once", [True, False])
def test_dataset_episodes_come_in_seed_order_and_one_whose_worker_dies_twice_is_listed(tmp_path, once):
    from diagrams.fetch.dataset import run_episodes

    marker = str(tmp_path / "killed") if once else None
    seeds = [10, 11, 12, 13, 14]
    out = list(run_episodes(seeds, workers=2, chunk=2, task=fake_episode, kill_seed=12, marker=marker))
    assert [r["seed"] for r in out] == seeds
    lost = [r for r in out if not r["completed"]]
    if once:
        assert not lost and out[2]["decisions"] == 0
    else:
        assert [r["seed"] for r in lost] == [12]
        assert lost[0]["reason"] == "error: worker died (signal 9: SIGKILL), 2 attempts"


@pytest.mark.slow
def test_a_dataset_made_by_two_pool_workers_is_the_in_process_dataset(tmp_path):
    from diagrams.fetch.dataset import generate
    from vlm.fetch.dataset import iter_shards

    here = generate(split="train", episodes=2, out=tmp_path / "here", in_process=True)
    pooled = generate(split="train", episodes=2, out=tmp_path / "pool", workers=2)
    assert pooled["decisions"] == here["decisions"] > 0
    for a, b in zip(iter_shards(tmp_path / "here"), iter_shards(tmp_path / "pool")):
        for name in ("frames", "ego", "ego_depth", "episode", "perm"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
        assert a.samples == b.samples and a.episodes == b.episodes
