"""Training: rsl_rl configs from the typed ones, 2-iteration PPO and distillation runs on tiny networks,
bit-identical results for any checkpoint interval and after a kill + resume, the fallback to an intact
checkpoint, checkpoint files and their errors, failed writes, quiet workers, the `train` CLI's configs."""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
from dataclasses import replace

import numpy as np
import pytest
import torch

from hybrid_cola import cli
from hybrid_cola.learning import checkpoints as ck
from hybrid_cola.learning import policy as policy_mod
from hybrid_cola.learning import run_files
from hybrid_cola.learning import train as tr
from hybrid_cola.learning import train_config as tc
from hybrid_cola.learning.env import CollabEnvConfig

pytestmark = pytest.mark.slow  # tens of seconds (CI runs it; `-m "not slow"` leaves it out)

ENV = CollabEnvConfig(duration_s=0.3)  # 15 policy steps: the rollouts cross episode ends
TINY = tc.NetworkConfig(hidden_dims=(16,))
# segments of 2 iterations: the envs restart after iterations 2, 4, ...; checkpoints at every boundary
TEACHER = tc.TeacherTrainConfig(iterations=2, num_envs=2, num_steps_per_env=4, checkpoint_every_s=0.0, env=ENV,
                                actor=TINY, critic=TINY, ppo=tc.PPOConfig(), bc_iterations=0,
                                restart_every_iterations=2)


@pytest.fixture(scope="module")
def vec_env():
    from hybrid_cola.learning.vec_env import CollabVecEnv

    env = CollabVecEnv(ENV, num_envs=2)
    yield env
    env.close()


@pytest.fixture(scope="module")
def teacher_run(vec_env, tmp_path_factory):
    """3 uninterrupted iterations: an env restart and a checkpoint after iteration 2, a checkpoint after 3."""
    run_dir = tmp_path_factory.mktemp("teacher")
    summary = tr.train(replace(TEACHER, iterations=3), run_dir, env=vec_env, progress=False, store_code_state=False)
    return run_dir, summary


def _state(run_dir):
    return ck.load_training_checkpoint(ck.latest_checkpoint(run_dir))


def _assert_same_training_state(a: dict, b: dict) -> None:
    """Bit-identical networks, optimiser state, RNG states and env counters of two training checkpoints."""
    assert a["iteration"] == b["iteration"]
    for key in ("actor_state_dict", "critic_state_dict"):
        for name, tensor in a["runner"][key].items():
            assert torch.equal(tensor, b["runner"][key][name]), f"{key}.{name}"
    opt_a, opt_b = a["runner"]["optimizer_state_dict"], b["runner"]["optimizer_state_dict"]
    assert opt_a["param_groups"] == opt_b["param_groups"]
    for k, state in opt_a["state"].items():
        assert all(torch.equal(v, opt_b["state"][k][n]) for n, v in state.items()), f"optimizer state {k}"
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"])
    assert torch.equal(a["rng"]["numpy"]["keys"], b["rng"]["numpy"]["keys"])
    assert torch.equal(a["env_counters"], b["env_counters"])


def _kill_at(monkeypatch, iteration: int) -> None:
    """Make `train` die (KeyboardInterrupt, as a kill would) when it starts iteration `iteration`."""
    original = tr._Run.iteration

    def iteration_or_die(self, obs, it, start_it, log_file):
        if it == iteration:
            raise KeyboardInterrupt
        return original(self, obs, it, start_it, log_file)

    monkeypatch.setattr(tr._Run, "iteration", iteration_or_die)


# -- configs -----------------------------------------------------------------------------------------
def test_rsl_rl_dicts_carry_the_release_values():
    cfg = tc.TeacherTrainConfig(num_envs=2, ppo=tc.PPOConfig(), num_steps_per_env=24, actor=tc.NetworkConfig())
    d = tc.ppo_runner_cfg(cfg)
    alg = d["algorithm"]
    assert (alg["class_name"], alg["learning_rate"], alg["schedule"], alg["desired_kl"]) == ("PPO", 1e-4, "adaptive", 0.01)
    assert (alg["entropy_coef"], alg["clip_param"], alg["num_learning_epochs"], alg["num_mini_batches"]) == (0.005, 0.2, 5, 4)
    assert d["num_steps_per_env"] == 24 and d["obs_groups"] == {"actor": ["teacher"], "critic": ["critic"]}
    assert d["actor"]["hidden_dims"] == [512, 256, 128] and d["actor"]["activation"] == "elu"
    assert d["actor"]["distribution_cfg"]["init_std"] == 0.3 and "distribution_cfg" not in d["critic"]
    meta = policy_mod.PolicyMeta("teacher", 1290, 33, (64,), "elu", True, "follower", 10, 0.02,
                                 CollabEnvConfig().action)
    s = tc.distillation_runner_cfg(tc.StudentTrainConfig(num_envs=2, teacher="t.pt"), meta)
    assert (s["algorithm"]["class_name"], s["algorithm"]["learning_rate"], s["algorithm"]["num_learning_epochs"],
            s["algorithm"]["gradient_length"]) == ("Distillation", 1e-3, 2, 15)
    assert s["obs_groups"] == {"student": ["student"], "teacher": ["teacher"]} and s["teacher"]["hidden_dims"] == [64]
    with pytest.raises(ValueError, match="num_mini_batches"):
        tc.PPOConfig(num_mini_batches=0)
    with pytest.raises(ValueError, match="teacher"):
        tc.StudentTrainConfig(num_envs=2)
    assert tc.config_from_dict(tc.TeacherTrainConfig, tc.config_to_dict(TEACHER)) == TEACHER


