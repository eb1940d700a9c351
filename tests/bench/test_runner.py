"""Benchmark suites, runner and report, with a fake episode function (no simulation)."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from hybrid_cola import folder_lock
from hybrid_cola.bench import plots, report, runner, suites
from hybrid_cola.bench import records as bench_records
from hybrid_cola.robots.g1 import RobotDescriptionError
from hybrid_cola.sim.scoring import root_height_drift_m

from conftest import FakeResult

T_975_DOF2 = 4.302652729911275  # Student t 97.5 % quantile, 2 degrees of freedom (tables)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class FakeConfig:
    controller: str = "wbc"
    scenario: str = "straight"
    object: str | None = "box"
    seed: int = 0
    duration_s: float = 20.0
    suite: str = "carry"
    speed_mps: float = 0.3
    randomize: bool = False
    state: str = "estimated"
    log_dt_s: float = 0.5  # fake_episode's log period


def fake_episode(cfg: FakeConfig) -> FakeResult:
    """Known numbers: lin vel err 0.1 (seed + 1), falls when seed is 2, RTF 2, no force without object."""
    t_s = np.arange(0.0, cfg.duration_s + 1e-9, 0.5)
    return FakeResult(
        config=cfg,
        fell=cfg.seed == 2,
        failure_reason="pelvis below 0.3 m at t=3.2 s" if cfg.seed == 2 else None,
        sim_time_s=cfg.duration_s,
        wall_time_s=cfg.duration_s / 2.0,
        metrics={"lin_vel_err_mps": 0.1 * (cfg.seed + 1), "yaw_rate_err_radps": 0.05, "height_err_m": float("nan"),
                 "partner_force_N": None if cfg.object is None else 10.0},
        log={"t_s": t_s, "vel_cmd_heading_mps": np.tile([0.5, 0.0], (len(t_s), 1)),
             "vel_robot_heading_mps": np.tile([0.4, 0.0], (len(t_s), 1)),
             "root_height_m": 0.7 + 0.001 * t_s},
    )


@pytest.fixture
def fake_episode_configs(monkeypatch):
    """Suites build FakeConfigs, and the default controller set is wbc and admittance."""
    from hybrid_cola import registry
    from hybrid_cola.sim import episode

    monkeypatch.setattr(episode, "EpisodeConfig", FakeConfig)
    monkeypatch.setattr(registry, "available_controllers", lambda: ("wbc", "admittance"))
    return episode


def _record(index, lin, fell=False, error=None, controller="wbc", scenario="straight", obj="box", seed=None,
            sim_s=20.0, wall_s=10.0, force=None):
    return {"index": index, "controller": controller, "scenario": scenario, "object": obj,
            "seed": index if seed is None else seed, "fell": fell or error is not None, "failure_reason": None,
            "error": error, "sim_time_s": 0.0 if error else sim_s, "wall_time_s": 0.0 if error else wall_s,
            "metrics": {} if error else {"lin_vel_err_mps": lin, "partner_force_N": force}}


def test_mean_ci95_or_none_matches_student_t():
    mean, ci = report.mean_ci95_or_none([0.1, 0.2, 0.3, None, float("nan")])
    assert mean == pytest.approx(0.2)
    assert ci == pytest.approx(T_975_DOF2 * 0.1 / math.sqrt(3))  # sample std 0.1
    assert report.mean_ci95_or_none([0.5]) == (0.5, None)
    assert report.mean_ci95_or_none([None]) == (None, None)


def test_aggregate_rows_counts_falls_errors_and_ignores_none():
    records = [
        _record(0, 0.1, sim_s=20.0, wall_s=10.0),
        _record(1, 0.2, fell=True, sim_s=20.0, wall_s=40.0),  # fallen: its metrics still count
        _record(2, 0.3),
        _record(3, None, error="RuntimeError: boom"),
        _record(4, 0.6, scenario="turn", force=12.0),
    ]
    rows = report.aggregate_rows(reversed(records))  # completion order does not matter
    assert [(r["scenario"], r["episodes"]) for r in rows] == [("straight", 4), ("turn", 1)]
    straight, turn = rows
    assert (straight["falls"], straight["errors"]) == (1, 1)
    assert straight["success_rate"] == pytest.approx(0.5)
    assert straight["lin_vel_err_mps"] == pytest.approx(0.2)
    assert straight["lin_vel_err_mps_ci95"] == pytest.approx(0.2484138, rel=1e-6)
    assert straight["partner_force_N"] is None and straight["partner_force_N_ci95"] is None
    assert straight["height_err_m"] is None
    assert straight["realtime_factor"] == pytest.approx((2.0 + 0.5 + 2.0) / 3)
    assert straight["seeds"] == [0, 1, 2, 3]
    assert straight["condition"] is None  # no disturbance: records without a "condition"
    assert turn["partner_force_N"] == 12.0 and turn["lin_vel_err_mps_ci95"] is None
    assert turn["success_rate"] == 1.0

    summary = report.summarize_controllers(records)["wbc"]
    assert summary["episodes"] == 5 and summary["success_rate"] == pytest.approx(3 / 5)
    # episodes-weighted: (0.1 + 0.2 + 0.3 + 0.6) / 4, not the mean of the row means (0.4)
    assert summary["lin_vel_err_mps"] == pytest.approx(0.3)


def test_root_height_drift():
    t_s = np.arange(0.0, 10.0 + 1e-9, 0.5)
    h_m = np.where(t_s >= 9.5, 0.75, 0.70) + np.where(t_s < 1.0, 0.2, 0.0)  # 0.9 while settling
    # first window [1, 2) s at 0.70, last second (2 samples) at 0.75
    assert root_height_drift_m(h_m, 0.5) == pytest.approx(0.05)
    assert root_height_drift_m(h_m, 0.5, settle_s=0.0) == pytest.approx(0.15)  # window [0, 1) at 0.9
    assert root_height_drift_m(h_m[:4], 0.5) is None  # 4 samples: not more than (1 + 1) s / 0.5 s


def test_make_suite_walk_and_carry(fake_episode_configs):
    walk = suites.make_suite("walk", ["wbc", "admittance"], episodes=3, seed=5, duration_s=15.0)
    assert [(c.controller, c.seed) for c in walk] == [("wbc", 5), ("wbc", 6), ("wbc", 7),
                                                      ("admittance", 5), ("admittance", 6), ("admittance", 7)]
    assert {(c.scenario, c.object, c.duration_s, c.suite) for c in walk} == {(suites.WALK_SCENARIO, None, 15.0, "walk")}

    carry = suites.make_suite("carry", ["wbc"], episodes=2, seed=10, duration_s=20.0)
    assert len(carry) == 2 * 4 * 2 + 1
    cells = [(c.object, c.scenario, c.seed) for c in carry[:4]]
    assert cells == [("box", "straight", 10), ("box", "straight", 11), ("box", "turn", 12), ("box", "turn", 13)]
    assert len({c.seed for c in carry}) == len(carry)  # every episode its own seed
    assert [c.speed_mps for c in carry[:4]] == [0.2, 0.3, 0.2, 0.3]  # partner speed cycles per cell
    assert all(c.randomize for c in carry[:-1])
    desk = carry[-1]
    assert (desk.scenario, desk.object, desk.duration_s, desk.seed) == ("stand", "desk", 60.0, 26)
    both = suites.make_suite("carry", ["wbc", "admittance"], 1, 0, 20.0)
    assert [c.seed for c in both if c.controller == "wbc"] == [c.seed for c in both if c.controller == "admittance"]


@pytest.mark.parametrize("kwargs, field_name", [
    (dict(name="jog"), "suite"), (dict(episodes=0), "episodes"), (dict(duration_s=-1.0), "duration_s"),
    (dict(seed=-3), "seed"), (dict(controllers=()), "controllers"), (dict(duration_s=float("nan")), "duration_s"),
])
def test_suite_spec_rejects_bad_fields(kwargs, field_name):
    args = dict(name="walk", controllers=("wbc",), episodes=1, seed=0, duration_s=20.0) | kwargs
    with pytest.raises(ValueError, match=field_name):
        suites.SuiteSpec(**args)


def test_run_suite_writes_after_every_episode_and_survives_a_crash(tmp_path):
    seen = []

    def episode_fn(cfg):
        lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
        done = json.loads((tmp_path / "metrics.json").read_text())["progress"]["episodes_done"]
        seen.append((len(lines), done))
        if cfg.seed == 3:
            raise RuntimeError("boom")
        return fake_episode(cfg)

    configs = [FakeConfig(seed=s) for s in range(5)]
    metrics = runner.run_suite(configs, tmp_path, workers=1, episode_fn=episode_fn, progress=False)
    assert seen == [(0, 0), (1, 1), (2, 2), (3, 3), (4, 4)]
    records = bench_records.load_records(tmp_path)
    assert [r["seed"] for r in records] == [0, 1, 2, 3, 4]
    assert all(r["condition"] is None for r in records)
    crashed = records[3]
    assert crashed["fell"] and crashed["error"] == "RuntimeError: boom" and "boom" in crashed["failure_reason"]
    assert records[2]["failure_reason"] == "pelvis below 0.3 m at t=3.2 s"
    (row,) = metrics["rows"]
    assert (row["episodes"], row["falls"], row["errors"]) == (5, 1, 1)
    assert row["success_rate"] == pytest.approx(3 / 5)
    assert row["lin_vel_err_mps"] == pytest.approx((0.1 + 0.2 + 0.3 + 0.5) / 4)
    assert row["realtime_factor"] == pytest.approx(2.0)
    assert json.loads((tmp_path / "metrics.json").read_text()) == metrics
    config = json.loads((tmp_path / "config.json").read_text())
    assert [e["seed"] for e in config["episodes"]] == [0, 1, 2, 3, 4]
    assert config["workers"] == 1 and "mujoco" in config["versions"]
    assert (tmp_path / "table.md").is_file() and (tmp_path / "metrics_bars.png").is_file()


def test_killed_run_keeps_finished_episodes(tmp_path):
    def episode_fn(cfg):
        if cfg.seed == 2:
            raise KeyboardInterrupt
        return fake_episode(cfg)

    with pytest.raises(KeyboardInterrupt):
        runner.run_suite([FakeConfig(seed=s) for s in range(4)], tmp_path, workers=1, episode_fn=episode_fn, progress=False)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["progress"] == {"episodes_done": 2, "episodes_total": 4}
    assert metrics["rows"][0]["lin_vel_err_mps"] == pytest.approx(0.15)
    assert len(bench_records.load_records(tmp_path)) == 2


def test_missing_robot_description_aborts_the_suite(tmp_path):
    def episode_fn(cfg):
        raise RobotDescriptionError("robot description not found: G1 URDF missing")

    with pytest.raises(RobotDescriptionError):
        runner.run_suite([FakeConfig(seed=s) for s in range(3)], tmp_path, workers=1, episode_fn=episode_fn, progress=False)


def test_pool_gives_the_same_rows_as_in_process(tmp_path):
    configs = [FakeConfig(seed=s, object=o) for o in ("box", None) for s in range(3)]
    serial = runner.run_suite(configs, tmp_path / "serial", workers=1, episode_fn=fake_episode, progress=False)
    pooled = runner.run_suite(configs, tmp_path / "pool", workers=2, episode_fn=fake_episode, progress=False)
    assert pooled["rows"] == serial["rows"] and pooled["config"]["workers"] == 2
    assert sorted(r["index"] for r in bench_records.load_records(tmp_path / "pool")) == list(range(6))


def test_desk_stand_row_reports_root_height_drift(tmp_path):
    cfg = FakeConfig(scenario="stand", object="desk", duration_s=60.0)
    metrics = runner.run_suite([cfg], tmp_path, workers=1, episode_fn=fake_episode, progress=False)
    # root height 0.7 + 0.001 t: first window t in {1, 1.5}, last second t in {59, 59.5, 60}
    assert metrics["rows"][0]["root_height_drift_m"] == pytest.approx(0.001 * (59.75 - 1.25))
    assert "Root height drift (m)" in (tmp_path / "table.md").read_text()
    assert (tmp_path / "root_height.png").read_bytes().startswith(PNG_SIGNATURE)


def test_desk_drift_comes_from_the_result_extras_when_there(tmp_path):
    def episode_fn(cfg):
        result = fake_episode(cfg)
        result.extras = {"root_height_drift_m": 0.0125, "other_extra": 1.0}
        return result

    cfgs = [FakeConfig(scenario="stand", object="desk", duration_s=60.0), FakeConfig(scenario="straight")]
    metrics = runner.run_suite(cfgs, tmp_path, workers=1, episode_fn=episode_fn, progress=False, write_report=False)
    stand, straight = metrics["rows"]
    assert stand["root_height_drift_m"] == 0.0125
    assert straight["root_height_drift_m"] is None  # drift is reported for stand episodes only
    assert bench_records.load_records(tmp_path)[0]["extras"] == {"root_height_drift_m": 0.0125, "other_extra": 1.0}
    assert not (tmp_path / "table.md").exists()


def test_suites_are_valid_real_episode_configs():
    """make_suite against the real EpisodeConfig (names, walk without object, JSON-serialisable)."""
    import dataclasses

    episode = pytest.importorskip("hybrid_cola.sim.episode")
    walk = suites.SuiteSpec("walk", ("wbc",), episodes=2, seed=3).episode_configs()
    carry = suites.SuiteSpec("carry", ("wbc",), episodes=1, seed=0).episode_configs()
    assert all(isinstance(c, episode.EpisodeConfig) for c in walk + carry)
    assert [(c.scenario, c.object, c.seed, c.suite) for c in walk] == [("walk", None, 3, "walk"), ("walk", None, 4, "walk")]
    assert {c.object for c in carry} == {"box", "rod", "desk"}
    json.dumps([dataclasses.asdict(c) for c in carry], allow_nan=False)


def test_heldout_suite_is_the_training_distribution_at_an_unused_epoch():
    """heldout episode k = the learning env's draw (env k // 5, episode k % 5, epoch 9999), the same
    episodes for every controller, the policy file only where it was given."""
    import dataclasses

    pytest.importorskip("hybrid_cola.sim.episode")
    from hybrid_cola.learning.env import CollabEnvConfig, episode_config

    spec = suites.SuiteSpec("heldout", ("teacher", "wbc"), episodes=7, seed=2, policy_files=(("teacher", "t.pt"),))
    configs = spec.episode_configs()
    assert len(configs) == spec.num_episodes() == 14 and spec.duration_s == 20.0
    draws = [episode_config(CollabEnvConfig(seed=2), k // 5, 9999, k % 5) for k in range(7)]
    for controller, policy_file, mine in (("teacher", "t.pt", configs[:7]), ("wbc", "", configs[7:])):
        assert [c.controller for c in mine] == [controller] * 7 and {c.policy_file for c in mine} == {policy_file}
        assert {c.suite for c in mine} == {"heldout"}
        assert [dataclasses.replace(c, controller="wbc", suite="carry", policy_file="") for c in mine] == draws
    assert len({(c.scenario, c.object, c.seed) for c in configs}) == 7  # distinct draws, shared by both
    assert suites.SUITE_DEFAULTS["heldout"][1:] == (40, 20.0)
    with pytest.raises(ValueError, match="only the carry, collab, collab-test, lead suites can be narrowed"):
        suites.SuiteSpec("heldout", ("wbc",), objects=("box",))


def _known_metrics():
    records = [_record(0, 0.1), _record(1, 0.2, fell=True), _record(2, 0.3),
               _record(3, 0.4, controller="admittance", obj=None, wall_s=5.0)]
    return report.build_metrics("walk", records, {"suite": "walk"}, episodes_total=4)


def test_table_md_contents(tmp_path):
    path = report.write_table_md(_known_metrics(), tmp_path / "table.md")
    lines = path.read_text().splitlines()
    assert lines[0] == "# hybrid-cola benchmark: walk suite"
    header = next(line for line in lines if line.startswith("| Controller | Scenario"))
    assert "Lin. vel. err. (m/s)" in header and "RTF" in header and "drift" not in header
    wbc = next(line for line in lines if line.startswith("| wbc | straight | box |"))
    cells = [c.strip() for c in wbc.strip("|").split("|")]
    assert cells[3] == "2/3 (67 %)"
    assert cells[4] == f"0.200 ± {T_975_DOF2 * 0.1 / math.sqrt(3):.3f}"
    assert cells[5:8] == ["–", "–", "–"]  # yaw, height, force: no values
    assert cells[8] == "2.00"
    adm = next(line for line in lines if line.startswith("| admittance | straight | none |"))
    assert "| 1/1 (100 %) | 0.400 |" in adm and adm.endswith("| 4.00 |")


def test_plots_are_png_and_skip_missing_logs(tmp_path):
    import matplotlib.image

    cfg = FakeConfig(scenario="random", object=None, suite="walk")
    logs = {("wbc", "straight", "box"): fake_episode(cfg).log}
    paths = plots.write_plots(_known_metrics(), logs, tmp_path)
    assert sorted(p.name for p in paths) == ["metrics_bars.png", "velocity_tracking.png"]
    for path in paths:
        assert path.read_bytes().startswith(PNG_SIGNATURE)
        image = matplotlib.image.imread(path)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    paths = plots.write_plots(_known_metrics(), {("wbc", "straight", "box"): {"t_s": np.arange(3.0)}}, tmp_path / "b")
    assert [p.name for p in paths] == ["metrics_bars.png"]
    world_log = {"t_s": np.arange(3.0), "vel_ref_xy_world_mps": np.ones((3, 2)), "vel_robot_xy_world_mps": np.zeros((3, 2)),
                 "vel_cmd_heading_mps": np.ones((3, 2))}  # heading command without a heading measurement: world pair
    paths = plots.write_plots(_known_metrics(), {("wbc", "straight", "box"): world_log}, tmp_path / "c")
    assert [p.name for p in paths] == ["metrics_bars.png", "velocity_tracking.png"]
    assert plots._velocity_pair(world_log) == ("vel_ref_xy_world_mps", "vel_robot_xy_world_mps")


# -- resume, force, atomic writes ------------------------------------------------------------

TIMING_CONFIG_KEYS = ("started_utc", "resumes")


def _without_timing(metrics):
    """metrics.json without what depends on when and how a run ran (the fakes' RTF is fixed)."""
    return {**metrics, "config": {k: v for k, v in metrics["config"].items() if k not in TIMING_CONFIG_KEYS}}


def _walk_configs():
    """Two cells (one per controller) of three walk episodes: the velocity plot uses each cell's first log."""
    return [FakeConfig(controller=c, scenario="walk", object=None, seed=s, suite="walk")
            for c in ("wbc", "admittance") for s in range(3)]


@pytest.fixture
def plot_logs(monkeypatch):
    """The logs each run_suite call hands to plots.write_plots (which still writes the plots)."""
    seen = []
    write_plots = plots.write_plots

    def spy(metrics, logs, out_dir):
        seen.append(logs)
        return write_plots(metrics, logs, out_dir)

    monkeypatch.setattr(plots, "write_plots", spy)
    return seen


def test_resume_runs_only_the_unfinished_episodes_and_equals_an_uninterrupted_run(tmp_path, plot_logs):
    configs = _walk_configs()
    full = runner.run_suite(configs, tmp_path / "full", workers=1, episode_fn=fake_episode, progress=False)
    calls = []

    def killed_at_4(cfg):
        calls.append((cfg.controller, cfg.seed))
        if len(calls) == 5:
            raise KeyboardInterrupt
        return fake_episode(cfg)

    out = tmp_path / "resumed"
    with pytest.raises(KeyboardInterrupt):
        runner.run_suite(configs, out, workers=1, episode_fn=killed_at_4, progress=False)
    with open(out / "episodes.jsonl", "a") as f:
        f.write('{"index": 4, "controller": "admi')  # the truncated line a kill mid-write leaves
    assert sorted(p.name for p in (out / "plot_logs").iterdir()) == ["0.npz", "3.npz"]  # first episode of each cell
    calls.clear()

    def episode_fn(cfg):
        calls.append((cfg.controller, cfg.seed))
        return fake_episode(cfg)

    resumed = runner.run_suite(configs, out, workers=1, episode_fn=episode_fn, progress=False, resume=True)
    assert calls == [("admittance", 1), ("admittance", 2)]
    assert _without_timing(resumed) == _without_timing(full)
    assert json.loads((out / "metrics.json").read_text()) == resumed
    assert [r["index"] for r in bench_records.load_records(out)] == list(range(6))  # the truncated line is gone
    assert resumed["config"]["resumes"][0]["episodes_done"] == 4
    # the plots get both cells' first logs although both ran before the resume
    full_logs, resumed_logs = plot_logs[0], plot_logs[-1]
    assert list(resumed_logs) == list(full_logs) == [("wbc", "walk", None, None), ("admittance", "walk", None, None)]
    for key, log in full_logs.items():
        assert sorted(resumed_logs[key]) == sorted(log) == ["t_s", "vel_cmd_heading_mps", "vel_robot_heading_mps"]
        for name in log:
            np.testing.assert_array_equal(resumed_logs[key][name], log[name])
    assert (out / "velocity_tracking.png").read_bytes().startswith(PNG_SIGNATURE)
    assert (out / "table.md").read_text() == (tmp_path / "full" / "table.md").read_text()


def test_results_are_refused_without_resume_and_replaced_with_force(tmp_path):
    configs = [FakeConfig(seed=s) for s in range(2)]
    runner.run_suite(configs, tmp_path, workers=1, episode_fn=fake_episode, progress=False)
    (tmp_path / "push.png").write_bytes(b"a plot of another suite")
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(bench_records.BenchOutputError, match=r"already holds 2 finished episodes .*--resume.*--force"):
        runner.run_suite(configs, tmp_path, workers=1, episode_fn=fake_episode, progress=False)
    with pytest.raises(ValueError, match="resume and force exclude each other"):
        runner.run_suite(configs, tmp_path, workers=1, episode_fn=fake_episode, progress=False, resume=True, force=True)
    metrics = runner.run_suite(configs[:1], tmp_path, workers=1, episode_fn=fake_episode, progress=False, force=True)
    assert metrics["progress"] == {"episodes_done": 1, "episodes_total": 1}
    assert len(bench_records.load_records(tmp_path)) == 1
    assert not (tmp_path / "push.png").exists() and (tmp_path / "notes.txt").read_text() == "mine"


def test_a_bench_into_a_held_folder_stops_before_touching_its_results(tmp_path):
    configs = [FakeConfig(seed=s) for s in range(2)]
    runner.run_suite(configs, tmp_path, workers=1, episode_fn=fake_episode, progress=False)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file() and p.name != folder_lock.LOCK_FILE}
    with folder_lock.exclusive_folder(tmp_path, "bench results folder"):  # another bench is writing it
        with pytest.raises(folder_lock.FolderBusyError, match="bench results folder is in use"):
            runner.run_suite(configs, tmp_path, workers=1, episode_fn=fake_episode, progress=False,
                             force=True)
        with pytest.raises(folder_lock.FolderBusyError):
            runner.run_suite(configs, tmp_path, workers=1, episode_fn=fake_episode, progress=False,
                             resume=True)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file() and p.name != folder_lock.LOCK_FILE}
    assert after == before
    assert len(bench_records.load_records(tmp_path)) == 2
    runner.run_suite(configs, tmp_path, workers=1, episode_fn=fake_episode, progress=False, force=True)


