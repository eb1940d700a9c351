"""`--backend` / `--address` of `bench` and `train`: passed to the runner and the trainer, a missing
ray or an unreachable cluster a one-line error (the runner and trainer are faked)."""

from __future__ import annotations

import types

import pytest

from hybrid_cola import cli
from hybrid_cola.parallel import ray_backend


@pytest.fixture
def calls(monkeypatch):
    """run_suite and train record their backend arguments; ray counts as installed."""
    from hybrid_cola.bench import runner
    from hybrid_cola.learning import train

    seen = []

    def run_suite(configs, out_dir, workers=None, episode_fn=None, **kwargs):
        seen.append(("bench", workers, kwargs["backend"], kwargs["address"]))
        return {"suite": "walk", "rows": [], "summary": {}, "config": {}, "progress": {}}

    def fake_train(cfg, run_dir, **kwargs):
        seen.append(("train", cfg.num_envs, kwargs["backend"], kwargs["address"]))
        return types.SimpleNamespace(start_iteration=0, end_iteration=1, policy_path=run_dir / "policy.pt")

    monkeypatch.setattr(runner, "run_suite", run_suite)
    monkeypatch.setattr("hybrid_cola.bench.report.format_table_md", lambda metrics: "")
    monkeypatch.setattr(train, "train", fake_train)
    monkeypatch.setattr(ray_backend, "import_ray", lambda: None)
    return seen


def test_bench_and_train_pass_the_backend_on(calls, tmp_path):
    assert cli.main(["bench", "--suite", "walk", "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    assert cli.main(["bench", "--suite", "walk", "--out", str(tmp_path / "b"), "--no-progress", "--workers", "64",
                     "--backend", "ray", "--address", "10.0.0.1:6379"]) == 0
    assert cli.main(["train", "teacher", "--iterations", "1", "--num-envs", "2", "--run-dir", str(tmp_path / "t"),
                     "--no-progress", "--backend", "ray", "--address", "auto"]) == 0
    assert calls == [("bench", None, "local", None), ("bench", 64, "ray", "10.0.0.1:6379"), ("train", 2, "ray", "auto")]


@pytest.mark.parametrize("command", [["bench", "--suite", "walk", "--out", "{tmp}/o"],
                                     ["train", "teacher", "--run-dir", "{tmp}/o"]])
def test_a_missing_ray_is_one_line_and_nothing_runs(calls, monkeypatch, tmp_path, capsys, command):
    def missing():
        raise ray_backend.BackendError("--backend ray: ray is not installed; install it with " + ray_backend.RAY_INSTALL_HINT)

    monkeypatch.setattr(ray_backend, "import_ray", missing)
    argv = [a.replace("{tmp}", str(tmp_path)) for a in command] + ["--backend", "ray"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hybrid-cola: error: --backend ray: ray is not installed")
    assert calls == [] and not (tmp_path / "o").exists()


def test_an_unreachable_cluster_is_one_line(calls, monkeypatch, tmp_path, capsys):
    from hybrid_cola.bench import runner

    def unreachable(*args, **kwargs):
        raise ray_backend.BackendError("cannot start or reach the Ray cluster at --address 10.0.0.9:6379: timed out")

    monkeypatch.setattr(runner, "run_suite", unreachable)
    assert cli.main(["bench", "--suite", "walk", "--out", str(tmp_path / "o"), "--no-progress", "--backend", "ray",
                     "--address", "10.0.0.9:6379"]) == 2
    assert capsys.readouterr().err == ("hybrid-cola: error: cannot start or reach the Ray cluster at --address "
                                       "10.0.0.9:6379: timed out\n")