# -- PPO ---------------------------------------------------------------------------------------------
def test_two_iteration_ppo_run_writes_checkpoints_logs_and_a_policy(vec_env, tmp_path):
    summary = tr.train(TEACHER, tmp_path, env=vec_env, progress=False, store_code_state=False)
    assert sorted(summary.losses) == [0, 1]
    assert all(np.isfinite(v) for losses in summary.losses.values() for v in losses.values())
    assert [p.name for p in summary.checkpoints] == ["model_000002.pt"]  # the boundary after iteration 2 = the end
    assert list(tmp_path.glob("events.out.tfevents.*")), "TensorBoard event file"
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["kind"] == "teacher" and config["config"]["num_steps_per_env"] == 4
    assert config["rsl_rl"]["algorithm"]["learning_rate"] == 1e-4
    ckpt = _state(tmp_path)
    assert ckpt["iteration"] == 2 and ckpt["env_counters"].shape == (2, 3)
    assert int(ckpt["runner"]["actor_state_dict"]["obs_normalizer.count"]) == 2 * 2 * 4  # 2 updates x 8 samples
    net = policy_mod.load_policy_file(summary.policy_path)
    assert (net.meta.obs_group, net.meta.obs_dim, net.meta.role, net.meta.history) == ("teacher", 1290, "follower", 10)
    # the output layer starts at 1 % of its default scale: the policy begins as the WBC alone
    with torch.no_grad():  # on episode starts (states the observation normaliser has seen)
        actions = net(vec_env.reset_all(0)["teacher"])
    assert float(actions.abs().max()) < 0.05


def test_resume_after_a_kill_continues_exactly(vec_env, teacher_run, tmp_path, monkeypatch):
    full_dir, full = teacher_run
    _kill_at(monkeypatch, 2)  # killed in the third iteration, after the checkpoint at the boundary 2
    with pytest.raises(KeyboardInterrupt):
        tr.train(replace(TEACHER, iterations=3), tmp_path, env=vec_env, progress=False, store_code_state=False)
    monkeypatch.undo()
    assert ck.latest_checkpoint(tmp_path).name == "model_000002.pt"
    (tmp_path / "checkpoints" / "model_000003.pt.tmp999").write_bytes(b"half-written")  # a write the kill cut
    torch.manual_seed(12345)  # a new process: other RNG states, envs in other episodes
    np.random.seed(7)
    vec_env.step(torch.randn(2, 33))
    resumed = tr.train(replace(TEACHER, iterations=3), tmp_path, env=vec_env, resume=True, progress=False,
                       store_code_state=False)
    assert resumed.start_iteration == 2 and sorted(resumed.losses) == [2]
    assert resumed.losses[2] == full.losses[2]  # the same third iteration, bit for bit
    a, b = _state(full_dir), _state(tmp_path)
    assert a["iteration"] == b["iteration"] == 3
    _assert_same_training_state(a, b)


def test_the_checkpoint_interval_does_not_change_what_is_trained(vec_env, teacher_run, tmp_path):
    """teacher_run checkpoints at every boundary (checkpoint_every_s 0); this run only at its end:
    the same envs restarts (after iteration 2), so the same parameters, bit for bit."""
    full_dir, full = teacher_run
    rare = tr.train(replace(TEACHER, iterations=3, checkpoint_every_s=1e6), tmp_path, env=vec_env, progress=False,
                    store_code_state=False)
    assert rare.losses == full.losses
    _assert_same_training_state(_state(full_dir), _state(tmp_path))
    assert [p.name for p in rare.checkpoints] == ["model_000003.pt"]
    assert sorted(p.name for p in (full_dir / "checkpoints").glob("model_*.pt")) == ["model_000002.pt", "model_000003.pt"]
    # the checkpoint holds tensors and plain data only: it loads with weights_only
    ckpt = torch.load(ck.latest_checkpoint(tmp_path), weights_only=True)
    assert ckpt["format"] == ck.TRAIN_FORMAT and isinstance(ckpt["rng"]["python"]["internal"], torch.Tensor)