def test_resume_with_other_episodes_is_refused(tmp_path):
    configs = [FakeConfig(seed=s) for s in range(2)]
    runner.run_suite(configs, tmp_path, workers=1, episode_fn=fake_episode, progress=False, write_report=False)
    with pytest.raises(bench_records.BenchOutputError,
                       match=r"episode 1 differs from .*config.json in field 'speed_mps' \(0.3 there, 0.4 now\)"):
        runner.run_suite([configs[0], FakeConfig(seed=1, speed_mps=0.4)], tmp_path, workers=1,
                         episode_fn=fake_episode, progress=False, resume=True)
    with pytest.raises(bench_records.BenchOutputError, match="holds 2 episodes, this invocation has 3"):
        runner.run_suite(configs + [FakeConfig(seed=9)], tmp_path, workers=1, episode_fn=fake_episode,
                         progress=False, resume=True)
    assert len(bench_records.load_records(tmp_path)) == 2  # untouched


@pytest.mark.parametrize("name, resume", [("episodes.jsonl", False), ("episodes.jsonl", True), ("config.json", True)])
def test_a_non_utf8_result_file_is_a_bench_output_error_naming_it(tmp_path, name, resume):
    configs = [FakeConfig(seed=s) for s in range(2)]
    runner.run_suite(configs, tmp_path, workers=1, episode_fn=fake_episode, progress=False, write_report=False)
    (tmp_path / name).write_bytes(b"\xff\xfd\x00 random bytes \x80")
    with pytest.raises(bench_records.BenchOutputError, match=rf"{tmp_path / name} is not a bench {name} \(") as info:
        runner.run_suite(configs, tmp_path, workers=1, episode_fn=fake_episode, progress=False, resume=resume)
    assert "\n" not in str(info.value)


