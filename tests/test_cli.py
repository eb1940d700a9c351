"""`hybrid-cola` CLI: exit codes, one-line errors, run output, bench output (fake episode loop)."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest

from hybrid_cola import cli
from hybrid_cola.robots.g1 import RobotDescriptionError
from hybrid_cola.viz.playback import LivePlayback

from conftest import FakeResult


class FakeLoop:
    """Stands in for the episode loop (`EpisodeSim.run` of `run`, the episode function of `bench`);
    `behaviour(cfg)` may raise. calls: (cfg, step callbacks, controller) of each episode."""

    def __init__(self):
        self.calls = []
        self.behaviour = None

    def __call__(self, cfg, callbacks=(), controller=None):
        self.calls.append((cfg, tuple(callbacks), controller))
        if self.behaviour is not None:
            self.behaviour(cfg)
        fell = cfg.seed == 7
        return FakeResult(cfg, fell, "pelvis below 0.3 m at t=3.2 s" if fell else None, sim_time_s=cfg.duration_s,
                          wall_time_s=cfg.duration_s / 4.0,
                          metrics={"lin_vel_err_mps": 0.125, "yaw_rate_err_radps": 0.25, "height_err_m": 0.0625,
                                   "partner_force_N": None if cfg.object is None else 12.5},
                          log={"t_s": np.arange(0.0, cfg.duration_s, 0.5)})


class FakeSim:
    """Stands in for `EpisodeSim`: a scene with a model, and `run` that calls the fake loop."""

    loop: FakeLoop

    def __init__(self, cfg, controller=None):
        self.cfg, self.controller = cfg, controller
        self.scene = types.SimpleNamespace(model="the episode's MjModel")

    def run(self, callbacks=()):
        return self.loop(self.cfg, callbacks, self.controller)


class FakeScene:
    """MeshcatViewer / Recorder stand-in: records what the CLI and the episode loop call."""

    instances: list = []

    def __init__(self, model):
        self.model, self.calls = model, []
        self.url = "http://fake"
        FakeScene.instances.append(self)

    @property
    def n_frames(self):
        return sum(1 for c in self.calls if c[0] == "add_frame")

    def update(self, data, arrows=None):
        self.calls.append(("update", data.model, arrows))

    def add_frame(self, data, t_s, arrows=None):
        self.calls.append(("add_frame", t_s))
        return True

    def save_html(self, path):
        self.calls.append(("save_html", path))
        return path

    def close(self):
        self.calls.append(("close",))


class FakeViewer(FakeScene):
    pass


class FakeRecorder(FakeScene):
    pass


@pytest.fixture
def loop(monkeypatch):
    """The real EpisodeConfig and registry (they check names and numbers) with a fake episode loop and viewer."""
    from hybrid_cola.bench import runner
    from hybrid_cola.sim import episode
    from hybrid_cola.viz import meshcat_viewer

    fake = FakeLoop()
    monkeypatch.setattr(FakeSim, "loop", fake, raising=False)
    monkeypatch.setattr(episode, "EpisodeSim", FakeSim)
    monkeypatch.setattr(runner, "run_configured_episode", fake)
    monkeypatch.setattr(meshcat_viewer, "MeshcatViewer", FakeViewer)
    monkeypatch.setattr(meshcat_viewer, "Recorder", FakeRecorder)
    monkeypatch.delenv(cli.DEBUG_ENV, raising=False)
    return fake


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("hybrid-cola: error: ") and "Traceback" not in err
    return lines[0]


def test_run_prints_metrics_and_exits_0(loop, capsys):
    assert cli.main(["run", "--scenario", "turn", "--object", "rod", "--seed", "3", "--duration", "8"]) == 0
    (cfg, callbacks, controller), = loop.calls
    assert (cfg.controller, cfg.scenario, cfg.object, cfg.seed, cfg.duration_s, cfg.suite) == ("wbc", "turn", "rod", 3, 8.0, "carry")
    assert callbacks == () and controller.name == "wbc"
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "episode   wbc / turn / rod, seed 3, 8 s"
    assert out[1].split() == ["lin_vel_err_mps", "0.1250", "m/s"]
    assert out[4].split() == ["partner_force_N", "12.5000", "N"]
    assert out[1].index("0.1250") == out[4].index("12.5000") + 1  # aligned (right-justified) column
    assert out[5] == "fell      no"
    assert out[6] == "time      8.00 s simulated in 2.00 s wall (realtime factor 4.00)"


def test_run_that_falls_exits_1_with_reason(loop, capsys):
    assert cli.main(["run", "--seed", "7", "--scenario", "walk", "--suite", "walk"]) == 1  # walk: no object
    cfg = loop.calls[0][0]
    assert cfg.object is None and cfg.suite == "walk"
    out = capsys.readouterr().out
    assert "fell      yes: pelvis below 0.3 m at t=3.2 s" in out
    assert "partner_force_N" in out and out.split("partner_force_N")[1].split()[0] == "-"


def test_object_none_in_any_case_means_no_object(loop):
    assert cli.main(["run", "--object", "None", "--scenario", "stand"]) == 0
    assert loop.calls[0][0].object is None and loop.calls[0][0].scenario == "stand"


def test_run_builds_viewer_and_recorder_from_the_episode_model(loop, tmp_path, capsys):
    record = tmp_path / "replays" / "out.html"
    data = types.SimpleNamespace(model="the episode's MjModel")

    def behaviour(cfg):  # what the episode loop does with its step callbacks
        _, callbacks, _ = loop.calls[-1]
        for callback in callbacks:
            callback(data, 0.04, {"partner": None})

    loop.behaviour = behaviour
    FakeScene.instances.clear()
    assert cli.main(["run", "--viz", "--record", str(record)]) == 0
    viewer, recorder = FakeScene.instances
    assert isinstance(viewer, FakeViewer) and isinstance(recorder, FakeRecorder)
    assert viewer.model == recorder.model == "the episode's MjModel"
    assert viewer.calls == [("update", "the episode's MjModel", {"partner": None}), ("close",)]
    assert recorder.calls == [("add_frame", 0.04), ("save_html", record), ("close",)]
    assert isinstance(loop.calls[0][1][0], LivePlayback) and loop.calls[0][1][0].viewer is viewer
    assert f"recording {record}" in capsys.readouterr().out


@pytest.mark.parametrize("argv, problem", [
    (["run", "--controller", "nope"], "unknown controller 'nope'"),
    (["run", "--scenario", "moonwalk"], "unknown scenario 'moonwalk'"),
    (["run", "--object", "piano"], "unknown object 'piano'"),
    (["run", "--duration", "0"], "--duration: must be a finite number of seconds in [0.1, 3600], got 0"),
    (["run", "--duration", "-5"], "--duration: must be a finite number of seconds in [0.1, 3600], got -5"),
    (["run", "--duration", "1e-9"], "--duration: must be a finite number of seconds in [0.1, 3600], got 1e-9"),
    (["run", "--duration", "3600.5"], "--duration: must be a finite number of seconds in [0.1, 3600], got 3600.5"),
    (["run", "--duration", "nan"], "--duration: must be a finite number of seconds in [0.1, 3600], got nan"),
    (["run", "--duration", "inf"], "--duration: must be a finite number of seconds in [0.1, 3600], got inf"),
    (["run", "--seed", "2147483648"], "--seed: must be <= 2147483647, got 2147483648"),
    (["run", "--seed", "-1"], "--seed: must be >= 0, got -1"),
    (["run", "--record", ""], "--record: must be a non-empty path, got ''"),
    (["run", "--record", "{tmp}"], "--record: must be a file path, got the folder '{tmp}'"),
    (["run", "--record", "{tmp}/new/"], "--record: must be a file path, got the folder '{tmp}/new/'"),
    (["run", "--seed", "abc"], "--seed: expected an integer, got 'abc'"),
    (["run", "--frobnicate"], "unrecognized arguments: --frobnicate"),
    (["run", "--suite", "jog"], "unknown suite 'jog'; choose from walk, walk-wide, carry"),
    (["run", "--scenario", "walk", "--object", "box"], "the walk scenario has no object: use object=None"),
    (["bench", "--suite", "jog", "--out", "{tmp}/o"], "unknown suite 'jog'; choose from walk, walk-wide, carry"),
    (["bench", "--controllers", "wbc,zzz", "--out", "{tmp}/o"], "unknown controller 'zzz'; choose from wbc, locomotion, admittance"),
    (["bench", "--controllers", "wbc,wbc", "--out", "{tmp}/o"], "controllers: duplicate names"),
    (["bench", "--episodes", "0", "--out", "{tmp}/o"], "--episodes: must be >= 1, got 0"),
    (["bench", "--episodes", "-2", "--out", "{tmp}/o"], "--episodes: must be >= 1, got -2"),
    (["bench", "--duration", "-1", "--out", "{tmp}/o"], "--duration: must be a finite number of seconds in [2, 3600], got -1"),
    (["bench", "--duration", "1e-9", "--out", "{tmp}/o"], "--duration: must be a finite number of seconds in [2, 3600]"),
    (["bench", "--duration", "1.5", "--out", "{tmp}/o"], "--duration: must be a finite number of seconds in [2, 3600]"),
    (["bench", "--duration", "4000", "--out", "{tmp}/o"], "--duration: must be a finite number of seconds in [2, 3600]"),
    (["bench", "--episodes", "10001", "--out", "{tmp}/o"], "--episodes: must be <= 10000, got 10001"),
    (["bench", "--suite", "collab", "--controllers", "wbc,admittance", "--episodes", "10000", "--out", "{tmp}/o"],
     "--episodes: the suite would run 480000 episodes (controllers x cells x episodes), more than 100000"),
    (["bench", "--workers", "0", "--out", "{tmp}/o"], "--workers: must be >= 1, got 0"),
    (["bench", "--workers", "257", "--out", "{tmp}/o"], "--workers: must be <= 256, got 257"),
    (["bench", "--seed", "4294967296", "--out", "{tmp}/o"], "--seed: must be <= 2147483647, got 4294967296"),
    (["bench", "--out", ""], "--out: must be a non-empty path, got ''"),
    (["bench", "--out", "  "], "--out: must be a non-empty path, got '"),
    (["bench", "--out", "{tmp}/o", "--resume", "--force"], "argument --force: not allowed with argument --resume"),
    (["train", "teacher", "--run-dir", ""], "--run-dir: must be a non-empty path, got ''"),
    (["train", "teacher", "--run-dir", "{tmp}/o", "--iterations", "10000001"], "--iterations: must be <= 10000000"),
    (["train", "student", "--run-dir", "{tmp}/o", "--iterations", "0"], "--iterations: must be >= 1, got 0"),
    (["train", "student", "--run-dir", "{tmp}/o", "--history", "0"], "--history: must be >= 1, got 0"),
    (["train", "student", "--run-dir", "{tmp}/o", "--history", "1001"], "--history: must be <= 1000, got 1001"),
    (["train", "student", "--run-dir", "{tmp}/o", "--history", "ten"], "--history: expected an integer, got 'ten'"),
    (["train", "student", "--run-dir", "{tmp}/o", "--network", "cnn"], "--network: invalid choice: 'cnn'"),
    (["train", "teacher", "--run-dir", "{tmp}/o", "--num-envs", "4097"], "--num-envs: must be <= 4096, got 4097"),
    (["train", "teacher", "--run-dir", "{tmp}/o", "--seed", "2147483648"], "--seed: must be <= 2147483647"),
    (["train", "teacher", "--run-dir", "{tmp}/o", "--checkpoint-every", "0"],
     "--checkpoint-every: must be a finite number of seconds in (0, 86400], got 0"),
    (["train", "teacher", "--run-dir", "{tmp}/o", "--checkpoint-every", "inf"],
     "--checkpoint-every: must be a finite number of seconds in (0, 86400], got inf"),
    (["train", "teacher", "--run-dir", "{tmp}/o", "--checkpoint-every", "86401"],
     "--checkpoint-every: must be a finite number of seconds in (0, 86400], got 86401"),
    (["export-onnx", "--checkpoint", "{tmp}/p.pt", "--out", ""], "--out: must be a non-empty path, got ''"),
    (["export-onnx", "--checkpoint", "{tmp}/p.pt", "--out", "{tmp}"], "--out: must be a file path, got the folder"),
    (["bench", "--suite", "walk"], "the following arguments are required: --out"),
    (["bench", "--out", "{tmp}/a_file/sub"], "--out '{tmp}/a_file/sub' is not writable"),
    (["bench", "--out", "{tmp}/o", "--backend", "dask"], "--backend: invalid choice: 'dask'"),
    (["bench", "--out", "{tmp}/o", "--address", "10.0.0.1:6379"], "--address: a Ray cluster address goes with --backend ray"),
    (["train", "teacher", "--run-dir", "{tmp}/o", "--address", "auto"], "--address: a Ray cluster address goes with --backend ray"),
    ([], "the following arguments are required: {run,bench,bench-env,train,export-onnx}"),
])
def test_bad_input_gives_one_line_and_exit_2(loop, capsys, tmp_path, argv, problem):
    (tmp_path / "a_file").write_text("a regular file, not a folder")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert cli.main(argv) == 2
    assert problem.replace("{tmp}", str(tmp_path)) in _one_error_line(capsys)
    assert loop.calls == [] and not (tmp_path / "o").exists()  # nothing ran, no output folder


def test_missing_robot_description_is_one_line(loop, capsys):
    def behaviour(cfg):
        raise RobotDescriptionError("robot description not found: G1 URDF missing\n(install example-robot-data)")

    loop.behaviour = behaviour
    assert cli.main(["run"]) == 2
    assert _one_error_line(capsys).endswith("robot description not found: G1 URDF missing (install example-robot-data)")


def test_missing_robot_description_in_bench_is_one_line(loop, capsys, tmp_path):
    def behaviour(cfg):
        raise RobotDescriptionError("robot description not found")

    loop.behaviour = behaviour
    assert cli.main(["bench", "--suite", "walk", "--out", str(tmp_path), "--workers", "1", "--no-progress"]) == 2
    assert _one_error_line(capsys) == "hybrid-cola: error: robot description not found"


def test_unexpected_error_is_one_line_with_type_and_hint(loop, capsys):
    loop.behaviour = lambda cfg: 1 / 0
    assert cli.main(["run"]) == 3
    line = _one_error_line(capsys)
    assert "ZeroDivisionError: division by zero" in line and "HYBRID_COLA_DEBUG=1" in line


def test_help_exits_0(loop, capsys):
    assert cli.main(["bench", "--help"]) == 0
    assert "--controllers" in capsys.readouterr().out


def test_bench_writes_results(loop, capsys, tmp_path):
    out = tmp_path / "walk"
    argv = ["bench", "--suite", "walk", "--controllers", "wbc,admittance", "--episodes", "2", "--seed", "4",
            "--duration", "5", "--out", str(out), "--workers", "1", "--no-progress"]
    assert cli.main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert [(r["controller"], r["episodes"], r["seeds"]) for r in metrics["rows"]] == [("wbc", 2, [4, 5]), ("admittance", 2, [4, 5])]
    assert metrics["rows"][0]["lin_vel_err_mps"] == 0.125 and metrics["rows"][0]["realtime_factor"] == 4.0
    assert metrics["config"]["spec"]["controllers"] == ["wbc", "admittance"]
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 4
    stdout = capsys.readouterr().out
    assert "| wbc | walk | none | 2/2 (100 %) | 0.125 ± 0.000 |" in stdout
    assert all(c.duration_s == 5.0 for c, _, _ in loop.calls)


def _walk_bench(out, *extra):
    return ["bench", "--suite", "walk", "--controllers", "wbc,admittance", "--episodes", "2", "--duration", "5",
            "--out", str(out), "--workers", "1", "--no-progress", *extra]


def test_bench_with_results_needs_resume_or_force(loop, capsys, tmp_path):
    out = tmp_path / "walk"
    assert cli.main(_walk_bench(out)) == 0
    assert len(loop.calls) == 4
    capsys.readouterr()
    assert cli.main(_walk_bench(out)) == 2
    line = _one_error_line(capsys)
    assert f"output folder {out} already holds 4 finished episodes" in line and "--resume" in line and "--force" in line
    assert len(loop.calls) == 4  # nothing ran
    assert cli.main(_walk_bench(out, "--resume")) == 0  # everything finished: nothing to run, report rebuilt
    assert len(loop.calls) == 4
    assert "| wbc | walk | none | 2/2 (100 %) |" in capsys.readouterr().out
    assert cli.main(_walk_bench(out, "--force")) == 0  # overwrite: every episode again
    assert len(loop.calls) == 8 and len((out / "episodes.jsonl").read_text().splitlines()) == 4


def test_bench_resume_continues_and_refuses_other_arguments(loop, capsys, tmp_path):
    out = tmp_path / "walk"

    def interrupt(cfg):
        if cfg.controller == "admittance" and cfg.seed == 1:
            raise KeyboardInterrupt

    loop.behaviour = interrupt
    assert cli.main(_walk_bench(out)) == 130
    assert "continue it with --resume" in _one_error_line(capsys)
    assert [c.controller for c, _, _ in loop.calls] == ["wbc", "wbc", "admittance", "admittance"]
    loop.behaviour = None
    assert cli.main(_walk_bench(out, "--duration", "6", "--resume")) == 2  # the last --duration wins: 6 s
    line = _one_error_line(capsys)
    assert f"episode 0 differs from {out / 'config.json'} in field 'duration_s' (5.0 there, 6.0 now)" in line
    assert len(loop.calls) == 4
    assert cli.main(_walk_bench(out, "--resume")) == 0
    assert [(c.controller, c.seed) for c, _, _ in loop.calls[4:]] == [("admittance", 1)]  # only the unfinished one
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["progress"] == {"episodes_done": 4, "episodes_total": 4}
    assert [r["index"] for r in map(json.loads, (out / "episodes.jsonl").read_text().splitlines())] == [0, 1, 2, 3]
    assert [r["episodes_done"] for r in metrics["config"]["resumes"]] == [3]


def test_full_disk_is_one_line_naming_the_file(loop, capsys, tmp_path):
    """ENOSPC for real: the temporary file of metrics.json is a link to /dev/full."""
    import os

    from hybrid_cola.atomic_io import temp_path

    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    out = tmp_path / "walk"
    out.mkdir()
    os.symlink("/dev/full", temp_path(out / "metrics.json"))
    assert cli.main(_walk_bench(out)) == 2
    assert _one_error_line(capsys) == f"hybrid-cola: error: {out / 'metrics.json'}: No space left on device"
    assert not os.path.lexists(temp_path(out / "metrics.json")) and not (out / "metrics.json").exists()
    assert json.loads((out / "config.json").read_text())["episodes_total"] == 4  # written before, intact


def test_os_error_message_names_the_file_once():
    import errno

    assert cli.os_error_message(OSError(errno.ENOSPC, "No space left on device", "/o/m.json")) == \
        "/o/m.json: No space left on device"
    assert cli.os_error_message(OSError("cannot write /o/m.json: disk full")) == "cannot write /o/m.json: disk full"