def test_resume_falls_back_to_the_newest_intact_checkpoint(vec_env, teacher_run, tmp_path, capsys):
    full_dir, full = teacher_run
    run_dir = tmp_path / "run"
    shutil.copytree(full_dir, run_dir)
    newest = run_dir / "checkpoints" / "model_000003.pt"
    data = newest.read_bytes()
    newest.write_bytes(data[: len(data) // 2])  # truncated (a disk that lost its tail)
    path, ckpt = ck.resume_checkpoint(run_dir)
    err = capsys.readouterr().err
    assert path.name == "model_000002.pt" and ckpt["iteration"] == 2
    assert err.count("\n") == 1 and "warning" in err and str(newest) in err and "truncated" in err
    # the run resumed from it ends as the uninterrupted one, bit for bit
    resumed = tr.train(replace(TEACHER, iterations=3), run_dir, env=vec_env, resume=True, progress=False,
                       store_code_state=False)
    assert resumed.start_iteration == 2 and resumed.losses[2] == full.losses[2]
    _assert_same_training_state(_state(full_dir), _state(run_dir))
    # none intact: an error naming the folder and the files
    for p in (run_dir / "checkpoints").glob("model_*.pt"):
        p.write_bytes(b"")
    with pytest.raises(policy_mod.CheckpointError, match="no intact checkpoint in .*model_000003.pt is corrupt"):
        ck.resume_checkpoint(run_dir)


def test_resume_rejects_a_changed_config_and_a_corrupt_checkpoint(vec_env, teacher_run, tmp_path):
    run_dir, _ = teacher_run
    with pytest.raises(ValueError, match=r"env\.role"):
        tr.train(replace(TEACHER, iterations=4, env=replace(ENV, role="leader")), run_dir, resume=True,
                 env=vec_env, progress=False)
    with pytest.raises(ValueError, match="no checkpoint"):
        tr.train(TEACHER, tmp_path, resume=True, env=vec_env, progress=False)
    bad = tmp_path / "checkpoints" / "model_000005.pt"
    bad.parent.mkdir()
    bad.write_bytes(b"\x00garbage\xff" * 10)
    with pytest.raises(policy_mod.CheckpointError, match=str(bad)):
        tr.train(TEACHER, tmp_path, resume=True, env=vec_env, progress=False)
    # a total below the run's iteration is refused before anything is written; equal: nothing to do
    config = run_dir / "config.json"
    before = (config.read_bytes(), config.stat().st_mtime_ns)
    with pytest.raises(ValueError, match="--iterations 2 is below the iteration 3 of .*model_000003.pt"):
        tr.train(replace(TEACHER, iterations=2), run_dir, resume=True, env=vec_env, progress=False)
    done = tr.train(replace(TEACHER, iterations=3), run_dir, resume=True, env=vec_env, progress=False)
    assert (done.start_iteration, done.end_iteration, done.checkpoints, done.losses) == (3, 3, [], {})
    assert (config.read_bytes(), config.stat().st_mtime_ns) == before
    with pytest.raises(ValueError, match="restart_every_iterations"):  # part of the trained result: fixed
        tr.train(replace(TEACHER, iterations=4, restart_every_iterations=3), run_dir, resume=True, env=vec_env,
                 progress=False)


def test_export_policy_checkpoint_equals_the_run_policy(teacher_run, tmp_path):
    run_dir, _ = teacher_run
    out = ck.export_policy_checkpoint(ck.latest_checkpoint(run_dir), tmp_path / "teacher.pt")
    a = torch.load(out, weights_only=True)
    b = torch.load(run_dir / "policy.pt", weights_only=True)
    assert a["format"] == "hybrid-cola-policy-v1" and a["obs_group"] == "teacher"
    assert a["network"] == {"kind": "mlp", "hidden_dims": [16]} and "hidden_dims" not in a
    assert a.keys() == b.keys() and all(torch.equal(v, b["state_dict"][k]) for k, v in a["state_dict"].items())


# -- behaviour-cloning start -------------------------------------------------------------------------
def test_bc_start_clones_the_expert_then_ppo_and_resumes_exactly_across_the_switch(vec_env, tmp_path):
    cfg = replace(TEACHER, iterations=3, bc_iterations=2, restart_every_iterations=1)
    full = tr.train(cfg, tmp_path / "full", env=vec_env, progress=False, store_code_state=False)
    assert set(full.losses[0]) == set(full.losses[1]) == {"behaviour_cloning", "value", "dataset"}
    assert [full.losses[k]["dataset"] for k in (0, 1)] == [8.0, 16.0]  # DAgger aggregates: 2 envs x 4 steps each
    assert (tmp_path / "full" / "policy_bc.pt").is_file()  # the cloned teacher, kept at the switch to PPO
    assert "surrogate" in full.losses[2] and "behaviour_cloning" not in full.losses[2]  # PPO from iteration 2
    # the BC iterations ran at the BC learning rate, PPO at its own (they share one optimiser)
    lr = _state(tmp_path / "full")["runner"]["optimizer_state_dict"]["param_groups"][0]["lr"]
    assert lr <= 1.5e-4 < tc.BCConfig().learning_rate  # PPO's adaptive lr (1e-4, one KL step), not BC's 1e-3
    # killed after the first BC iteration, resumed: the same PPO iteration bit for bit
    tr.train(replace(cfg, iterations=1), tmp_path / "cut", env=vec_env, progress=False, store_code_state=False)
    resumed = tr.train(cfg, tmp_path / "cut", env=vec_env, resume=True, progress=False, store_code_state=False)
    assert resumed.losses[1] == full.losses[1] and resumed.losses[2] == full.losses[2]
    # PPO regularised towards the expert: extra BC steps after each PPO update, the dataset keeps growing
    reg = replace(cfg, bc=tc.BCConfig(ppo_regularisation=1.0))
    out = tr.train(reg, tmp_path / "reg", env=vec_env, progress=False, store_code_state=False)
    assert "expert_regularisation" in out.losses[2] and "expert_regularisation" not in full.losses[2]
    assert _state(tmp_path / "reg")["dataset"]["added"] == 3 * 8


def test_init_from_a_teacher_checkpoint_and_a_critic_warmup_leave_the_actor_as_loaded(vec_env, teacher_run, tmp_path):
    """A run started from a checkpoint (init_from) has its actor and critic; critic warm-up iterations
    change only the critic; PPO iterations after them change the actor too."""
    run_dir, _ = teacher_run
    source = run_dir / "checkpoints" / "model_000003.pt"
    start = ck.load_training_checkpoint(source)["runner"]
    cfg = replace(TEACHER, iterations=2, init_from=str(source), critic_warmup_iterations=1, restart_every_iterations=1)
    out = tr.train(cfg, tmp_path / "ft", env=vec_env, progress=False, store_code_state=False)
    assert set(out.losses[0]) == {"value"} and "surrogate" in out.losses[1]
    ckpts = sorted((tmp_path / "ft" / "checkpoints").iterdir())
    after_warmup = torch.load(ckpts[0], weights_only=True)["runner"]
    after_ppo = torch.load(ckpts[1], weights_only=True)["runner"]
    for k, v in start["actor_state_dict"].items():  # weights, std and the observation normaliser
        assert torch.equal(after_warmup["actor_state_dict"][k], v), k
    assert not all(torch.equal(after_warmup["critic_state_dict"][k], v) for k, v in start["critic_state_dict"].items())
    assert not all(torch.equal(after_ppo["actor_state_dict"][k], v) for k, v in start["actor_state_dict"].items())
    # joint_action_std: the 29 joint-target dims start with that std, the command dims keep theirs
    quiet = replace(cfg, iterations=1, joint_action_std=0.005)
    tr.train(quiet, tmp_path / "quiet", env=vec_env, progress=False, store_code_state=False)
    std = torch.load(tmp_path / "quiet" / "checkpoints" / "model_000001.pt", weights_only=True)["runner"][
        "actor_state_dict"]["distribution.std_param"]
    assert torch.equal(std[:29], torch.full((29,), 0.005)) and torch.equal(std[29:], start["actor_state_dict"]["distribution.std_param"][29:])
    with pytest.raises(ValueError, match="joint_action_std"):
        replace(TEACHER, joint_action_std=0.0)
    # a checkpoint whose networks differ is refused, naming the field
    wide = replace(cfg, actor=tc.NetworkConfig(hidden_dims=(32,)))
    with pytest.raises(policy_mod.CheckpointError, match="differs in actor"):
        tr.train(wide, tmp_path / "wide", env=vec_env, progress=False, store_code_state=False)
    with pytest.raises(ValueError, match="critic_warmup_iterations"):
        replace(TEACHER, critic_warmup_iterations=-1)


def test_resuming_off_a_segment_boundary_warns(vec_env, teacher_run, tmp_path, capsys):
    """The teacher run's last checkpoint (iteration 3, segments of 2) is no boundary: extending it says so."""
    import shutil

    run_dir, _ = teacher_run
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy, ignore=shutil.ignore_patterns(".lock"))
    tr.train(replace(TEACHER, iterations=4), copy, resume=True, env=vec_env, progress=False, store_code_state=False)
    assert "is not at a segment boundary" in capsys.readouterr().err


def test_a_frozen_actor_normaliser_keeps_the_loaded_statistics_through_ppo(vec_env, teacher_run, tmp_path):
    run_dir, _ = teacher_run
    source = run_dir / "checkpoints" / "model_000003.pt"
    start = ck.load_training_checkpoint(source)["runner"]["actor_state_dict"]
    cfg = replace(TEACHER, iterations=2, init_from=str(source), restart_every_iterations=1)
    frozen = tr.train(replace(cfg, freeze_actor_normaliser=True), tmp_path / "frozen", env=vec_env, progress=False,
                      store_code_state=False)
    free = tr.train(cfg, tmp_path / "free", env=vec_env, progress=False, store_code_state=False)
    for summary in (frozen, free):
        assert all("surrogate" in losses for losses in summary.losses.values())
    after = {name: torch.load(tmp_path / name / "checkpoints" / "model_000002.pt", weights_only=True)["runner"][
        "actor_state_dict"] for name in ("frozen", "free")}
    for k in ("obs_normalizer._mean", "obs_normalizer._var", "obs_normalizer.count"):
        assert torch.equal(after["frozen"][k], start[k]), k
    assert int(after["free"]["obs_normalizer.count"]) == int(start["obs_normalizer.count"]) + 2 * 2 * 4
    assert not torch.equal(after["frozen"]["mlp.0.weight"], start["mlp.0.weight"])  # the weights still learn
    with pytest.raises(ValueError, match="freeze_actor_normaliser"):
        replace(TEACHER, freeze_actor_normaliser=True)


# -- distillation ------------------------------------------------------------------------------------
def test_two_iteration_distillation_clones_the_teacher(vec_env, teacher_run, tmp_path):
    run_dir, _ = teacher_run
    teacher_file = run_dir / "policy.pt"
    cfg = tc.StudentTrainConfig(iterations=2, num_envs=2, num_steps_per_env=4, checkpoint_every_s=0.0, env=ENV,
                                teacher=str(teacher_file),
                                student=tc.NetworkConfig(hidden_dims=(16,), init_std=0.1, obs_normalization=False),
                                distillation=tc.DistillationConfig(learning_rate=1e-2, gradient_length=4))
    obs = vec_env.reset_all(0)
    teacher = policy_mod.load_policy_file(teacher_file)
    summary = tr.train(cfg, tmp_path, env=vec_env, progress=False, store_code_state=False)
    losses = [summary.losses[i]["behavior"] for i in (0, 1)]
    assert all(np.isfinite(losses))  # each is on its own rollout: the cloning check is on fixed states below
    ckpt = _state(tmp_path)
    teacher_state = torch.load(teacher_file, weights_only=True)["state_dict"]
    assert all(torch.equal(v, ckpt["runner"]["teacher_state_dict"][k]) for k, v in teacher_state.items())
    student = policy_mod.load_policy_file(summary.policy_path)
    assert (student.meta.obs_group, student.meta.obs_dim, student.meta.history) == ("student", 2675, 25)
    with torch.no_grad():  # the target is the teacher's action on the state the student visits
        target = teacher(obs["teacher"])
        err = float(((student(obs["student"]) - target) ** 2).mean())
    assert err < 0.5 * losses[0]
    leader = replace(cfg, env=replace(ENV, role="leader"))
    with pytest.raises(policy_mod.CheckpointError, match="leader teacher"):
        tr.train(leader, tmp_path / "leader", env=None, progress=False)


def test_a_transformer_student_on_10_frames_trains_runs_and_resumes_only_as_itself(teacher_run, tmp_path):
    """`train student --network transformer --history 10` on the smallest settings: its policy file
    holds the trained rsl_rl student and runs as a controller; a resume that changes either is refused."""
    from hybrid_cola.learning.networks import TRANSFORMER_CLASS, TransformerSizes
    from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim

    teacher_file = teacher_run[0] / "policy.pt"
    run_dir = tmp_path / "run"
    parser = cli.build_parser()
    args = parser.parse_args(["train", "student", "--teacher", str(teacher_file), "--network", "transformer",
                              "--history", "10", "--run-dir", str(run_dir)])
    cfg = cli.train_config_from_args(args)
    assert (cfg.student.kind, cfg.student.transformer, cfg.env.student_history) == ("transformer", TransformerSizes(), 10)
    sizes = TransformerSizes(d_model=16, num_heads=2, num_layers=2, ff_dim=32, readout_ff_dim=24)
    small = replace(cfg, iterations=2, num_envs=2, num_steps_per_env=4, checkpoint_every_s=0.0,
                    env=replace(ENV, student_history=10), student=replace(cfg.student, transformer=sizes),
                    distillation=tc.DistillationConfig(learning_rate=1e-2, gradient_length=4))
    summary = tr.train(small, run_dir, env=None, progress=False, store_code_state=False)
    assert all(np.isfinite(summary.losses[i]["behavior"]) for i in (0, 1))
    rsl = json.loads((run_dir / "config.json").read_text())["rsl_rl"]["student"]
    assert (rsl["class_name"], rsl["num_frames"], rsl["d_model"]) == (TRANSFORMER_CLASS, 10, 16)
    header = torch.load(summary.policy_path, weights_only=True)
    assert header["network"] == {"kind": "transformer", **sizes.to_dict()}
    assert (header["history"], header["obs_dim"]) == (10, 1070)
    # the policy file's network is the trained student (the rsl_rl model of the run's dict and checkpoint)
    from rsl_rl.utils import resolve_class
    from tensordict import TensorDict

    x = torch.randn(4, 1070, generator=torch.Generator().manual_seed(0))
    obs = TensorDict({"student": x}, batch_size=[4])
    model_cls, model_cfg = resolve_class(rsl)
    model = model_cls(obs, {"student": ["student"]}, "student", 33, **model_cfg)
    model.load_state_dict(_state(run_dir)["runner"]["student_state_dict"], strict=True)
    net = policy_mod.load_policy_file(summary.policy_path)
    with torch.no_grad():
        torch.testing.assert_close(net(x), model(obs), rtol=0, atol=0)
    # it runs as a controller (the registered names want 25 transformer frames or an MLP)
    ctrl = policy_mod.PolicyController("student", net)
    sim = EpisodeSim(EpisodeConfig(controller="wbc", scenario="straight", object="box", seed=0, duration_s=0.2,
                                   suite="collab"), controller=ctrl)
    while not sim.physics_step():
        pass
    assert not sim.result().fell and ctrl.action.shape == (33,) and np.isfinite(ctrl.action).all()
    for name, want in (("student-transformer", "(transformer, 25 frames)"), ("student-h10", "(mlp, 10 frames)")):
        message = f"holds a follower student (transformer, 10 frames), '{name}' needs a follower student {want}"
        with pytest.raises(policy_mod.CheckpointError, match=re.escape(message)):
            policy_mod.make_policy_controller(name, summary.policy_path)
    # resume: the run's config (kind, sizes, history) comes back; a changed kind or history is refused
    args = parser.parse_args(["train", "student", "--run-dir", str(run_dir), "--resume"])
    assert cli.train_config_from_args(args) == small
    for flags, field in ((["--history", "25"], r"env\.student_history"), (["--network", "mlp"], r"student\.kind")):
        args = parser.parse_args(["train", "student", "--run-dir", str(run_dir), "--resume", "--iterations", "3", *flags])
        with pytest.raises(ValueError, match=f"the config differs in {field} "):
            tr.train(cli.train_config_from_args(args), run_dir, resume=True, env=None, progress=False)


def test_a_student_run_saved_without_the_network_kind_resumes_as_an_mlp(teacher_run, tmp_path):
    teacher_file = str(teacher_run[0] / "policy.pt")
    args = cli.build_parser().parse_args(["train", "student", "--teacher", teacher_file, "--run-dir", str(tmp_path)])
    cfg = cli.train_config_from_args(args)
    assert cfg.student == tc.STUDENT_NETWORK and cfg.student.kind == "mlp" and cfg.env.student_history == 25
    # a run whose saved config predates NetworkConfig.kind resumes as the MLP it is
    saved = tc.config_to_dict(replace(cfg, iterations=10))
    del saved["student"]["kind"], saved["student"]["transformer"]
    _fake_run(tmp_path / "old", "student", saved)
    args = cli.build_parser().parse_args(["train", "student", "--run-dir", str(tmp_path / "old"), "--resume"])
    old = cli.train_config_from_args(args)
    assert old.student.kind == "mlp"
    done = tr.train(old, tmp_path / "old", resume=True, env=None, progress=False)
    assert (done.start_iteration, done.end_iteration) == (10, 10)  # nothing to do: the config matched
    with pytest.raises(ValueError, match=r"the config differs in student\.kind"):
        tr.train(replace(old, student=replace(old.student, kind="transformer")), tmp_path / "old", resume=True,
                 env=None, progress=False)


# -- policy files, the registry, the CLI -------------------------------------------------------------
def test_corrupt_or_missing_checkpoint_is_a_clear_error_naming_the_file(tmp_path, monkeypatch, capsys):
    bad = tmp_path / "student.pt"
    bad.write_bytes(b"PK\x03\x04 not a torch file \x00\xff" * 8)
    with pytest.raises(policy_mod.CheckpointError, match=f"checkpoint {bad} is corrupt"):
        policy_mod.load_policy_file(bad)
    monkeypatch.setattr(policy_mod, "CHECKPOINT_DIR", tmp_path)
    from hybrid_cola.registry import CONTROLLERS, make_controller

    assert {"teacher", "student", "student-leader"} <= set(CONTROLLERS)
    with pytest.raises(ValueError, match=str(bad)):
        make_controller("student")
    with pytest.raises(ValueError, match=f"{tmp_path / 'teacher.pt'} not found"):
        make_controller("teacher")
    rc = cli.main(["run", "--controller", "student", "--duration", "0.1"])
    err = capsys.readouterr().err
    assert rc == cli.EXIT_INTERNAL and err.count("\n") == 1 and str(bad) in err
    # the suites' default set: a missing file leaves its controller out, a corrupt one is an error naming it
    from hybrid_cola.registry import available_controllers

    with pytest.raises(ValueError, match=str(bad)):
        available_controllers()
    bad.unlink()
    assert not {"teacher", "student", "student-leader", "teacher-leader"} & set(available_controllers())


def test_cli_train_configs_and_resume_overrides(teacher_run, tmp_path):
    run_dir, _ = teacher_run
    parser = cli.build_parser()
    args = parser.parse_args(["train", "teacher", "--role", "leader", "--iterations", "7", "--num-envs", "3",
                              "--seed", "4", "--run-dir", str(tmp_path)])
    cfg = cli.train_config_from_args(args)
    assert isinstance(cfg, tc.TeacherTrainConfig)
    assert (cfg.iterations, cfg.num_envs, cfg.seed, cfg.env.seed, cfg.env.role) == (7, 3, 4, 4, "leader")
    assert cfg.actor.hidden_dims == (256, 128, 64) and cfg.checkpoint_every_s == 300.0 and cfg.bc_iterations == 500
    assert cfg.restart_every_iterations == 100
    args = parser.parse_args(["train", "teacher", "--restart-every", "25", "--run-dir", str(tmp_path)])
    assert cli.train_config_from_args(args).restart_every_iterations == 25
    args = parser.parse_args(["train", "teacher", "--bc-iterations", "0", "--run-dir", str(tmp_path)])
    assert cli.train_config_from_args(args).bc_iterations == 0
    args = parser.parse_args(["train", "teacher", "--ppo-regularisation", "0.5", "--run-dir", str(tmp_path)])
    assert cli.train_config_from_args(args).bc.ppo_regularisation == 0.5
    ckpt = run_dir / "checkpoints" / "model_000003.pt"
    args = parser.parse_args(["train", "teacher", "--init-from", str(ckpt), "--critic-warmup-iterations", "20",
                              "--bc-iterations", "0", "--run-dir", str(tmp_path)])
    cfg = cli.train_config_from_args(args)
    assert (cfg.init_from, cfg.critic_warmup_iterations, cfg.bc_iterations) == (str(ckpt), 20, 0)
    args = parser.parse_args(["train", "teacher", "--joint-action-std", "0.005", "--run-dir", str(tmp_path)])
    assert cli.train_config_from_args(args).joint_action_std == 0.005
    args = parser.parse_args(["train", "teacher", "--ppo-learning-rate", "1e-4", "--ppo-epochs", "2", "--ppo-mini-batches",
                              "1", "--replan-masked-exploration", "--run-dir", str(tmp_path)])
    cfg = cli.train_config_from_args(args)
    assert (cfg.ppo.learning_rate, cfg.ppo.num_learning_epochs, cfg.ppo.num_mini_batches) == (1e-4, 2, 1)
    assert cfg.ppo.schedule == "fixed" and cfg.ppo.clip_param == 0.2 and cfg.replan_masked_exploration
    args = parser.parse_args(["train", "teacher", "--init-from", str(run_dir / "checkpoints" / "model_000003.pt"),
                              "--freeze-actor-normaliser", "--run-dir", str(tmp_path)])
    assert cli.train_config_from_args(args).freeze_actor_normaliser
    args = parser.parse_args(["train", "teacher", "--freeze-actor-normaliser", "--run-dir", str(tmp_path)])
    with pytest.raises(ValueError, match="freeze_actor_normaliser"):
        cli.train_config_from_args(args)
    assert cli.main(["train", "teacher", "--ppo-epochs", "0", "--run-dir", str(tmp_path)]) == cli.EXIT_USAGE
    args = parser.parse_args(["train", "teacher", "--init-from", str(tmp_path / "none.pt"), "--run-dir", str(tmp_path)])
    with pytest.raises(cli.UsageError, match="none.pt.*not found"):
        cli.train_config_from_args(args)
    args = parser.parse_args(["train", "teacher", "--reward-weight", "partner_force=0.004", "--reward-weight",
                              "termination=20", "--run-dir", str(tmp_path)])
    weights = cli.train_config_from_args(args).env.rewards
    assert (weights.partner_force, weights.termination, weights.lin_vel_tracking) == (0.004, 20.0, 1.0)
    for bad, message in (("force=1", "TERM one of lin_vel_tracking"), ("partner_force", "TERM=VALUE"),
                         ("partner_force=a", "is not a number"), ("partner_force=nan", "finite")):
        args = parser.parse_args(["train", "teacher", "--reward-weight", bad, "--run-dir", str(tmp_path)])
        with pytest.raises(cli.UsageError, match=message):
            cli.train_config_from_args(args)
    assert cli.main(["train", "teacher", "--reward-weight", "partner_force=-1", "--run-dir", str(tmp_path)]) == cli.EXIT_USAGE
    args = parser.parse_args(["train", "teacher", "--iterations", "9", "--run-dir", str(run_dir), "--resume"])
    cfg = cli.train_config_from_args(args)  # the run's config, with the new total
    assert cfg == replace(TEACHER, iterations=9)
    args = parser.parse_args(["train", "student", "--teacher", str(run_dir / "policy.pt"), "--run-dir", str(tmp_path)])
    cfg = cli.train_config_from_args(args)
    assert isinstance(cfg, tc.StudentTrainConfig) and cfg.env.role == "follower"  # the teacher's role
    assert cli.main(["train", "student", "--run-dir", str(tmp_path)]) == cli.EXIT_USAGE


def _fake_run(run_dir, kind: str, config: dict):
    """A run folder whose one checkpoint (model_000010.pt, plain data, no trained networks) has `kind` and `config`."""
    import torch

    (run_dir / "checkpoints").mkdir(parents=True)
    path = run_dir / "checkpoints" / "model_000010.pt"
    torch.save({"format": ck.TRAIN_FORMAT, "kind": kind, "iteration": 10, "runner": {}, "rng": {}, "config": config,
                "logger": {}, "env_counters": torch.zeros(2, 3)}, path)
    return path


def test_resume_checks_the_run_kind_and_names_the_checkpoint_of_a_bad_config(tmp_path):
    parser = cli.build_parser()
    teacher_config = tc.config_to_dict(TEACHER)
    _fake_run(tmp_path / "teacher", "teacher", teacher_config)
    args = parser.parse_args(["train", "student", "--run-dir", str(tmp_path / "teacher"), "--resume"])
    with pytest.raises(cli.UsageError, match=rf"^--resume: {tmp_path / 'teacher'} holds a teacher run, not a student run"):
        cli.train_config_from_args(args)
    path = _fake_run(tmp_path / "bad", "teacher", dict(teacher_config, seed=-1))
    args = parser.parse_args(["train", "teacher", "--run-dir", str(tmp_path / "bad"), "--resume"])
    with pytest.raises(cli.UsageError, match=rf"^--resume: training checkpoint {path}: bad config: "
                                             r"TeacherTrainConfig.seed must be an integer >= 0, got -1"):
        cli.train_config_from_args(args)


@pytest.mark.parametrize("field, value", [("env", "not-a-dict"), ("ppo", [1, 2]), ("actor", None)])
def test_config_from_dict_refuses_a_nested_config_that_is_not_a_dict(field, value, tmp_path):
    data = dict(tc.config_to_dict(TEACHER), **{field: value})
    with pytest.raises(ValueError, match=rf"^TeacherTrainConfig.{field} must be a dict of \w+Config fields, got "):
        tc.config_from_dict(tc.TeacherTrainConfig, data)
    env = dict(tc.config_to_dict(TEACHER)["env"], rewards=3)
    with pytest.raises(ValueError, match=r"^TeacherTrainConfig.env.rewards must be a dict of RewardWeights fields"):
        tc.config_from_dict(tc.TeacherTrainConfig, dict(tc.config_to_dict(TEACHER), env=env))
    with pytest.raises(ValueError, match="TeacherTrainConfig must be a dict"):
        tc.config_from_dict(tc.TeacherTrainConfig, "config")
    path = _fake_run(tmp_path / "run", "teacher", data)  # --init-from refuses it, naming the file
    cfg = replace(TEACHER, init_from=str(path))
    with pytest.raises(policy_mod.CheckpointError, match=rf"init_from {path}: bad config: TeacherTrainConfig.{field} must"):
        tr.train(cfg, tmp_path / "new", env=None, progress=False, store_code_state=False)


# -- failed writes -----------------------------------------------------------------------------------
def _full_disk(monkeypatch):
    """Every fsync fails as on a full disk (the atomic writers fsync each file before renaming it)."""
    def fsync(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", fsync)


def test_a_failed_write_leaves_the_old_file_and_no_tmp_and_names_the_file(vec_env, teacher_run, tmp_path,
                                                                          monkeypatch, capsys):
    run_dir, _ = teacher_run
    target = tmp_path / "policy.pt"
    shutil.copyfile(run_dir / "policy.pt", target)
    before = target.read_bytes()
    meta, state = ck.policy_meta_of(_state(run_dir))
    _full_disk(monkeypatch)
    with pytest.raises(OSError) as info:
        policy_mod.save_policy_file(target, meta, state)
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(target)
    assert target.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["policy.pt"]
    # a training run: its first write (config.json) fails, the error names it, no tmp file is left
    with pytest.raises(OSError) as info:
        tr.train(TEACHER, tmp_path / "run", env=vec_env, progress=False, store_code_state=False)
    assert info.value.filename == str(tmp_path / "run" / "config.json")
    assert not [p for p in (tmp_path / "run").rglob("*") if ".tmp" in p.name]
    # the CLI: exit 2, one line naming the file
    def full_disk_train(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "run" / "checkpoints" / "model_000010.pt"))

    monkeypatch.setattr(tr, "train", full_disk_train)
    rc = cli.main(["train", "teacher", "--run-dir", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == cli.EXIT_USAGE and err.count("\n") == 1
    assert f"cannot write {tmp_path / 'run' / 'checkpoints' / 'model_000010.pt'}: No space left on device" in err


def test_a_full_disk_under_rsl_rl_or_the_train_log_names_the_file(vec_env, tmp_path, monkeypatch):
    from rsl_rl.utils.logger import Logger

    def full_disk(self):
        raise OSError(errno.ENOSPC, "No space left on device")  # as a failed write inside rsl_rl: no file name

    with monkeypatch.context() as patch:
        patch.setattr(Logger, "init_logging_writer", full_disk)
        with pytest.raises(OSError) as info:
            tr.train(TEACHER, tmp_path / "run", env=vec_env, progress=False, store_code_state=False)
    assert info.value.errno == errno.ENOSPC and info.value.filename == f"rsl_rl's log files in {tmp_path / 'run'}"
    assert cli.train_os_error(info.value) == (f"cannot write rsl_rl's log files in {tmp_path / 'run'}: "
                                               "No space left on device")

    class FullFile:  # the train log's buffered writes fail at flush / close
        def write(self, text):
            return len(text)

        def flush(self):
            raise OSError(errno.ENOSPC, "No space left on device")

        close = flush

    log_path = tmp_path / "train_log.txt"
    with pytest.raises(OSError) as info:
        with run_files.open_train_log(log_path) as log:
            log._file.close()
            log._file = FullFile()
            print("iteration 1", file=log)
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(log_path)
    with pytest.raises(ZeroDivisionError):  # a failed close does not hide the error on its way
        with run_files.open_train_log(log_path) as log:
            log._file.close()
            log._file = FullFile()
            raise ZeroDivisionError


def test_rsl_rl_warnings_of_the_runner_go_to_the_train_log(vec_env, tmp_path, monkeypatch, capfd):
    from rsl_rl.runners import OnPolicyRunner

    init = OnPolicyRunner.__init__

    def warn_then_init(self, *args, **kwargs):
        import warnings

        warnings.warn("The product of 'num_learning_epochs' is not divisible by 'gradient_length'", UserWarning,
                      stacklevel=2)
        init(self, *args, **kwargs)

    monkeypatch.setattr(OnPolicyRunner, "__init__", warn_then_init)
    tr.train(replace(TEACHER, iterations=1), tmp_path, env=vec_env, progress=False, store_code_state=False)
    assert "gradient_length" not in capfd.readouterr().err
    assert "warning: UserWarning: The product of 'num_learning_epochs'" in (tmp_path / "train_log.txt").read_text()


# -- workers -----------------------------------------------------------------------------------------
class _FakeConn:
    """A worker's pipe end: poll() answers `ready`, recv() gives `commands` then raises `end`, send() raises `send_error`."""

    def __init__(self, commands=(), end=EOFError, send_error=None, ready=True):
        self.commands, self.end, self.send_error, self.ready, self.sent = list(commands), end, send_error, ready, []

    def poll(self, timeout):
        return self.ready

    def recv(self):
        if self.commands:
            return self.commands.pop(0)
        raise self.end()

    def send(self, msg):
        if self.send_error is not None:
            raise self.send_error()
        self.sent.append(msg)


def test_a_worker_ends_quietly_when_its_pipe_or_parent_is_gone(monkeypatch):
    from hybrid_cola.learning import env_worker
    from hybrid_cola.learning.residual import ACTION_DIM

    rows = bytearray(4 * env_worker.wire_width(env_worker.wire_dims(ENV)))
    actions = bytearray(8 * ACTION_DIM)
    sigint = signal.getsignal(signal.SIGINT)
    try:
        for conn in (_FakeConn(end=EOFError), _FakeConn(end=ConnectionResetError), _FakeConn(end=KeyboardInterrupt),
                     _FakeConn([("close", None)], send_error=BrokenPipeError)):
            assert env_worker.worker_main(conn, ENV, (0,), rows, actions) is None  # returns: no exception
        # the parent died while the pipe stays open (e.g. a grandchild holds it): os.getppid() changes
        pids = iter([12345])  # the parent's pid at the start, then another one (reparented)
        monkeypatch.setattr(env_worker.os, "getppid", lambda: next(pids, 54321))
        idle = _FakeConn(ready=False)
        assert env_worker.worker_main(idle, ENV, (0,), rows, actions) is None and idle.sent == []
    finally:
        signal.signal(signal.SIGINT, sigint)


def test_a_dead_worker_is_a_one_line_worker_error():
    from hybrid_cola.learning.vec_env import CollabVecEnv, WorkerError

    env = CollabVecEnv(ENV, num_envs=1)
    try:
        env._procs[0].kill()
        env._procs[0].join()
        with pytest.raises(WorkerError, match=r"^learning env 0 failed: worker process of envs 0 died \(exit code -9\)$"):
            env.step(torch.zeros(1, 33))
    finally:
        env.close()


def test_a_worker_whose_parent_dies_mid_request_exits_without_a_traceback(tmp_path):
    """The parent sends a reset and dies at once: the worker's reply hits a broken pipe; it exits quietly
    (no BrokenPipeError traceback on the stderr it shares with the parent)."""
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent("""
        import multiprocessing, os
        from hybrid_cola.learning.env import CollabEnvConfig
        from hybrid_cola.learning.env_worker import wire_dims, wire_width, worker_main

        if __name__ == "__main__":
            ctx = multiprocessing.get_context("spawn")
            cfg = CollabEnvConfig(duration_s=0.3)
            rows, actions = ctx.RawArray("f", wire_width(wire_dims(cfg))), ctx.RawArray("d", 33)
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=worker_main, args=(child, cfg, (0,), rows, actions, None), daemon=True)
            proc.start()
            child.close()
            parent.send(("get_counters", None))  # the worker is up and serving
            print(parent.recv()[0], proc.pid, flush=True)
            parent.send(("reset", 0))
            os._exit(0)  # dies without closing anything
    """))
    # stderr is read to its end: until the worker, which shares it, has exited too
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.split()[0] == "ok", out.stderr
    assert "Traceback" not in out.stderr and "Error" not in out.stderr, out.stderr