def test_resume_of_an_empty_folder_runs_everything(tmp_path):
    metrics = runner.run_suite([FakeConfig(seed=0)], tmp_path / "new", workers=1, episode_fn=fake_episode,
                               progress=False, write_report=False, resume=True)
    assert metrics["progress"]["episodes_done"] == 1 and "resumes" not in metrics["config"]


def test_plot_log_keeps_what_the_plots_draw(tmp_path):
    log = fake_episode(FakeConfig()).log
    assert plots.plot_log("carry", ("wbc", "straight", "box", None), log) is None  # no carry plot uses a log
    assert sorted(plots.plot_log("carry", ("wbc", "stand", "desk", None), log)) == ["root_height_m", "t_s"]
    assert sorted(plots.plot_log("walk", ("wbc", "walk", None, None), log)) == [
        "t_s", "vel_cmd_heading_mps", "vel_robot_heading_mps"]
    force = {"t_s": np.arange(3.0), "force_disturbance_world_N": np.ones((3, 3)), "base_speed_mps": np.zeros(3),
             "base_pos_world_m": np.zeros((3, 3)), "root_height_m": np.ones(3), "label": np.array(["x"] * 3, object)}
    for suite, keys in plots.CURVE_LOG_KEYS.items():
        kept = plots.plot_log(suite, ("wbc", "stand", None, "push"), force)
        assert sorted(kept) == sorted(keys)
        metrics = {"suite": suite, "rows": []}
        full = plots.write_plots(metrics, {("wbc", "stand", None, "push"): force}, tmp_path / suite / "full")
        part = plots.write_plots(metrics, {("wbc", "stand", None, "push"): kept}, tmp_path / suite / "kept")
        assert [p.name for p in full] == [p.name for p in part] == [plots.SUITE_CURVES[suite][0]]


