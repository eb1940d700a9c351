"""The paper's experiment suites (collab, force-ramp, vertical-force, push) and force disturbances.

Suite bookkeeping runs on a fake episode function with synthetic logs whose numbers are known;
one short real episode checks that a disturbance on the palms reaches the wrist F/T sensors.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest

from hybrid_cola.bench import metrics as bench_metrics
from hybrid_cola.bench import plots, report, runner, suites
from hybrid_cola.bench import records as bench_records
from hybrid_cola.sim.disturbance import ForceDisturbance, apply_force

from conftest import FakeResult

T_975_DOF2 = 4.302652729911275  # Student t 97.5 % quantile, 2 degrees of freedom (tables)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DT_S = 0.1


@dataclass(frozen=True)
class FakeConfig:
    controller: str = "wbc"
    scenario: str = "stand"
    object: str | None = None
    seed: int = 0
    duration_s: float = 8.0
    suite: str = "push"
    speed_mps: float = 0.3
    randomize: bool = False
    state: str = "estimated"
    disturbance: ForceDisturbance | None = None
    partner_mode: str = "scripted"


@pytest.fixture
def fake_episode_configs(monkeypatch):
    """Suites build FakeConfigs, and the default controller set is wbc and admittance."""
    from hybrid_cola import registry
    from hybrid_cola.sim import episode

    monkeypatch.setattr(episode, "EpisodeConfig", FakeConfig)
    monkeypatch.setattr(registry, "available_controllers", lambda: ("wbc", "admittance"))
    return episode


# -- disturbance schedule ----------------------------------------------------------------------

def test_force_ramp_schedule_numbers():
    ramp = ForceDisturbance("hands", (2.0, 0.0, 0.0), start_N=0.0, end_N=40.0, ramp_start_s=2.0, ramp_duration_s=10.0)
    assert ramp.direction_world == (1.0, 0.0, 0.0)  # normalised
    assert ramp.force_N(1.999).tolist() == [0.0, 0.0, 0.0]
    assert ramp.force_N(2.0).tolist() == [0.0, 0.0, 0.0]
    assert ramp.force_N(4.5) == pytest.approx([10.0, 0.0, 0.0])  # 2.5 s of 4 N/s
    assert ramp.force_N(12.0) == pytest.approx([40.0, 0.0, 0.0]) and ramp.force_N(30.0) == pytest.approx([40.0, 0, 0])
    assert ramp.ramp_end_s == 12.0
    assert ramp.label == "hands 40 N forward (20 N/palm), 10 s ramp"

    offset = ForceDisturbance("torso", (0.0, 3.0, -4.0), start_N=10.0, end_N=20.0, ramp_start_s=1.0, ramp_duration_s=2.0)
    assert offset.magnitude_N(0.5) == 0.0 and offset.magnitude_N(1.0) == 10.0 and offset.magnitude_N(2.5) == 17.5
    assert offset.force_N(2.5) == pytest.approx([0.0, 0.6 * 17.5, -0.8 * 17.5])

    step = ForceDisturbance("hands", (0, 0, -1), start_N=0.0, end_N=20.0, ramp_start_s=2.0, ramp_duration_s=0.0)
    assert step.magnitude_N(1.99) == 0.0 and step.magnitude_N(2.0) == 20.0
    assert step.label == "hands 20 N down (10 N/palm)"
    assert offset.label == "torso 10-20 N along (0.00, 0.60, -0.80), 2 s ramp"


@pytest.mark.parametrize("kwargs, field_name", [
    ({"target": "feet"}, "target"), ({"direction_world": (0.0, 0.0, 0.0)}, "direction_world"),
    ({"direction_world": (1.0, 0.0)}, "direction_world"), ({"end_N": -1.0}, "end_N"),
    ({"start_N": float("nan")}, "start_N"), ({"ramp_start_s": -0.1}, "ramp_start_s"),
    ({"ramp_duration_s": float("inf")}, "ramp_duration_s"), ({"end_N": True}, "end_N"),
])
def test_force_disturbance_rejects_bad_fields(kwargs, field_name):
    with pytest.raises(ValueError, match=f"ForceDisturbance.{field_name}"):
        ForceDisturbance(**kwargs)


def test_apply_force_splits_and_moves_the_force_to_the_sites():
    import mujoco

    model = mujoco.MjModel.from_xml_string("""
    <mujoco><worldbody>
      <body name="a" pos="0 0.2 1"><freejoint/><geom size="0.05" mass="1"/><site name="pa" pos="0.1 0 0"/></body>
      <body name="b" pos="0 -0.2 1"><freejoint/><geom size="0.05" mass="1"/><site name="pb" pos="0 0 -0.3"/></body>
    </worldbody></mujoco>""")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    a, b = model.body("a").id, model.body("b").id
    apply_force(data, (a, b), np.array([20.0, 0.0, -10.0]), (model.site("pa").id, model.site("pb").id))
    assert data.xfrc_applied[a].tolist() == pytest.approx([10.0, 0.0, -5.0, 0.0, 0.5, 0.0])  # (0.1,0,0) x (10,0,-5)
    assert data.xfrc_applied[b].tolist() == pytest.approx([10.0, 0.0, -5.0, 0.0, -3.0, 0.0])  # (0,0,-0.3) x (10,0,-5)
    apply_force(data, (a,), np.array([0.0, 4.0, 0.0]))
    assert data.xfrc_applied[a].tolist() == [0.0, 4.0, 0.0, 0.0, 0.0, 0.0]


def test_episode_config_accepts_only_a_force_disturbance():
    episode = pytest.importorskip("hybrid_cola.sim.episode")
    cfg = episode.EpisodeConfig(scenario="stand", object=None, suite="push", disturbance=ForceDisturbance())
    assert cfg.disturbance.end_N == 20.0
    with pytest.raises(ValueError, match="disturbance"):
        episode.EpisodeConfig(scenario="stand", object=None, disturbance="hands")


# -- suite definitions -------------------------------------------------------------------------

def test_collab_suite_cells_seeds_and_speeds(fake_episode_configs):
    configs = suites.make_suite("collab")
    spec = suites.SuiteSpec("collab")
    assert spec.controllers == ("wbc", "admittance") and spec.episodes == 5 and spec.duration_s == 8.0
    assert len(configs) == 2 * 6 * 4 * 5  # controllers x scenarios x objects x seeds
    wbc = [c for c in configs if c.controller == "wbc"]
    cells = list(dict.fromkeys((c.object, c.scenario) for c in wbc))
    assert cells[:6] == [("box", s) for s in ("straight", "turn", "backward", "lateral", "squat", "slope")]
    assert {o for o, _ in cells} == {"box", "rod", "stretcher", "desk"} and len(cells) == 24
    assert [c.seed for c in wbc[:10]] == list(range(10))  # cell c, episode k -> c * 5 + k
    assert [c.speed_mps for c in wbc[:5]] == [0.3, 0.4, 0.5, 0.3, 0.4]
    assert all(c.randomize and c.duration_s == 8.0 and c.suite == "collab" and c.disturbance is None for c in configs)
    assert [c.seed for c in wbc] == [c.seed for c in configs if c.controller == "admittance"]

    narrow = suites.make_suite("collab", ["admittance"], episodes=1, seed=3, duration_s=4.0,
                               scenarios=("straight", "turn"), objects=("box",))
    assert [(c.scenario, c.object, c.seed, c.duration_s) for c in narrow] == [("straight", "box", 3, 4.0), ("turn", "box", 4, 4.0)]
    with pytest.raises(ValueError, match="scenarios"):
        suites.SuiteSpec("push", scenarios=("straight",))


def test_collab_test_and_lead_are_the_collab_cells_on_other_seeds_and_roles(fake_episode_configs):
    collab = suites.make_suite("collab", ["wbc"])
    test = suites.make_suite("collab-test", ["wbc"])
    cell = [(c.scenario, c.object, c.speed_mps, c.duration_s, c.randomize) for c in collab]
    assert [(c.scenario, c.object, c.speed_mps, c.duration_s, c.randomize) for c in test] == cell
    assert [c.seed for c in test] == [suites.COLLAB_TEST_SEED_OFFSET + c.seed for c in collab]
    assert min(c.seed for c in test) > max(c.seed for c in suites.make_suite("collab", ["wbc"], episodes=10000, seed=1000))
    assert {c.suite for c in test} == {"collab-test"} and {c.partner_mode for c in test} == {"scripted"}
    assert suites.SuiteSpec("lead").controllers == ("wbc", "admittance-leader", "student-leader", "student")
    lead = suites.make_suite("lead", ["wbc"])
    assert [(c.scenario, c.object, c.seed) for c in lead] == [(c.scenario, c.object, c.seed) for c in collab]
    assert {c.partner_mode for c in lead} == {"follower"} and {c.suite for c in lead} == {"lead"}
    narrow = suites.make_suite("lead", ["wbc"], episodes=1, scenarios=("squat",), objects=("rod",))
    assert [(c.scenario, c.object, c.partner_mode) for c in narrow] == [("squat", "rod", "follower")]


def test_disturbance_suites_cells(fake_episode_configs):
    ramp = suites.make_suite("force-ramp", ["wbc"], episodes=2)
    assert [(c.scenario, c.object, c.seed, c.duration_s, c.randomize) for c in ramp] == [
        ("stand", None, 0, 13.0, True), ("stand", None, 1, 13.0, True)]
    d = ramp[0].disturbance
    assert (d.target, d.direction_world, d.start_N, d.end_N, d.ramp_start_s, d.ramp_duration_s) == (
        "hands", (1.0, 0.0, 0.0), 0.0, 40.0, 2.0, 10.0)

    vertical = suites.make_suite("vertical-force", ["wbc"], episodes=1)
    assert [(c.disturbance.direction_world, c.disturbance.end_N, c.disturbance.start_N, c.seed) for c in vertical] == [
        ((0.0, 0.0, -1.0), 20.0, 0.0, 0), ((0.0, 0.0, -1.0), 40.0, 0.0, 1)]  # 10 and 20 N on EACH palm
    assert vertical[0].duration_s == 8.0

    push = suites.make_suite("push", episodes=1)  # default: every controller
    torso_steady = [(d, f) for f in (20.0, 40.0) for d in ((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0))]
    impulses = [(d, 100.0) for d in ((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0))]
    for controller in ("wbc", "admittance"):
        rows = [c for c in push if c.controller == controller]
        got = [(c.disturbance.target, c.disturbance.direction_world, c.disturbance.end_N, c.disturbance.hold_s) for c in rows]
        assert got == ([("torso", d, f, None) for d, f in torso_steady] + [("torso", d, f, 0.1) for d, f in impulses]
                       + [("hands", (1.0, 0.0, 0.0), 20.0, None)])
    steady = [c for c in push if c.disturbance.hold_s is None]
    assert {(c.disturbance.ramp_start_s, c.disturbance.ramp_duration_s, c.duration_s) for c in steady} == {(2.0, 1.0, 8.0)}
    impulse = next(c.disturbance for c in push if c.disturbance.hold_s is not None)
    # 100 N x 0.1 s from t = 2 s: on at 2.05 s, off from 2.1 s
    assert (impulse.magnitude_N(1.99), impulse.magnitude_N(2.05), impulse.magnitude_N(2.1)) == (0.0, 100.0, 0.0)
    assert impulse.label == "torso 100 N for 0.1 s forward"
    walk_wide = suites.make_suite("walk-wide", ["wbc"], episodes=2)
    assert [(c.scenario, c.object, c.seed, c.duration_s) for c in walk_wide] == [("walk-wide", None, 0, 20.0), ("walk-wide", None, 1, 20.0)]
    assert suites.SuiteSpec("walk").controllers == ("wbc",) and suites.SuiteSpec("carry").episodes == 1


@pytest.mark.parametrize("name, kwargs", [
    ("walk", dict(episodes=3)), ("carry", dict(episodes=2)), ("carry", dict(episodes=2, objects=("rod",))),
    ("collab", dict()), ("collab", dict(episodes=1, scenarios=("turn", "slope"))), ("force-ramp", dict()),
    ("vertical-force", dict(episodes=2)), ("push", dict(controllers=("wbc",))),
])
def test_num_episodes_counts_the_configs_without_building_them(fake_episode_configs, name, kwargs):
    spec = suites.SuiteSpec(name, **kwargs)
    assert spec.num_episodes() == len(spec.episode_configs())


def test_cli_counts_a_huge_suite_before_building_it(fake_episode_configs, monkeypatch, capsys, tmp_path):
    from hybrid_cola import cli

    def never(self, config_cls=None):
        raise AssertionError("episode_configs built")

    monkeypatch.setattr(suites.SuiteSpec, "episode_configs", never)
    argv = ["bench", "--suite", "collab", "--episodes", "2500", "--out", str(tmp_path / "o")]
    assert cli.main(argv) == 2  # 2 controllers x 24 cells x 2500 = 120000 episodes
    assert "--episodes: the suite would run 120000 episodes" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# -- per-episode suite metrics -----------------------------------------------------------------

def test_move_threshold_ignores_motion_before_the_force():
    force = np.zeros((6, 3))
    force[2:, 0] = [5.0, 10.0, 15.0, 20.0]
    speed = np.array([0.3, 0.3, 0.01, 0.04, 0.06, 0.2])  # fast while unforced: not counted
    assert bench_metrics.move_threshold_N(force, speed) == 15.0
    assert bench_metrics.move_threshold_N(force, speed, speed_threshold_mps=0.5) is None


def test_root_height_drop_displacement_and_speed():
    t_s = np.arange(0, 81) * DT_S  # 0 .. 8 s
    force = np.zeros((81, 3))
    force[20:] = [3.0, 4.0, 0.0]  # on from t = 2 s, direction (0.6, 0.8)
    h_m = np.where(t_s < 1.0, 0.9, np.where(t_s < 2.0, 0.72, np.where(t_s >= 6.0 - 1e-9, 0.70, 0.65)))
    # before the force = [1, 2) s at 0.72; the last 2 s ([6, 8] s) at 0.70
    assert bench_metrics.root_height_drop_m(t_s, h_m, force) == pytest.approx(-0.02)
    assert bench_metrics.root_height_drop_m(t_s[:35], h_m[:35], force[:35]) is None  # ends at 3.4 s: 1.4 s under force
    assert bench_metrics.root_height_drop_m(t_s, h_m, np.zeros((81, 3))) is None  # no force
    pos = np.zeros((81, 3))
    pos[:, 0] = 0.1 * t_s  # moving +x at 0.1 m/s
    assert bench_metrics.displacement_along_force_m(pos, force) == pytest.approx(0.6 * 0.1 * 6.0)
    assert bench_metrics.displacement_along_force_m(pos, np.tile([0.0, 0.0, -5.0], (81, 1))) is None  # vertical force
    speed = np.where(t_s < 2.0, 1.0, 0.25)
    assert bench_metrics.mean_speed_under_force_mps(speed, force) == pytest.approx(0.25)
    error = np.tile([3.0, 0.0, 4.0], (81, 1))
    error[:10] = 100.0  # the first second is skipped
    assert bench_metrics.rms_N(t_s, error) == pytest.approx(5.0)


def test_root_height_drop_needs_a_full_window_under_force():
    t_s = np.arange(0, 41) * DT_S  # 0 .. 4 s, force from 2.5 s: only 1.5 s under force
    force = np.zeros((41, 3))
    force[25:, 2] = -20.0
    assert bench_metrics.root_height_drop_m(t_s, np.full(41, 0.7), force) is None
    assert bench_metrics.root_height_drop_m(t_s, np.full(41, 0.7), force, window_s=1.0) == pytest.approx(0.0)


# -- suites end to end on synthetic episodes ---------------------------------------------------

def synthetic_episode(cfg: FakeConfig) -> FakeResult:
    """Synthetic logs with known responses (the numbers the tests below compute by hand).

    force-ramp (0 -> 40 N from 2 s at 4 N/s, logged every 0.1 s): the speed jumps to 0.2 m/s at
    sample 40 + 10 seed, where the force is 8 + 4 seed N (before the force it is 0.3 m/s: ignored).
    vertical-force: pelvis 0.72 m before the force, then 0.72 - total force / 1000 m.
    push: the pelvis moves +x at 0.1 m/s (hands) or -0.01 m/s (torso) once the force is on.
    Controller "admittance" logs a force estimate error of norm 5 N.
    """
    n = round(cfg.duration_s / DT_S) + 1
    t_s = np.arange(n) * DT_S
    force = np.array([cfg.disturbance.force_N(t) for t in t_s])
    on = np.linalg.norm(force, axis=1) > 0
    k = np.arange(n)
    speed = np.where(k < 20, 0.3, np.where(k >= 40 + 10 * cfg.seed, 0.2, 0.01))
    h_m = np.where(on, 0.72 - np.linalg.norm(force, axis=1) / 1000.0, 0.72)
    velocity_x = 0.1 if cfg.disturbance.target == "hands" else -0.01
    pos = np.zeros((n, 3))
    pos[:, 0] = np.where(on, velocity_x * (t_s - cfg.disturbance.ramp_start_s), 0.0)
    log = {"t_s": t_s, "force_disturbance_world_N": force, "base_speed_mps": speed, "root_height_m": h_m,
           "base_pos_world_m": pos}
    if cfg.controller == "admittance":
        log["force_estimate_error_N"] = np.tile([3.0, 4.0, 0.0], (n, 1))
    return FakeResult(cfg, fell=False, failure_reason=None, sim_time_s=cfg.duration_s, wall_time_s=cfg.duration_s / 4,
                      metrics={"lin_vel_err_mps": 0.01 * (cfg.seed + 1), "yaw_rate_err_radps": 0.0,
                               "height_err_m": None, "partner_force_N": None}, log=log)


def _every_metric_has_a_ci(row):
    return all(key in row and key + report.CI_SUFFIX in row for key in report.METRIC_KEYS)


def test_force_ramp_suite_rows_thresholds_and_plot(fake_episode_configs, tmp_path):
    configs = suites.make_suite("force-ramp", episodes=3, seed=0)
    metrics = runner.run_suite(configs, tmp_path, workers=1, episode_fn=synthetic_episode, progress=False)
    assert [(r["controller"], r["condition"], r["seeds"]) for r in metrics["rows"]] == [
        ("wbc", "hands 40 N forward (20 N/palm), 10 s ramp", [0, 1, 2]), ("admittance", "hands 40 N forward (20 N/palm), 10 s ramp", [0, 1, 2])]
    wbc, adm = metrics["rows"]
    assert all(_every_metric_has_a_ci(r) for r in metrics["rows"])
    assert wbc["move_threshold_N"] == pytest.approx(12.0)  # thresholds 8, 12, 16 N
    assert wbc["move_threshold_N_ci95"] == pytest.approx(T_975_DOF2 * 4.0 / math.sqrt(3))
    assert wbc["lin_vel_err_mps"] == pytest.approx(0.02)
    assert wbc["force_estimation_rms_N"] is None and adm["force_estimation_rms_N"] == pytest.approx(5.0)
    records = bench_records.load_records(tmp_path)
    assert [r["metrics"]["move_threshold_N"] for r in records[:3]] == pytest.approx([8.0, 12.0, 16.0])
    assert json.loads((tmp_path / "metrics.json").read_text()) == metrics
    table = (tmp_path / "table.md").read_text()
    header = next(line for line in table.splitlines() if line.startswith("| Controller | Scenario"))
    assert header == ("| Controller | Scenario | Object | Disturbance | Success | Move threshold (N) | "
                      "Force est. RMS (N) | RTF |")
    assert "| wbc | stand | none | hands 40 N forward (20 N/palm), 10 s ramp | 3/3 (100 %) | 12.0 ± 9.9 | – | 4.00 |" in table
    for name in ("force_ramp.png", "metrics_bars.png"):
        assert (tmp_path / name).read_bytes().startswith(PNG_SIGNATURE)
    assert not (tmp_path / "root_height.png").exists()  # that plot is the desk drift check
    x_N, speed = plots.speed_vs_force(synthetic_episode(configs[0]).log)
    assert x_N[0] == pytest.approx(0.4) and x_N[-1] == pytest.approx(40.0) and speed[20] == 0.2  # 8 N at sample 40


def test_vertical_force_and_push_suites(fake_episode_configs, tmp_path):
    vertical = runner.run_suite(suites.make_suite("vertical-force", ["wbc"], episodes=2), tmp_path / "v",
                                workers=1, episode_fn=synthetic_episode, progress=False)
    ten, twenty = vertical["rows"]
    assert (ten["condition"], twenty["condition"]) == ("hands 20 N down (10 N/palm), 1 s ramp", "hands 40 N down (20 N/palm), 1 s ramp")
    assert (ten["seeds"], twenty["seeds"]) == ([0, 1], [2, 3])
    assert ten["root_height_drop_m"] == pytest.approx(-0.020) and ten["root_height_drop_m_ci95"] == pytest.approx(0.0)
    assert twenty["root_height_drop_m"] == pytest.approx(-0.040)
    assert (tmp_path / "v" / "vertical_force.png").read_bytes().startswith(PNG_SIGNATURE)
    assert "| Root height change (m) |" in (tmp_path / "v" / "table.md").read_text()

    push = runner.run_suite(suites.make_suite("push", ["wbc"], episodes=1), tmp_path / "p",
                            workers=1, episode_fn=synthetic_episode, progress=False)
    rows = {r["condition"]: r for r in push["rows"]}
    assert len(rows) == 10
    torso, hands = rows["torso 20 N forward, 1 s ramp"], rows["hands 20 N forward (10 N/palm), 1 s ramp"]
    # force on from 2 s (the first sample with a force is t = 2.1 s, 0.1 s into the ramp) to 8 s
    assert hands["displacement_m"] == pytest.approx(0.1 * (8.0 - 2.1))
    assert torso["displacement_m"] == pytest.approx(-0.01 * (8.0 - 2.1))
    # the hands cell (the last of 10) has seed 9: its speed switch (sample 40 + 10 x 9) is past the
    # end, so it moves at 0.01 m/s throughout; the torso cell of seed 0 switches at sample 40
    assert hands["seeds"] == [9] and hands["mean_speed_mps"] == pytest.approx(0.01)
    assert torso["seeds"] == [0] and torso["mean_speed_mps"] == pytest.approx((19 * 0.01 + 41 * 0.2) / 60)
    assert all(_every_metric_has_a_ci(r) for r in push["rows"])
    assert (tmp_path / "p" / "push.png").read_bytes().startswith(PNG_SIGNATURE)


def test_collab_rows_table_and_bars(fake_episode_configs, tmp_path):
    def episode_fn(cfg):
        return FakeResult(cfg, fell=cfg.seed % 5 == 4, failure_reason=None, sim_time_s=cfg.duration_s,
                          wall_time_s=cfg.duration_s / 5, log={},
                          metrics={"lin_vel_err_mps": 0.1 + 0.01 * (cfg.seed % 5), "yaw_rate_err_radps": 0.02,
                                   "height_err_m": 0.01, "partner_force_N": 10.0 * cfg.speed_mps})

    configs = suites.make_suite("collab", ["wbc"], scenarios=("straight",), objects=("box", "rod"))
    metrics = runner.run_suite(configs, tmp_path, workers=1, episode_fn=episode_fn, progress=False)
    box, rod = metrics["rows"]
    assert (box["object"], box["seeds"], rod["seeds"]) == ("box", [0, 1, 2, 3, 4], [5, 6, 7, 8, 9])
    assert box["condition"] is None and box["episodes"] == 5 and box["falls"] == 1
    assert box["lin_vel_err_mps"] == pytest.approx(0.12)  # 0.10 .. 0.14
    assert box["partner_force_N"] == pytest.approx(10.0 * (0.3 + 0.4 + 0.5 + 0.3 + 0.4) / 5)
    assert all(_every_metric_has_a_ci(r) for r in metrics["rows"])
    table = (tmp_path / "table.md").read_text()
    assert "| Controller | Scenario | Object | Success | Lin. vel. err. (m/s) | Yaw rate err. (rad/s) |" in table
    assert "| wbc | straight | box | 4/5 (80 %) | 0.120 ± 0.020 |" in table
    assert (tmp_path / "metrics_bars.png").read_bytes().startswith(PNG_SIGNATURE)


# -- one real episode --------------------------------------------------------------------------

def test_real_episode_force_on_the_palms_reaches_the_wrist_sensors():
    episode = pytest.importorskip("hybrid_cola.sim.episode")
    push = ForceDisturbance("hands", (1.0, 0.0, 0.0), start_N=0.0, end_N=20.0, ramp_start_s=1.0, ramp_duration_s=1.0)
    result = episode.run_episode(episode.EpisodeConfig(controller="wbc", scenario="stand", object=None, duration_s=3.0,
                                                       suite="push", disturbance=push))
    assert not result.fell, result.failure_reason
    log = result.log
    t_s = log["t_s"]
    assert log["force_disturbance_world_N"].shape == (len(t_s), 3) and log["base_speed_mps"].shape == t_s.shape
    assert log["force_disturbance_world_N"][np.searchsorted(t_s, 1.5)] == pytest.approx([10.0, 0.0, 0.0])
    ft = log["force_hands_ft_world_N"]
    before, held = t_s < 1.0, t_s >= 2.0
    assert np.max(np.abs(ft[before & (t_s > 0.2)])) < 1.0  # hand weight compensated: ~0 without a force
    assert np.abs(ft[held, 0] - 20.0).max() < 1.0  # the sensors read the 20 N push on the palms
    assert np.abs(ft[held, 1:]).max() < 1.5
    # the WBC is told the load and leans against it: the pelvis goes back by a few cm
    metrics = bench_metrics.suite_episode_metrics(log)
    assert -0.08 < metrics["displacement_m"] < -0.01
