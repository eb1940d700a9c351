"""One writer per output folder: `hybrid_cola.folder_lock` and its use by the bench and training."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hybrid_cola.folder_lock import LOCK_FILE, FolderBusyError, exclusive_folder
from hybrid_cola.learning import train as train_mod
from hybrid_cola.learning.train_config import TeacherTrainConfig

HOLDER = """
import sys, time
from hybrid_cola.folder_lock import exclusive_folder
with exclusive_folder(sys.argv[1], "test folder"):
    print("held", flush=True)
    time.sleep(60)
"""


def test_a_second_holder_is_refused_naming_the_folder_and_the_pid(tmp_path):
    import os

    with exclusive_folder(tmp_path, "bench results folder") as lock_path:
        assert lock_path == tmp_path / LOCK_FILE
        with pytest.raises(FolderBusyError, match=rf"{tmp_path}: this bench results folder is in use by another "
                                                  rf"process \(pid {os.getpid()}\)"):
            with exclusive_folder(tmp_path, "bench results folder"):
                pass
    with exclusive_folder(tmp_path, "bench results folder"):  # released at the block's end
        pass


def test_the_lock_dies_with_its_holder_even_on_kill_9(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(FolderBusyError, match=rf"pid {holder.pid}\)"):
            with exclusive_folder(tmp_path, "test folder"):
                pass
    finally:
        holder.kill()
        holder.wait(timeout=10)
    with exclusive_folder(tmp_path, "test folder"):  # no stale lock after kill -9
        pass


def test_a_training_run_into_a_held_folder_stops_before_building_anything(tmp_path, monkeypatch):
    def no_env(*args, **kwargs):
        raise AssertionError("an env was built for a busy run folder")

    monkeypatch.setattr("hybrid_cola.learning.vec_env.CollabVecEnv", no_env)
    with exclusive_folder(tmp_path, "training run folder"):
        with pytest.raises(FolderBusyError, match="training run folder is in use"):
            train_mod.train(TeacherTrainConfig(num_envs=2, iterations=1), tmp_path, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == [LOCK_FILE]


def test_cli_bench_into_a_busy_folder_is_a_one_line_usage_error(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        proc = subprocess.run([sys.executable, "-m", "hybrid_cola.cli", "bench", "--suite", "walk", "--episodes", "1",
                               "--out", str(out), "--no-progress"], capture_output=True, text=True, timeout=120)
    finally:
        holder.kill()
        holder.wait(timeout=10)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"pid {holder.pid}" in lines[0] and str(out) in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]