def test_atomic_writes_leave_no_tmp_and_keep_the_old_file_on_failure(tmp_path, monkeypatch):
    import errno
    import os

    from hybrid_cola import atomic_io

    path = tmp_path / "metrics.json"
    atomic_io.write_json_atomic(path, {"a": 1})
    with pytest.raises(ValueError):  # NaN is not JSON: fails halfway through the dump
        atomic_io.write_json_atomic(path, {"b": [1.0, float("nan")]})
    assert json.loads(path.read_text()) == {"a": 1} and sorted(os.listdir(tmp_path)) == ["metrics.json"]

    def refuse(src, dst):
        raise OSError(errno.EACCES, "Permission denied", str(src))

    monkeypatch.setattr(atomic_io.os, "replace", refuse)
    for write in (lambda: atomic_io.write_json_atomic(path, {"c": 3}),
                  lambda: atomic_io.write_bytes_atomic(path, b"{}"),
                  lambda: report.write_table_md(_known_metrics(), path)):
        with pytest.raises(PermissionError) as excinfo:
            write()
        assert excinfo.value.filename == str(path)  # the destination, not the tmp file
    assert json.loads(path.read_text()) == {"a": 1} and sorted(os.listdir(tmp_path)) == ["metrics.json"]
    monkeypatch.undo()

    import matplotlib.figure

    plots.write_plots(_known_metrics(), {}, tmp_path / "plots")
    before = (tmp_path / "plots" / "metrics_bars.png").read_bytes()

    def broken_savefig(self, fname, **kwargs):
        fname.write(b"half a PNG")
        raise RuntimeError("renderer crashed")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", broken_savefig)
    with pytest.raises(RuntimeError, match="renderer crashed"):
        plots.write_plots(_known_metrics(), {}, tmp_path / "plots")
    assert os.listdir(tmp_path / "plots") == ["metrics_bars.png"]
    assert (tmp_path / "plots" / "metrics_bars.png").read_bytes() == before


