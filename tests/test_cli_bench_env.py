"""`hybrid-cola bench-env`: its argument checks, the printed medians and the JSON summary, with the
measurements faked (known rates; the measurement itself is a benchmark, not a test)."""

from __future__ import annotations

import json
from contextlib import contextmanager

import pytest

from hybrid_cola import cli
from hybrid_cola.bench import env_throughput
from hybrid_cola.parallel import ray_backend


@pytest.fixture
def fake_rates(monkeypatch):
    """measure: rate = 100 x envs (local) or 90 x envs (ray), times the round (1, 2, 3); single env: 60 x round.
    calls: (what, num_envs, vector steps, backend) in order."""
    calls = []
    rounds = {"single": 0}

    def measure(num_envs, steps, seed=0, action_std=0.1, num_workers=None, backend="local", address=None):
        k = rounds["single"] + 1
        calls.append(("vector", num_envs, steps, backend))
        rate = (100.0 if backend == "local" else 90.0) * num_envs * k
        return {"num_envs": num_envs, "num_workers": min(num_envs, 2), "vector_steps": steps, "startup_s": 1.0,
                "wall_s": num_envs * steps / rate, "policy_steps_per_s": rate, "episodes_ended": 0}

    def measure_single(steps, seed=0, action_std=0.1):
        rounds["single"] += 1
        calls.append(("single", 1, steps, None))
        return {"vector_steps": steps, "wall_s": 1.0, "policy_steps_per_s": 60.0 * rounds["single"], "episodes_ended": 0}

    @contextmanager
    def session(address=None, num_cpus=None):
        calls.append(("ray session", num_cpus, address, None))
        yield ray_backend.RayInfo("192.0.2.1:6379", 2, address is None)

    monkeypatch.setattr(env_throughput, "measure", measure)
    monkeypatch.setattr(env_throughput, "measure_single", measure_single)
    monkeypatch.setattr(env_throughput.ray_backend, "ray_session", session)
    monkeypatch.setattr(ray_backend, "import_ray", lambda: None)  # no ray needed for the fakes
    return calls


def test_bench_env_prints_the_medians_and_writes_them_as_json(fake_rates, tmp_path, capsys):
    out = tmp_path / "sub" / "rates.json"
    argv = ["bench-env", "--num-envs", "2", "8", "--policy-steps", "80", "--repeats", "3", "--json", str(out)]
    assert cli.main(argv) == 0
    assert [c[:3] for c in fake_rates] == [("vector", 2, 40), ("vector", 8, 10), ("single", 1, 40)] * 3  # interleaved
    stdout = capsys.readouterr().out
    # rates 200, 400, 600 on 2 envs (2 workers); 800, 1600, 2400 on 8; single 60, 120, 180
    assert "median over 3 rounds: 400 policy steps/s on 2 envs in 2 workers (range 200-600)" in stdout
    assert "1600 policy steps/s on 8 envs in 2 workers (range 800-2400); 4.00 x 2 envs" in stdout
    assert "parallel efficiency 6.67" in stdout  # 800 / (2 x 60) in every round
    assert "1 env in-process: median 120 policy steps/s (range 60-180)" in stdout
    summary = json.loads(out.read_text())
    assert (summary["policy_steps"], summary["repeats"], summary["backends"], summary["ray"]) == (80, 3, ["local"], None)
    two, eight = summary["layouts"]
    assert (two["backend"], two["num_envs"], two["num_workers"], two["median_policy_steps_per_s"]) == ("local", 2, 2, 400.0)
    assert two["rounds_policy_steps_per_s"] == [200.0, 400.0, 600.0] and "median_ratio_to_first" not in two
    assert (eight["median_ratio_to_first"], eight["min_policy_steps_per_s"], eight["max_policy_steps_per_s"]) == (4.0, 800.0, 2400.0)
    assert eight["parallel_efficiency"] == pytest.approx(800 / 120)
    assert summary["single_env"]["median_policy_steps_per_s"] == 120.0 and summary["ray_over_local"] == []


def test_bench_env_compares_the_backends_in_the_same_rounds(fake_rates, tmp_path, capsys):
    out = tmp_path / "rates.json"
    argv = ["bench-env", "--num-envs", "2", "--policy-steps", "20", "--repeats", "2", "--backend", "local", "ray",
            "--no-single", "--json", str(out)]
    assert cli.main(argv) == 0
    assert fake_rates[0] == ("ray session", 2, None, None)  # one local Ray instance of min(envs, cores) CPUs
    assert [c[3] for c in fake_rates[1:]] == ["local", "ray", "local", "ray"]
    stdout = capsys.readouterr().out
    assert "2 envs in 2 ray workers" in stdout and "ray / local on 2 envs: 0.900" in stdout
    summary = json.loads(out.read_text())
    assert summary["ray"] == {"address": "192.0.2.1:6379", "cluster_cpus": 2, "local_instance": True}
    assert summary["ray_over_local"] == [{"num_envs": 2, "median_ray_over_local": 0.9, "rounds_ray_over_local": [0.9, 0.9]}]
    assert summary["single_env"] is None and [e["backend"] for e in summary["layouts"]] == ["local", "ray"]


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("hybrid-cola: error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("argv, problem", [
    (["--num-envs", "0"], "--num-envs and --repeats must be >= 1"),
    (["--num-envs", "two"], "argument --num-envs: invalid int value: 'two'"),
    (["--num-envs", "2", "2"], "--num-envs: each count once, got 2 2"),
    (["--repeats", "0"], "--num-envs and --repeats must be >= 1"),
    (["--num-envs", "2", "8", "--policy-steps", "4"], "--policy-steps must be >= every --num-envs, got 4"),
    (["--num-envs", "2", "8", "--num-workers", "3"], "--num-workers must be in [1, --num-envs], got 3"),
    (["--action-std", "nan"], "--action-std must be finite and >= 0, got nan"),
    (["--seed", "-1"], "--seed must be >= 0, got -1"),
    (["--backend", "dask"], "argument --backend: invalid choice: 'dask'"),
    (["--backend", "ray", "ray"], "--backend: each backend once, got ray ray"),
    (["--address", "10.0.0.1:6379"], "--address: a Ray cluster address goes with --backend ray"),
    (["--json", "{tmp}"], "--json must be a file path, got '{tmp}'"),
    (["--json", "{tmp}/a_file/rates.json"], "--json folder '{tmp}/a_file' is not writable"),
])
def test_bad_arguments_are_one_line_and_exit_2(fake_rates, tmp_path, capsys, argv, problem):
    (tmp_path / "a_file").write_text("a regular file, not a folder")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert cli.main(["bench-env", *argv]) == 2
    assert problem.replace("{tmp}", str(tmp_path)) in _one_error_line(capsys)
    assert fake_rates == []  # nothing measured


def test_a_missing_ray_is_one_line_naming_the_install(fake_rates, monkeypatch, capsys):
    def missing():
        raise ray_backend.BackendError("--backend ray: ray is not installed; install it with " + ray_backend.RAY_INSTALL_HINT)

    monkeypatch.setattr(ray_backend, "import_ray", missing)
    assert cli.main(["bench-env", "--backend", "ray"]) == 2
    assert "pip install 'hybrid-cola[ray]'" in _one_error_line(capsys) and fake_rates == []


def test_the_module_keeps_its_own_command_line(fake_rates, capsys):
    assert env_throughput.main(["--num-envs", "2", "--policy-steps", "10", "--repeats", "1", "--no-single"]) == 0
    assert "median over 1 rounds: 200 policy steps/s on 2 envs in 2 workers" in capsys.readouterr().out
