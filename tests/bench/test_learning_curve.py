"""Learning curves: a tiny training run keeps a policy file per checkpoint; each is scored once on
the same evaluation episodes (a second call runs nothing), the CSV holds their summaries and the
training scalars come from the run's TensorBoard events; the CLI's refusals."""

from __future__ import annotations

from dataclasses import replace

import pytest

from hybrid_cola import cli
from hybrid_cola.bench import learning_curve as lc
from hybrid_cola.bench.records import load_records
from hybrid_cola.bench.report import summarize_controllers
from hybrid_cola.bench.suites import SuiteSpec
from hybrid_cola.learning import train as tr
from hybrid_cola.learning import train_config as tc
from hybrid_cola.learning.env import CollabEnvConfig

pytestmark = pytest.mark.slow  # a training run and 4 two-second episodes

ENV = CollabEnvConfig(duration_s=0.3)
TINY = tc.NetworkConfig(hidden_dims=(16,))
# episodes of 15 policy steps end in iterations 1 and 3; checkpoints (and policy files) after 2 and 4
RUN = tc.TeacherTrainConfig(iterations=4, num_envs=1, num_steps_per_env=8, checkpoint_every_s=0.0, env=ENV,
                            actor=TINY, critic=TINY, ppo=tc.PPOConfig(), bc_iterations=0, restart_every_iterations=2)
SPEC = SuiteSpec("collab", ("teacher",), 1, duration_s=2.0, scenarios=("straight",), objects=("box", "rod"))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("run")
    tr.train(RUN, folder, progress=False, store_code_state=False)
    return folder


def test_every_kept_policy_is_scored_once_on_the_same_episodes(run_dir, tmp_path, monkeypatch):
    assert [it for it, _ in lc.policy_files(run_dir)] == [2, 4]
    scores = lc.score_policies(run_dir, tmp_path, SPEC, workers=1)
    assert sorted(scores) == [2, 4]
    seeds = []
    for it in (2, 4):
        records = load_records(tmp_path / f"policy_{it:06d}")
        assert len(records) == 2 and {r["controller"] for r in records} == {"teacher"}
        assert {r["config"]["policy_file"] for r in records} == {str((run_dir / "policies" / f"policy_{it:06d}.pt").resolve())}
        seeds.append(sorted((r["config"]["object"], r["seed"]) for r in records))
        assert scores[it] == summarize_controllers(records)["teacher"]
    assert seeds[0] == seeds[1]  # one evaluation set for every policy

    def no_run(*args, **kwargs):
        raise AssertionError("a scored policy ran again")

    monkeypatch.setattr(lc, "run_suite", no_run)
    assert lc.score_policies(run_dir, tmp_path, SPEC, workers=1) == scores
    paths = lc.write_learning_curves(run_dir, scores, tmp_path)
    rows = lc.read_learning_curve_csv(paths["csv"])
    assert [r["iteration"] for r in rows] == [2.0, 4.0]
    for r in rows:
        s = scores[int(r["iteration"])]
        assert r["success"] == pytest.approx(s["success_rate"]) and r["episodes"] == 2
        assert r["partner_force_N"] == pytest.approx(s["partner_force_N"], rel=1e-5)
    assert paths["png"].stat().st_size > 10_000
    train = lc.training_scalars(run_dir)
    # one point per iteration from the first ended episode on (rsl_rl logs returns once one has ended)
    assert [it for it, _ in train["mean_episode_length"]] == [1, 2, 3]
    assert all(length == 15 for _, length in train["mean_episode_length"])  # 0.3 s at 50 Hz, timeouts


def test_the_scoring_needs_one_learned_controller_and_policy_files(run_dir, tmp_path, capsys):
    with pytest.raises(ValueError, match="one controller"):
        lc.score_policies(run_dir, tmp_path, replace(SPEC, controllers=("teacher", "student")))
    assert cli.main(["learning-curve", "--run-dir", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "holds no policy_<iteration>.pt" in capsys.readouterr().err
    assert cli.main(["learning-curve", "--run-dir", str(run_dir), "--controller", "student",
                     "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--policy student" in err


def test_the_running_mean_of_the_training_falls():
    assert lc.running_mean([1.0, 0.0, 1.0, 1.0], 2) == [1.0, 0.5, 0.5, 1.0]
    assert lc.running_mean([0.0, 1.0, 1.0], 5) == pytest.approx([0.0, 0.5, 2 / 3])
