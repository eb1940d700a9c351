"""Policy files: round trip, role checks of the registered controllers, and ONNX export parity."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybrid_cola import cli
from hybrid_cola.learning import policy as policy_mod
from hybrid_cola.learning.residual import ResidualActionConfig

pytestmark = pytest.mark.slow  # tens of seconds (CI runs it; `-m "not slow"` leaves it out)


def _student_file(path, role="follower"):
    """A tiny student policy file with random weights and a non-trivial observation normaliser."""
    torch.manual_seed(3)
    meta = policy_mod.PolicyMeta("student", 2675, 33, (32, 16), "elu", True, role, 25, 0.02,
                                 ResidualActionConfig(joint_scale_rad=0.04))
    net = policy_mod.PolicyNetwork(meta)
    norm = net.obs_normalizer
    norm._mean.copy_(torch.randn_like(norm._mean))
    norm._var.copy_(torch.rand_like(norm._var) + 0.5)
    norm._std.copy_(norm._var.sqrt())
    state = {**net.state_dict(), "distribution.std_param": torch.full((33,), 0.3)}  # as an rsl_rl actor's
    return policy_mod.save_policy_file(path, meta, state), net.eval()


@pytest.fixture(scope="module")
def student(tmp_path_factory):
    return _student_file(tmp_path_factory.mktemp("policy") / "student.pt")


def test_policy_file_round_trip_and_registered_role_checks(student, tmp_path):
    path, net = student
    loaded = policy_mod.load_policy_file(path)
    assert loaded.meta == net.meta and not loaded.training
    x = torch.randn(4, 2675)
    torch.testing.assert_close(loaded(x), net(x), rtol=0, atol=0)
    ctrl = policy_mod.make_policy_controller("student", path)
    assert ctrl.role == "follower" and not ctrl.needs_privileged and ctrl.policy_every_ticks == 2  # 50 Hz policy on the 100 Hz WBC
    assert ctrl.cfg.joint_scale_rad == 0.04  # the action scales travel with the file
    with pytest.raises(policy_mod.CheckpointError, match="needs a leader student"):
        policy_mod.make_policy_controller("student-leader", path)
    from hybrid_cola.controllers.base import Observation, Proprioception
    from hybrid_cola.controllers.wbc.controller import QPFailure
    from hybrid_cola.types import RobotCommand

    z = np.zeros(29)
    nan_state = Proprioception(0.0, np.full(29, np.nan), z, np.array([1.0, 0, 0, 0]), np.zeros(3),
                               np.array([0, 0, -1.0]), z, z, z, np.zeros(3), np.zeros(3))
    with pytest.raises(QPFailure, match="student: History: frame contains NaN"):  # ends the episode as a failure
        ctrl.policy_action(Observation(nan_state, RobotCommand()))
    wrong = tmp_path / "not_policy.pt"
    torch.save({"format": "something-else"}, wrong)
    with pytest.raises(policy_mod.CheckpointError, match=f"checkpoint {wrong}: expected format"):
        policy_mod.load_policy_file(wrong)


def assert_onnx_reproduces(path, net, tmp_path, capsys):
    """`export-onnx` of the policy file `path`: ONNX Runtime gives `net`'s actions within 1e-5 at batch
    1 and 64 (input `obs` (batch, 2675), output `actions` (batch, 33))."""
    import onnxruntime as ort

    out = tmp_path / "policy.onnx"
    assert cli.main(["export-onnx", "--checkpoint", str(path), "--out", str(out)]) == cli.EXIT_OK
    assert f"ONNX policy {out}" in capsys.readouterr().out
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["obs"] and [o.name for o in session.get_outputs()] == ["actions"]
    rng = np.random.default_rng(0)
    for batch in (1, 64):  # the batch dimension is dynamic
        x = rng.normal(0.0, 2.0, size=(batch, 2675)).astype(np.float32)
        got = session.run(None, {"obs": x})[0]
        with torch.no_grad():
            want = net(torch.from_numpy(x)).numpy()
        assert got.shape == (batch, 33)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
        assert np.abs(want).max() > 0.1  # a non-trivial output


def test_onnx_runtime_reproduces_the_torch_actions(student, tmp_path, capsys):
    assert_onnx_reproduces(*student, tmp_path, capsys)


def test_export_onnx_of_a_corrupt_file_is_a_usage_error(tmp_path, capsys):
    bad = tmp_path / "student.pt"
    bad.write_bytes(b"\x80\x04garbage")
    assert cli.main(["export-onnx", "--checkpoint", str(bad), "--out", str(tmp_path / "x.onnx")]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err and "corrupt" in err


def test_bench_and_run_take_a_policy_file_instead_of_the_shipped_one(student, tmp_path, capsys):
    from hybrid_cola import cli
    from hybrid_cola.bench.suites import SuiteSpec
    from hybrid_cola.registry import make_controller

    path, net = student
    spec = SuiteSpec("collab", ("student", "admittance"), 1, scenarios=("straight",), objects=("box",),
                     policy_files=(("student", str(path)),))
    assert [(c.controller, c.policy_file) for c in spec.episode_configs()] == [("student", str(path)), ("admittance", "")]
    ctrl = make_controller("student", str(path))
    x = torch.randn(2, 2675)
    torch.testing.assert_close(ctrl.net(x), net(x), rtol=0, atol=0)
    with pytest.raises(ValueError, match="policy_file is for a learned controller, not 'admittance'"):
        SuiteSpec("walk", ("admittance",), policy_files=(("admittance", str(path)),)).episode_configs()
    with pytest.raises(ValueError, match="runs no policy"):
        make_controller("wbc", str(path))
    with pytest.raises(ValueError, match="'teacher' is not among the controllers"):
        SuiteSpec("collab", ("student",), policy_files=(("teacher", str(path)),))
    out = tmp_path / "o"
    for policy, problem in ((f"student-leader={path}", "needs a leader student"),
                            (f"student={tmp_path / 'none.pt'}", "none.pt' not found"), ("student", "CONTROLLER=POLICY.pt")):
        argv = ["bench", "--suite", "collab", "--controllers", "student-leader,student", "--policy", policy, "--out", str(out)]
        assert cli.main(argv) == 2
        assert problem in capsys.readouterr().err
    assert not out.exists()  # nothing ran
