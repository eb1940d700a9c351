"""Loading a file runs no code: a malicious pickle fed to every path that loads a torch file
(`run --policy`, `bench --policy`, `export-onnx --checkpoint`, `train student --teacher`,
`train teacher --init-from`, `train --resume`) is refused before anything runs: exit 2, one line on
stderr naming the file, and the payload's marker file is never written."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
import torch

from hybrid_cola import cli

from conftest import legacy_student_payload


class _Payload:
    """Unpickling this calls exec(code): the classic pickle code-execution attack."""

    def __init__(self, marker: Path):
        self.code = f"open({str(marker)!r}, 'w').write('code ran')"

    def __reduce__(self):
        return (exec, (self.code,))


def _write_malicious(path: Path, marker: Path, how: str) -> Path:
    """A file that runs exec() when unpickled: a torch.save zip file, or a plain pickle (protocol 2:
    GLOBAL opcodes; default protocol: framed)."""
    payload = {"evil": _Payload(marker), "format": "hybrid-cola-policy-v1", "state_dict": {"w": torch.zeros(1)}}
    path.parent.mkdir(parents=True, exist_ok=True)
    if how == "torch.save":
        torch.save(payload, path)
    else:
        with open(path, "wb") as f:
            pickle.dump(payload, f, protocol=2 if how == "pickle-2" else pickle.DEFAULT_PROTOCOL)
    return path


@pytest.fixture(params=["torch.save", "pickle-2", "pickle"])
def malicious(request, tmp_path):
    """(malicious file, the marker it would write); the payload is checked live with a plain unpickling."""
    probe_marker = tmp_path / "probe_marker"
    pickle.loads(pickle.dumps(_Payload(probe_marker)))  # what an unrestricted load of the file would do
    assert probe_marker.read_text() == "code ran"  # the payload is live
    marker = tmp_path / "MARKER"
    return _write_malicious(tmp_path / "in" / "evil.pt", marker, request.param), marker


@pytest.fixture(autouse=True)
def _nothing_runs(monkeypatch):
    """No episode, suite, ONNX export or training env may start: the files are checked before."""
    def refuse(*args, **kwargs):
        raise AssertionError("ran past the file check")

    from hybrid_cola.bench import runner
    from hybrid_cola.learning import policy, vec_env
    from hybrid_cola.sim import episode

    monkeypatch.setattr(episode, "run_episode", refuse)
    monkeypatch.setattr(runner, "run_suite", refuse)
    monkeypatch.setattr(vec_env, "CollabVecEnv", refuse)
    monkeypatch.setattr(torch.onnx, "export", refuse)
    assert policy  # imported so that export-onnx's module is loaded with the fake in place


def _argv(path: str, file: Path, tmp_path: Path) -> list[str]:
    out = tmp_path / "out"
    if path == "run":
        return ["run", "--controller", "student", "--policy", str(file), "--duration", "1"]
    if path == "bench":
        return ["bench", "--suite", "carry", "--controllers", "student", "--policy", f"student={file}",
                "--out", str(out), "--no-progress"]
    if path == "export-onnx":
        return ["export-onnx", "--checkpoint", str(file), "--out", str(out / "student.onnx")]
    if path == "train-teacher-file":
        return ["train", "student", "--teacher", str(file), "--run-dir", str(out), "--no-progress"]
    if path == "init-from":
        return ["train", "teacher", "--init-from", str(file), "--bc-iterations", "0", "--run-dir", str(out),
                "--no-progress"]
    assert path == "resume"
    return ["train", "teacher", "--resume", "--run-dir", str(file.parent.parent), "--no-progress"]


@pytest.mark.parametrize("path", ["run", "bench", "export-onnx", "train-teacher-file", "init-from", "resume"])
def test_a_malicious_file_is_refused_on_every_loading_path(path, malicious, tmp_path, capsys):
    file, marker = malicious
    if path == "resume":  # the newest (and only) checkpoint of a run folder
        run_dir = tmp_path / "run"
        (run_dir / "checkpoints").mkdir(parents=True)
        file = file.rename(run_dir / "checkpoints" / "model_000010.pt")
    rc = cli.main(_argv(path, file, tmp_path))
    err = capsys.readouterr().err
    assert not marker.exists(), "the file's code ran"
    assert rc == cli.EXIT_USAGE, err
    assert err.count("\n") == 1 and err.startswith("hybrid-cola: error: ") and str(file) in err, err
    assert "Traceback" not in err and len(err) < 600, err
    assert not (tmp_path / "out" / "student.onnx").exists()


def test_a_refused_file_says_why_and_the_shipped_policies_still_load(tmp_path):
    from hybrid_cola.learning import checkpoints as tr
    from hybrid_cola.learning import policy as policy_mod

    file = _write_malicious(tmp_path / "evil.pt", tmp_path / "MARKER", "torch.save")
    with pytest.raises(policy_mod.UnsafeCheckpointError, match=rf"checkpoint {file} refused: .*Python object exec"):
        policy_mod.load_policy_file(file)
    with pytest.raises(policy_mod.UnsafeCheckpointError, match=rf"training checkpoint {file} refused"):
        tr.load_training_checkpoint(file)
    # a tampered newest checkpoint is an error even when an older one would load: no silent fallback
    ckpts = tmp_path / "run" / "checkpoints"
    ckpts.mkdir(parents=True)
    file.rename(ckpts / "model_000020.pt")
    (ckpts / "model_000010.pt").write_bytes(b"")
    with pytest.raises(policy_mod.UnsafeCheckpointError, match="model_000020.pt refused"):
        tr.resume_checkpoint(tmp_path / "run")
    assert not (tmp_path / "MARKER").exists()
    # a checkpoint holding numpy arrays (format v1) is refused too, with what it is
    import numpy as np

    torch.save({"format": "hybrid-cola-train-v1", "rng": {"numpy": np.random.get_state()}}, tmp_path / "v1.pt")
    with pytest.raises(policy_mod.UnsafeCheckpointError, match="numpy.*format 'hybrid-cola-train-v1' hold numpy arrays"):
        tr.load_training_checkpoint(tmp_path / "v1.pt")
    shipped = [policy_mod.CHECKPOINT_DIR / name for name in policy_mod.SHIPPED.values()]
    assert sum(path.is_file() for path in shipped) >= 4  # teacher, student and their leaders
    for path in shipped:  # plain-data policy files
        if path.is_file():
            assert policy_mod.load_policy_file(path).meta.action_dim == 33


@pytest.mark.parametrize("field, value, message", [
    ("obs_dim", -1, r"header field obs_dim must be an integer in \[1, "),
    ("obs_dim", 10**12, r"header field obs_dim must be an integer in \[1, "),
    ("obs_dim", "abc", "header field obs_dim must be an integer"),
    ("obs_dim", 2568, "header fields obs_dim 2568 and history 25 disagree: 25 student frames of 107 give 2675"),
    ("hidden_dims", [-5], "header field hidden_dims must be an integer"),
    ("hidden_dims", [], "header field hidden_dims must be a non-empty list"),
    ("hidden_dims", [256, 128, 32], r"hidden_dims \[256, 128, 32\] does not match the layer weights"),
    ("history", -1, "header field history must be an integer"),
    ("history", 10**9, "header field history must be an integer"),
    ("policy_dt_s", float("nan"), "header field policy_dt_s must be a number in"),
    ("policy_dt_s", -1.0, "header field policy_dt_s must be a number in"),
    ("activation", "nope", "header field activation must be one of elu"),
])
@pytest.mark.parametrize("path", ["run", "export-onnx"])
def test_a_bad_policy_header_field_is_refused_naming_file_and_field(field, value, message, path, tmp_path, capsys):
    from hybrid_cola.learning import policy as policy_mod

    payload = legacy_student_payload()  # the format with a top-level hidden_dims
    payload[field] = value
    file = tmp_path / "bad_header.pt"
    torch.save(payload, file)
    with pytest.raises(policy_mod.CheckpointError, match=message) as info:
        policy_mod.load_policy_file(file)
    assert str(info.value).startswith(f"checkpoint {file}: ")
    rc = cli.main(_argv(path, file, tmp_path))  # run and export-onnx refuse the same files
    err = capsys.readouterr().err
    assert rc == cli.EXIT_USAGE, err
    assert err.count("\n") == 1 and str(file) in err and field in err, err


class _SystemPayload:
    """Unpickling this calls os.system (posix.system): torch names it "unsupported GLOBAL ... is blocked"."""

    def __init__(self, marker: Path):
        self.command = f"touch {marker}"

    def __reduce__(self):
        import os

        return (os.system, (self.command,))


def test_a_blocked_module_global_is_refused_not_corrupt_and_resume_stops(tmp_path):
    from hybrid_cola.learning import checkpoints as tr
    from hybrid_cola.learning import policy as policy_mod
    from hybrid_cola.learning.torch_files import UnsafeFileError, safe_torch_load

    marker = tmp_path / "MARKER"
    ckpts = tmp_path / "run" / "checkpoints"
    ckpts.mkdir(parents=True)
    file = ckpts / "model_000020.pt"
    torch.save({"format": "hybrid-cola-train-v2", "evil": _SystemPayload(marker)}, file)
    with pytest.raises(UnsafeFileError, match="refused: it asks to load the Python object posix.system"):
        safe_torch_load(file)
    torch.save({"format": "hybrid-cola-train-v2"}, ckpts / "model_000010.pt")  # an older loadable file
    with pytest.raises(policy_mod.UnsafeCheckpointError, match=r"model_000020.pt refused: .*posix.system"):
        tr.resume_checkpoint(tmp_path / "run")  # no fallback to model_000010.pt
    assert not marker.exists()