def test_full_disk_names_the_file_and_keeps_the_finished_episodes(tmp_path):
    """ENOSPC for real: metrics.json's temporary file is made a link to /dev/full after episode 1."""
    import errno
    import os

    from hybrid_cola.atomic_io import temp_path

    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    tmp = temp_path(tmp_path / "metrics.json")

    def episode_fn(cfg):
        if cfg.seed == 1:
            os.symlink("/dev/full", tmp)
        return fake_episode(cfg)

    with pytest.raises(OSError) as excinfo:
        runner.run_suite([FakeConfig(seed=s) for s in range(3)], tmp_path, workers=1, episode_fn=episode_fn,
                         progress=False)
    assert excinfo.value.errno == errno.ENOSPC and excinfo.value.filename == str(tmp_path / "metrics.json")
    assert not os.path.lexists(tmp)
    assert [r["seed"] for r in bench_records.load_records(tmp_path)] == [0, 1]  # appended before metrics.json
    assert json.loads((tmp_path / "metrics.json").read_text())["progress"]["episodes_done"] == 1


KILLED_SUITE = """
import os, signal, sys
sys.path[:0] = sys.argv[2:]
import test_runner as t
from hybrid_cola.bench import runner

def episode(cfg):
    if (cfg.controller, cfg.seed) == ("admittance", 1):
        os.kill(os.getpid(), signal.SIGKILL)
    return t.fake_episode(cfg)

runner.run_suite(t._walk_configs(), sys.argv[1], workers=1, episode_fn=episode, progress=False)
"""


