"""The env-throughput benchmark's argument checks (the measurement itself is a benchmark, not a test)."""

from __future__ import annotations

import pytest

from hybrid_cola.bench import env_throughput as bench_env


@pytest.mark.parametrize("argv, problem", [
    (["--num-envs", "0"], "--num-envs and --repeats must be >= 1"),
    (["--repeats", "0"], "--num-envs and --repeats must be >= 1"),
    (["--num-envs", "2", "8", "--policy-steps", "4"], "--policy-steps must be >= every --num-envs"),
    (["--num-envs", "2", "8", "--num-workers", "3"], "--num-workers must be in [1, --num-envs]"),
    (["--action-std", "nan"], "--action-std must be finite and >= 0"),
])
def test_bad_arguments_are_usage_errors_naming_the_option(argv, problem, capsys):
    with pytest.raises(SystemExit) as exc:
        bench_env.main(argv)
    assert exc.value.code == 2 and problem in capsys.readouterr().err
