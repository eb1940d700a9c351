"""`CollabVecEnv` with Ray actors against local worker processes: the same observations, rewards,
dones, logs and counters; worker errors and dead actors; training on Ray and resuming locally
(on a local Ray instance of 2 CPUs; skipped where ray is not installed)."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import replace

import numpy as np
import pytest
import torch

from hybrid_cola.learning import checkpoints as ck
from hybrid_cola.learning import train as tr
from hybrid_cola.learning import train_config as tc
from hybrid_cola.learning.env import CollabEnvConfig
from hybrid_cola.learning.vec_env import CollabVecEnv, WorkerError
from hybrid_cola.parallel import ray_backend

pytestmark = pytest.mark.slow  # env start-ups and a Ray instance: tens of seconds

SHORT = CollabEnvConfig(duration_s=0.2)  # 10 policy steps: the rollouts cross an episode end


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.WARNING)
    yield ray
    ray.shutdown()


def _rollout(env: CollabVecEnv, steps: int, seed: int) -> list:
    """Everything the env returns over a reset and `steps` random steps, then its counters."""
    gen = torch.Generator().manual_seed(seed)
    out = [dict(env.reset_all(1).items())]
    for _ in range(steps):
        obs, rewards, dones, extras = env.step(0.2 * torch.randn(env.num_envs, env.num_actions, generator=gen))
        out.append((dict(obs.items()), rewards, dones, extras["time_outs"], extras["log"]))
    out.append(env.counters())
    return out


def _assert_equal(a, b) -> None:
    if isinstance(a, dict):
        assert sorted(a) == sorted(b)
        for k in a:
            _assert_equal(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _assert_equal(x, y)
    elif isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and torch.equal(a, b)
    else:
        np.testing.assert_array_equal(a, b)


def test_ray_actors_step_exactly_as_local_workers(ray_instance):
    """3 envs in 2 workers (envs 0, 1 in the first) for 12 steps, across the 0.2 s episode end."""
    local = CollabVecEnv(SHORT, num_envs=3, num_workers=2)
    try:
        expected = _rollout(local, 12, seed=3)
    finally:
        local.close()
    env = CollabVecEnv(SHORT, num_envs=3, num_workers=2, backend="ray")
    try:
        assert env.worker_envs == [(0, 1), (2,)] and env._procs == []
        info = env.backend_info()
        assert (info["backend"], info["workers"], info["ray"]["cluster_cpus"]) == ("ray", 2, 2)
        got = _rollout(env, 12, seed=3)
        _assert_equal(got, expected)
        assert any("/episode/length_s" in step[4] for step in got[1:-1])  # an episode ended in the rollout
        env.set_counters(np.array([[7, 0, 1], [8, 0, 2], [9, 0, 3]]))
        assert env.counters()[:, 0].tolist() == [7, 8, 9]
    finally:
        env.close()
    assert ray_instance.is_initialized()  # the env used the session it found and left it running


def test_a_worker_exception_on_ray_names_the_env_and_closes_the_env(ray_instance):
    env = CollabVecEnv(SHORT, num_envs=2, backend="ray")
    bad = torch.zeros(2, 33)
    bad[1, 0] = float("nan")
    with pytest.raises(WorkerError, match=r"^learning env 1 failed: ValueError: residual action contains NaN"):
        env.step(bad)
    with pytest.raises(RuntimeError, match="closed"):
        env.step(torch.zeros(2, 33))


def _wait_until_dead(ray, actor, timeout_s: float) -> None:
    """`ray.kill` is asynchronous: a call sent just after it may still be answered. Poll the actor
    until a call fails with RayActorError, at most `timeout_s` seconds."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            ray.get(actor.__ray_ready__.remote(), timeout=timeout_s)
        except ray.exceptions.RayActorError:
            return
        time.sleep(0.05)
    pytest.fail(f"the killed Ray actor still answered after {timeout_s} s")


def test_a_dead_actor_is_a_one_line_worker_error(ray_instance):
    env = CollabVecEnv(SHORT, num_envs=2, backend="ray")
    try:
        actor = env._workers._actors[1]
        ray_instance.kill(actor)
        _wait_until_dead(ray_instance, actor, timeout_s=60.0)
        with pytest.raises(WorkerError, match=r"^learning env 1 failed: Ray actor of envs 1 failed: \w+") as exc:
            env.step(torch.zeros(2, 33))
        assert "\n" not in str(exc.value)
    finally:
        env.close()


def test_more_workers_than_cluster_cpus_is_refused(ray_instance):
    with pytest.raises(ray_backend.BackendError, match="3 env workers of one CPU each need 3 CPUs, the Ray cluster at .* has 2"):
        CollabVecEnv(SHORT, num_envs=3, num_workers=3, backend="ray")


TINY = tc.NetworkConfig(hidden_dims=(16,))
TEACHER = tc.TeacherTrainConfig(iterations=3, num_envs=2, num_steps_per_env=4, checkpoint_every_s=0.0,
                                env=CollabEnvConfig(duration_s=0.3), actor=TINY, critic=TINY, ppo=tc.PPOConfig(),
                                bc_iterations=0, restart_every_iterations=2)


def test_training_on_ray_resumed_locally_equals_a_local_run(ray_instance, tmp_path):
    """2 iterations on Ray actors, the third after a local resume: the losses and parameters of a
    3-iteration run on local workers, bit for bit; config.json and the checkpoints say which ran."""
    full = tr.train(TEACHER, tmp_path / "local", progress=False, store_code_state=False)
    part = tr.train(replace(TEACHER, iterations=2), tmp_path / "mixed", progress=False, store_code_state=False,
                    backend="ray")
    assert json.loads((tmp_path / "mixed" / "config.json").read_text())["backend"]["backend"] == "ray"
    assert ck.load_training_checkpoint(ck.latest_checkpoint(tmp_path / "mixed"))["backend"]["backend"] == "ray"
    resumed = tr.train(TEACHER, tmp_path / "mixed", resume=True, progress=False, store_code_state=False)
    assert {**part.losses, **resumed.losses} == full.losses
    a = ck.load_training_checkpoint(ck.latest_checkpoint(tmp_path / "local"))
    b = ck.load_training_checkpoint(ck.latest_checkpoint(tmp_path / "mixed"))
    assert a["iteration"] == b["iteration"] == 3 and b["backend"] == {"backend": "local", "workers": 2}
    for name, tensor in a["runner"]["actor_state_dict"].items():
        assert torch.equal(tensor, b["runner"]["actor_state_dict"][name]), name
    assert torch.equal(a["env_counters"], b["env_counters"])
    assert json.loads((tmp_path / "mixed" / "config.json").read_text())["backend"]["backend"] == "local"
