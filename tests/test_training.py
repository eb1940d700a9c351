"""Training: rsl_rl configs from the typed ones, 2-iteration PPO and distillation runs on tiny networks,
exact resume after a kill, checkpoint files and their errors, the `train` CLI's configs."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from hybrid_cola import cli
from hybrid_cola.learning import policy as policy_mod
from hybrid_cola.learning import train as tr
from hybrid_cola.learning.env import CollabEnvConfig

ENV = CollabEnvConfig(duration_s=0.3)  # 15 policy steps: the rollouts cross episode ends
TINY = tr.NetworkConfig(hidden_dims=(16,))
TEACHER = tr.TeacherTrainConfig(iterations=2, num_envs=2, num_steps_per_env=4, checkpoint_every_s=0.0, env=ENV,
                                actor=TINY, critic=TINY, ppo=tr.PPOConfig(), bc_iterations=0)


@pytest.fixture(scope="module")
def vec_env():
    from hybrid_cola.learning.vec_env import CollabVecEnv

    env = CollabVecEnv(ENV, num_envs=2)
    yield env
    env.close()


@pytest.fixture(scope="module")
def teacher_run(vec_env, tmp_path_factory):
    """3 uninterrupted iterations, a checkpoint (and env reset) after each."""
    run_dir = tmp_path_factory.mktemp("teacher")
    summary = tr.train(replace(TEACHER, iterations=3), run_dir, env=vec_env, progress=False, store_code_state=False)
    return run_dir, summary


def _state(run_dir):
    return tr.load_training_checkpoint(tr.latest_checkpoint(run_dir))


# -- configs -----------------------------------------------------------------------------------------
def test_rsl_rl_dicts_carry_the_release_values():
    cfg = tr.TeacherTrainConfig(num_envs=2, ppo=tr.PPOConfig(), num_steps_per_env=24, actor=tr.NetworkConfig())
    d = tr.ppo_runner_cfg(cfg)
    alg = d["algorithm"]
    assert (alg["class_name"], alg["learning_rate"], alg["schedule"], alg["desired_kl"]) == ("PPO", 1e-4, "adaptive", 0.01)
    assert (alg["entropy_coef"], alg["clip_param"], alg["num_learning_epochs"], alg["num_mini_batches"]) == (0.005, 0.2, 5, 4)
    assert d["num_steps_per_env"] == 24 and d["obs_groups"] == {"actor": ["teacher"], "critic": ["critic"]}
    assert d["actor"]["hidden_dims"] == [512, 256, 128] and d["actor"]["activation"] == "elu"
    assert d["actor"]["distribution_cfg"]["init_std"] == 0.3 and "distribution_cfg" not in d["critic"]
    meta = policy_mod.PolicyMeta("teacher", 1290, 33, (64,), "elu", True, "follower", 10, 0.02,
                                 CollabEnvConfig().action)
    s = tr.distillation_runner_cfg(tr.StudentTrainConfig(num_envs=2, teacher="t.pt"), meta)
    assert (s["algorithm"]["class_name"], s["algorithm"]["learning_rate"], s["algorithm"]["num_learning_epochs"],
            s["algorithm"]["gradient_length"]) == ("Distillation", 1e-3, 2, 15)
    assert s["obs_groups"] == {"student": ["student"], "teacher": ["teacher"]} and s["teacher"]["hidden_dims"] == [64]
    with pytest.raises(ValueError, match="num_mini_batches"):
        tr.PPOConfig(num_mini_batches=0)
    with pytest.raises(ValueError, match="teacher"):
        tr.StudentTrainConfig(num_envs=2)
    assert tr.config_from_dict(tr.TeacherTrainConfig, tr.config_to_dict(TEACHER)) == TEACHER


# -- PPO ---------------------------------------------------------------------------------------------
def test_two_iteration_ppo_run_writes_checkpoints_logs_and_a_policy(vec_env, tmp_path):
    summary = tr.train(TEACHER, tmp_path, env=vec_env, progress=False, store_code_state=False)
    assert sorted(summary.losses) == [0, 1]
    assert all(np.isfinite(v) for losses in summary.losses.values() for v in losses.values())
    assert [p.name for p in summary.checkpoints] == ["model_000001.pt", "model_000002.pt"]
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
    with torch.no_grad():
        actions = net(torch.from_numpy(np.stack([vec_env.get_observations()["teacher"][i].numpy() for i in range(2)])))
    assert float(actions.abs().max()) < 0.05


def test_resume_after_a_kill_continues_exactly(vec_env, teacher_run, tmp_path):
    full_dir, full = teacher_run
    tr.train(TEACHER, tmp_path, env=vec_env, progress=False, store_code_state=False)  # 2 iterations, then "killed"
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
    for key in ("actor_state_dict", "critic_state_dict"):
        for name, tensor in a["runner"][key].items():
            assert torch.equal(tensor, b["runner"][key][name]), f"{key}.{name}"
    assert a["runner"]["optimizer_state_dict"]["param_groups"][0]["lr"] == b["runner"]["optimizer_state_dict"]["param_groups"][0]["lr"]
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"])
    np.testing.assert_array_equal(a["env_counters"], b["env_counters"])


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


def test_export_policy_checkpoint_equals_the_run_policy(teacher_run, tmp_path):
    run_dir, _ = teacher_run
    out = policy_mod.export_policy_checkpoint(tr.latest_checkpoint(run_dir), tmp_path / "teacher.pt")
    a = torch.load(out, weights_only=True)
    b = torch.load(run_dir / "policy.pt", weights_only=True)
    assert a["format"] == "hybrid-cola-policy-v1" and a["hidden_dims"] == [16] and a["obs_group"] == "teacher"
    assert a.keys() == b.keys() and all(torch.equal(v, b["state_dict"][k]) for k, v in a["state_dict"].items())


# -- behaviour-cloning start -------------------------------------------------------------------------
def test_bc_start_clones_the_expert_then_ppo_and_resumes_exactly_across_the_switch(vec_env, tmp_path):
    cfg = replace(TEACHER, iterations=3, bc_iterations=2)
    full = tr.train(cfg, tmp_path / "full", env=vec_env, progress=False, store_code_state=False)
    assert set(full.losses[0]) == set(full.losses[1]) == {"behaviour_cloning", "value", "dataset"}
    assert [full.losses[k]["dataset"] for k in (0, 1)] == [8.0, 16.0]  # DAgger aggregates: 2 envs x 4 steps each
    assert (tmp_path / "full" / "policy_bc.pt").is_file()  # the cloned teacher, kept at the switch to PPO
    assert "surrogate" in full.losses[2] and "behaviour_cloning" not in full.losses[2]  # PPO from iteration 2
    # the BC iterations ran at the BC learning rate, PPO at its own (they share one optimiser)
    lr = _state(tmp_path / "full")["runner"]["optimizer_state_dict"]["param_groups"][0]["lr"]
    assert lr <= 1.5e-4 < tr.BCConfig().learning_rate  # PPO's adaptive lr (1e-4, one KL step), not BC's 1e-3
    # killed after the first BC iteration, resumed: the same PPO iteration bit for bit
    tr.train(replace(cfg, iterations=1), tmp_path / "cut", env=vec_env, progress=False, store_code_state=False)
    resumed = tr.train(cfg, tmp_path / "cut", env=vec_env, resume=True, progress=False, store_code_state=False)
    assert resumed.losses[1] == full.losses[1] and resumed.losses[2] == full.losses[2]
    # PPO regularised towards the expert: extra BC steps after each PPO update, the dataset keeps growing
    reg = replace(cfg, bc=tr.BCConfig(ppo_regularisation=1.0))
    out = tr.train(reg, tmp_path / "reg", env=vec_env, progress=False, store_code_state=False)
    assert "expert_regularisation" in out.losses[2] and "expert_regularisation" not in full.losses[2]
    assert _state(tmp_path / "reg")["dataset"]["added"] == 3 * 8


def test_init_from_a_teacher_checkpoint_and_a_critic_warmup_leave_the_actor_as_loaded(vec_env, teacher_run, tmp_path):
    """A run started from a checkpoint (init_from) has its actor and critic; critic warm-up iterations
    change only the critic; PPO iterations after them change the actor too."""
    run_dir, _ = teacher_run
    source = run_dir / "checkpoints" / "model_000003.pt"
    start = tr.load_training_checkpoint(source)["runner"]
    cfg = replace(TEACHER, iterations=2, init_from=str(source), critic_warmup_iterations=1)
    out = tr.train(cfg, tmp_path / "ft", env=vec_env, progress=False, store_code_state=False)
    assert set(out.losses[0]) == {"value"} and "surrogate" in out.losses[1]
    ckpts = sorted((tmp_path / "ft" / "checkpoints").iterdir())
    after_warmup = torch.load(ckpts[0], weights_only=False)["runner"]
    after_ppo = torch.load(ckpts[1], weights_only=False)["runner"]
    for k, v in start["actor_state_dict"].items():  # weights, std and the observation normaliser
        assert torch.equal(after_warmup["actor_state_dict"][k], v), k
    assert not all(torch.equal(after_warmup["critic_state_dict"][k], v) for k, v in start["critic_state_dict"].items())
    assert not all(torch.equal(after_ppo["actor_state_dict"][k], v) for k, v in start["actor_state_dict"].items())
    # joint_action_std: the 29 joint-target dims start with that std, the command dims keep theirs
    quiet = replace(cfg, iterations=1, joint_action_std=0.005)
    tr.train(quiet, tmp_path / "quiet", env=vec_env, progress=False, store_code_state=False)
    std = torch.load(tmp_path / "quiet" / "checkpoints" / "model_000001.pt", weights_only=False)["runner"][
        "actor_state_dict"]["distribution.std_param"]
    assert torch.equal(std[:29], torch.full((29,), 0.005)) and torch.equal(std[29:], start["actor_state_dict"]["distribution.std_param"][29:])
    with pytest.raises(ValueError, match="joint_action_std"):
        replace(TEACHER, joint_action_std=0.0)
    # a checkpoint whose networks differ is refused, naming the field
    wide = replace(cfg, actor=tr.NetworkConfig(hidden_dims=(32,)))
    with pytest.raises(policy_mod.CheckpointError, match="differs in actor"):
        tr.train(wide, tmp_path / "wide", env=vec_env, progress=False, store_code_state=False)
    with pytest.raises(ValueError, match="critic_warmup_iterations"):
        replace(TEACHER, critic_warmup_iterations=-1)


# -- distillation ------------------------------------------------------------------------------------
def test_two_iteration_distillation_clones_the_teacher(vec_env, teacher_run, tmp_path):
    run_dir, _ = teacher_run
    teacher_file = run_dir / "policy.pt"
    cfg = tr.StudentTrainConfig(iterations=2, num_envs=2, num_steps_per_env=4, checkpoint_every_s=0.0, env=ENV,
                                teacher=str(teacher_file),
                                student=tr.NetworkConfig(hidden_dims=(16,), init_std=0.1, obs_normalization=False),
                                distillation=tr.DistillationConfig(learning_rate=1e-2, gradient_length=4))
    obs = vec_env.reset_all(0)
    teacher = policy_mod.load_policy_file(teacher_file)
    summary = tr.train(cfg, tmp_path, env=vec_env, progress=False, store_code_state=False)
    losses = [summary.losses[i]["behavior"] for i in (0, 1)]
    assert all(np.isfinite(losses)) and losses[1] < 0.5 * losses[0]  # 4 gradient steps towards the teacher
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


# -- policy files, the registry, the CLI -------------------------------------------------------------
def test_corrupt_or_missing_checkpoint_is_a_clear_error_naming_the_file(tmp_path, monkeypatch, capsys):
    bad = tmp_path / "student.pt"
    bad.write_bytes(b"PK\x03\x04 not a torch file \x00\xff" * 8)
    with pytest.raises(policy_mod.CheckpointError, match=f"checkpoint {bad} is corrupt"):
        policy_mod.load_policy_file(bad)
    monkeypatch.setattr(policy_mod, "CHECKPOINT_DIR", tmp_path)
    from hybrid_cola.controllers.base import CONTROLLERS, make_controller

    assert {"teacher", "student", "student-leader"} <= set(CONTROLLERS)
    with pytest.raises(ValueError, match=str(bad)):
        make_controller("student")
    with pytest.raises(ValueError, match=f"{tmp_path / 'teacher.pt'} not found"):
        make_controller("teacher")
    rc = cli.main(["run", "--controller", "student", "--duration", "0.1"])
    err = capsys.readouterr().err
    assert rc == cli.EXIT_INTERNAL and err.count("\n") == 1 and str(bad) in err
    # the suites' default set: a missing file leaves its controller out, a corrupt one is an error naming it
    from hybrid_cola.controllers.base import available_controllers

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
    assert isinstance(cfg, tr.TeacherTrainConfig)
    assert (cfg.iterations, cfg.num_envs, cfg.seed, cfg.env.seed, cfg.env.role) == (7, 3, 4, 4, "leader")
    assert cfg.actor.hidden_dims == (256, 128, 64) and cfg.checkpoint_every_s == 300.0 and cfg.bc_iterations == 500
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
    assert isinstance(cfg, tr.StudentTrainConfig) and cfg.env.role == "follower"  # the teacher's role
    assert cli.main(["train", "student", "--run-dir", str(tmp_path)]) == cli.EXIT_USAGE