def test_kill_9_then_resume_equals_an_uninterrupted_run(tmp_path):
    """A real SIGKILL of a bench process after 4 of 6 episodes; the resumed folder matches a full run."""
    import signal
    import subprocess
    from pathlib import Path

    out = tmp_path / "killed"
    proc = subprocess.run([sys.executable, "-c", KILLED_SUITE, str(out), str(Path(__file__).parent), str(Path(__file__).parents[1])],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert [r["index"] for r in bench_records.load_records(out)] == [0, 1, 2, 3]
    assert json.loads((out / "metrics.json").read_text())["progress"]["episodes_done"] == 4
    assert not (out / "table.md").exists() and not list(out.glob(".*.tmp*"))
    calls = []

    def episode_fn(cfg):
        calls.append(cfg.seed)
        return fake_episode(cfg)

    resumed = runner.run_suite(_walk_configs(), out, workers=1, episode_fn=episode_fn, progress=False, resume=True)
    full = runner.run_suite(_walk_configs(), tmp_path / "full", workers=1, episode_fn=fake_episode, progress=False)
    assert calls == [1, 2]
    assert _without_timing(resumed) == _without_timing(full)
    assert sorted(p.name for p in out.glob("*.png")) == sorted(p.name for p in (tmp_path / "full").glob("*.png"))


def test_in_process_episodes_run_torch_on_one_thread(tmp_path):
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    seen = []

    def episode_fn(cfg):
        seen.append(torch.get_num_threads())
        return fake_episode(cfg)

    try:
        runner.run_suite([FakeConfig(seed=s) for s in range(2)], tmp_path, workers=1, episode_fn=episode_fn, progress=False)
        assert seen == [1, 1]
        assert torch.get_num_threads() == 2  # restored
    finally:
        torch.set_num_threads(before)
