"""The bench's Ray backend against the local pool: the same records, resume, crashes and fatal errors
(on a local Ray instance of 2 CPUs; skipped where ray is not installed)."""

from __future__ import annotations

import json
import logging
import os
import re
import sys
from pathlib import Path

import pytest
from test_runner import FakeConfig, _walk_configs, fake_episode

from hybrid_cola.bench import records as bench_records
from hybrid_cola.bench import runner, suites
from hybrid_cola.parallel import ray_backend
from hybrid_cola.robots.g1 import RobotDescriptionError

TESTS = Path(__file__).resolve().parents[1]
TIMING_RECORD_FIELDS = ("wall_time_s",)


@pytest.fixture(scope="module")
def ray_instance():
    """A local Ray instance of 2 CPUs whose workers import this folder's test modules (the fakes)."""
    ray = pytest.importorskip("ray")
    path = os.pathsep.join([str(TESTS / "bench"), str(TESTS)] + [p for p in [os.environ.get("PYTHONPATH")] if p])
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.WARNING,
             runtime_env={"env_vars": {"PYTHONPATH": path}})
    yield ray
    ray.shutdown()


def crash_at_3(cfg):
    """fake_episode, but seed 3 raises (a recorded failure)."""
    if cfg.seed == 3:
        raise RuntimeError("boom at seed 3")
    return fake_episode(cfg)


def missing_robot(cfg):
    raise RobotDescriptionError("robot description not found: G1 URDF missing")


def killed_at_seed_1_of_admittance(cfg):
    if (cfg.controller, cfg.seed) == ("admittance", 1):
        raise KeyboardInterrupt
    return fake_episode(cfg)


def _without_timing(records):
    return [{k: v for k, v in r.items() if k not in TIMING_RECORD_FIELDS} for r in records]


def _records(out):
    return sorted(bench_records.load_records(out), key=lambda r: r["index"])


def test_ray_gives_the_records_of_the_local_pool(tmp_path, ray_instance):
    configs = [FakeConfig(seed=s, object=o) for o in ("box", None) for s in range(4)]
    local = runner.run_suite(configs, tmp_path / "local", workers=2, episode_fn=crash_at_3, progress=False)
    on_ray = runner.run_suite(configs, tmp_path / "ray", workers=2, episode_fn=crash_at_3, progress=False,
                              backend="ray")
    assert _records(tmp_path / "ray") == _records(tmp_path / "local")  # the fakes' wall times are fixed
    assert [r["error"] for r in _records(tmp_path / "ray") if r["error"]] == ["RuntimeError: boom at seed 3"] * 2
    assert on_ray["rows"] == local["rows"] and on_ray["summary"] == local["summary"]
    config = json.loads((tmp_path / "ray" / "config.json").read_text())
    assert (config["backend"], config["workers"]) == ("ray", 2)
    assert config["ray"]["cluster_cpus"] == 2 and config["ray"]["address"] == ray_instance.get_runtime_context().gcs_address
    assert json.loads((tmp_path / "local" / "config.json").read_text())["backend"] == "local"
    assert (tmp_path / "ray" / "table.md").read_text() == (tmp_path / "local" / "table.md").read_text()


def test_a_fatal_error_aborts_the_ray_run_with_its_own_type_and_message(tmp_path, ray_instance):
    with pytest.raises(RobotDescriptionError, match="^robot description not found: G1 URDF missing$"):
        runner.run_suite([FakeConfig(seed=s) for s in range(3)], tmp_path, workers=2, episode_fn=missing_robot,
                         progress=False, backend="ray")
    assert bench_records.load_records(tmp_path) == []


def test_a_local_run_resumed_on_ray_equals_an_uninterrupted_run(tmp_path, ray_instance):
    full = runner.run_suite(_walk_configs(), tmp_path / "full", workers=1, episode_fn=fake_episode, progress=False)
    out = tmp_path / "resumed"
    with pytest.raises(KeyboardInterrupt):
        runner.run_suite(_walk_configs(), out, workers=1, episode_fn=killed_at_seed_1_of_admittance, progress=False)
    assert [r["index"] for r in _records(out)] == [0, 1, 2, 3]
    resumed = runner.run_suite(_walk_configs(), out, workers=2, episode_fn=fake_episode, progress=False,
                               resume=True, backend="ray")
    assert _records(out) == _records(tmp_path / "full")
    assert resumed["rows"] == full["rows"]
    config = json.loads((out / "config.json").read_text())
    assert config["backend"] == "local"  # the run's first backend; the resume says where it went on
    (resume,) = config["resumes"]
    assert (resume["backend"], resume["workers"], resume["episodes_done"]) == ("ray", 2, 4)
    assert (out / "table.md").read_text() == (tmp_path / "full" / "table.md").read_text()
    assert sorted(p.name for p in (out / "plot_logs").iterdir()) == ["0.npz", "3.npz"]  # each cell's first
    for name in ("0.npz", "3.npz"):
        assert (out / "plot_logs" / name).read_bytes() == (tmp_path / "full" / "plot_logs" / name).read_bytes()


@pytest.mark.slow
def test_real_episodes_give_the_same_records_on_both_backends(tmp_path, ray_instance):
    """Two 2 s walk episodes of the WBC, simulated in the local pool and in Ray tasks."""
    configs = suites.SuiteSpec("walk", ("wbc",), episodes=2, seed=0, duration_s=2.0).episode_configs()
    local = runner.run_suite(configs, tmp_path / "local", workers=2, progress=False, write_report=False)
    on_ray = runner.run_suite(configs, tmp_path / "ray", workers=2, progress=False, write_report=False, backend="ray")
    records = _without_timing(_records(tmp_path / "ray"))
    assert records == _without_timing(_records(tmp_path / "local"))
    assert len(records) == 2 and all(r["error"] is None and r["metrics"]["lin_vel_err_mps"] > 0 for r in records)
    drop = ("realtime_factor",)
    assert ([{k: v for k, v in row.items() if k not in drop} for row in on_ray["rows"]]
            == [{k: v for k, v in row.items() if k not in drop} for row in local["rows"]])


def test_ray_tasks_run_single_threaded_and_stop_when_the_consumer_does(ray_instance):
    from hybrid_cola.procenv import THREAD_ENV_VARS

    assert list(ray_backend.imap_unordered(os.getenv, THREAD_ENV_VARS, max_in_flight=2)) == ["1"] * len(THREAD_ENV_VARS)
    results = ray_backend.imap_unordered(abs, range(-6, 0), max_in_flight=2)
    assert next(results) in (6, 5)  # one of the two submitted first
    results.close()  # the pending task is cancelled; the session goes on
    assert sorted(ray_backend.imap_unordered(abs, range(-3, 0), max_in_flight=1)) == [1, 2, 3]


@pytest.mark.parametrize("backend, address, problem", [
    ("dask", None, "backend must be one of local, ray, got 'dask'"),
    ("local", "10.0.0.1:6379", "--address: a Ray cluster address goes with --backend ray"),
    ("ray", " ", "--address: must be a non-empty Ray cluster address"),
])
def test_bad_backends_are_refused_before_anything_is_written(tmp_path, backend, address, problem):
    with pytest.raises(ray_backend.BackendError, match=re.escape(problem)):
        runner.run_suite([FakeConfig()], tmp_path / "o", workers=1, episode_fn=fake_episode, progress=False,
                         backend=backend, address=address)
    assert not (tmp_path / "o").exists()


def test_a_missing_ray_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(ray_backend.BackendError, match=r"ray is not installed .*pip install 'hybrid-cola\[ray\]'"):
        ray_backend.check_backend("ray")
