"""Network kinds of the policy files: MLP and history transformer forward shapes and sizes, the
transformer's attention against torch's, ONNX parity, legacy headers, the learned controllers' checks."""

from __future__ import annotations

import re

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from test_onnx import assert_onnx_reproduces

from hybrid_cola.learning import policy as policy_mod
from hybrid_cola.learning import train_config as tc
from hybrid_cola.learning.learned_controllers import LEARNED
from hybrid_cola.learning.networks import TRANSFORMER_CLASS, TransformerModel, TransformerSizes
from hybrid_cola.learning.observations import PROPRIO_FRAME_DIM
from hybrid_cola.learning.residual import ResidualActionConfig

from conftest import legacy_student_payload

F_DIM = PROPRIO_FRAME_DIM  # 107
SMALL = TransformerSizes(d_model=16, num_heads=4, num_layers=2, ff_dim=32, readout_ff_dim=48)


def _meta(history: int, transformer: TransformerSizes | None = None, role: str = "follower",
          hidden: tuple[int, ...] = (32, 16)) -> policy_mod.PolicyMeta:
    return policy_mod.PolicyMeta("student", history * F_DIM, 33, () if transformer else hidden, "elu", True, role,
                                 history, 0.02, ResidualActionConfig(), transformer)


def _net(meta: policy_mod.PolicyMeta, seed: int = 3) -> policy_mod.PolicyNetwork:
    """A network with random weights and a non-trivial observation normaliser."""
    torch.manual_seed(seed)
    net = policy_mod.PolicyNetwork(meta)
    norm = net.obs_normalizer
    norm._mean.copy_(torch.randn_like(norm._mean))
    norm._var.copy_(torch.rand_like(norm._var) + 0.5)
    norm._std.copy_(norm._var.sqrt())
    return net.eval()


def _save(path, meta, seed: int = 3):
    net = _net(meta, seed)
    state = {**net.state_dict(), "distribution.std_param": torch.full((33,), 0.05)}  # as an rsl_rl actor's
    return policy_mod.save_policy_file(path, meta, state), net


def _params(module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_forward_shapes_and_parameter_counts_of_each_kind():
    x = torch.randn(3, 4 * F_DIM)  # a hand-made batch: 3 histories of 4 frames
    for transformer in (None, SMALL):
        net = _net(_meta(4, transformer))
        assert net(x).shape == (3, 33) and net(x[:1]).shape == (1, 33)
        assert (net.encoder is None) == (transformer is None) and net.meta.kind == ("mlp" if transformer is None else "transformer")
    # the shipped student's MLP and the default transformer, both on 25 frames of 107
    mlp = policy_mod.PolicyNetwork(_meta(25, hidden=(256, 128, 64)))
    transformer = policy_mod.PolicyNetwork(_meta(25, TransformerSizes()))
    assert _params(mlp) == 2675 * 256 + 256 + 256 * 128 + 128 + 128 * 64 + 64 + 64 * 33 + 33 == 728_353
    def block(ff: int) -> int:  # 2 LNs, qkv, out, FF
        return 2 * 2 * 64 + (64 * 192 + 192) + (64 * 64 + 64) + (64 * ff + ff) + (ff * 64 + 64)
    assert _params(transformer) == (107 * 64 + 64) + 25 * 64 + block(256) + block(3840) + 2 * 64 + (64 * 33 + 33) == 573_089
    assert 0.5 < _params(transformer) / _params(mlp) < 2.0
    widths = [b.ff[0].out_features for b in transformer.encoder.blocks]
    assert widths == [256, 3840]  # the readout block (the last) holds the wide feed-forward layer
    one = policy_mod.PolicyNetwork(_meta(25, TransformerSizes(num_layers=1, readout_ff_dim=100)))
    assert [b.ff[0].out_features for b in one.encoder.blocks] == [100]  # one layer: the readout only


def test_the_rsl_rl_model_is_the_policy_network_and_reads_the_current_frame_last():
    cfg = tc.NetworkConfig(kind="transformer", transformer=SMALL, init_std=0.05)
    d = cfg.rsl_rl(stochastic=True, num_frames=4)
    assert d["class_name"] == TRANSFORMER_CLASS and d["num_frames"] == 4 and d["d_model"] == 16
    assert tc.NetworkConfig(hidden_dims=(8,)).rsl_rl(stochastic=False) == {
        "class_name": "MLPModel", "hidden_dims": [8], "activation": "elu", "obs_normalization": True}
    torch.manual_seed(0)
    obs = TensorDict({"student": torch.randn(5, 4 * F_DIM)}, batch_size=[5])
    model = TransformerModel(obs, {"student": ["student"]}, "student", 33,
                             **{k: v for k, v in d.items() if k != "class_name"})
    model.update_normalization(obs)
    assert model(obs).shape == model(obs, stochastic_output=True).shape == (5, 33)
    net = policy_mod.PolicyNetwork(_meta(4, SMALL)).eval()
    net.load_state_dict({k: v for k, v in model.state_dict().items() if not k.startswith("distribution.")}, strict=True)
    torch.testing.assert_close(net(obs["student"]), model(obs), rtol=0, atol=0)
    with pytest.raises(ValueError, match="one history group of 3 frames"):
        TransformerModel(obs, {"student": ["student"]}, "student", 33, num_frames=3)  # 428 numbers are not 3 frames
    with pytest.raises(ValueError, match="d_model 10 must be a multiple of num_heads 4"):
        TransformerSizes(d_model=10)
    with pytest.raises(ValueError, match="TeacherTrainConfig.actor.kind must be 'mlp'"):
        tc.TeacherTrainConfig(num_envs=2, actor=cfg)


def test_the_encoder_is_multi_head_attention_over_all_frames():
    """The encoder against torch's scaled_dot_product_attention on every token (the encoder's last
    block computes the current token only), and the oldest frame reaches the output."""
    net = _net(_meta(6, SMALL))
    enc = net.encoder
    x = net.obs_normalizer(torch.randn(4, 6 * F_DIM))
    with torch.no_grad():
        h = enc.embed(x.reshape(4, 6, F_DIM)) + enc.position
        for block in enc.blocks:
            q, k, v = block.qkv(block.norm_attn(h)).split(16, dim=-1)
            heads = [t.reshape(4, 6, 4, 4).transpose(1, 2) for t in (q, k, v)]
            h = h + block.attn_out(F.scaled_dot_product_attention(*heads).transpose(1, 2).reshape(4, 6, 16))
            h = h + block.ff(block.norm_ff(h))
        want = net.mlp(enc.norm(h[:, -1]))
        torch.testing.assert_close(net.mlp(enc(x)), want, rtol=0, atol=1e-6)
        older = x.clone()
        older[:, :F_DIM] += 1.0  # the oldest frame only
        assert float((net.mlp(enc(older)) - want).abs().max()) > 1e-4


@pytest.mark.slow  # the ONNX exporter: seconds
def test_onnx_runtime_reproduces_the_transformer(tmp_path, capsys):
    assert_onnx_reproduces(*_save(tmp_path / "student_transformer.pt", _meta(25, TransformerSizes())), tmp_path, capsys)


def test_a_file_without_network_is_an_mlp_with_the_same_actions(tmp_path):
    """A file of the older format (no "network" field, the shipped student's weights): its actions are
    the normaliser and MLP computed by hand from its state dict; saved again it gets the field and
    gives the same actions, bit for bit."""
    shipped = tmp_path / "legacy_student.pt"
    torch.save(legacy_student_payload(), shipped)
    payload = torch.load(shipped, weights_only=True)
    assert "network" not in payload and payload["hidden_dims"] == [256, 128, 64]
    net = policy_mod.load_policy_file(shipped)
    assert net.meta.kind == "mlp" and net.meta.transformer is None and net.meta.hidden_dims == (256, 128, 64)
    s = payload["state_dict"]
    x = torch.randn(8, 2675, generator=torch.Generator().manual_seed(1))
    h = (x - s["obs_normalizer._mean"]) / (s["obs_normalizer._std"] + 1e-2)
    for i in (0, 2, 4):
        h = F.elu(F.linear(h, s[f"mlp.{i}.weight"], s[f"mlp.{i}.bias"]))
    want = F.linear(h, s["mlp.6.weight"], s["mlp.6.bias"])
    with torch.no_grad():
        torch.testing.assert_close(net(x), want, rtol=1e-6, atol=1e-6)
        again = policy_mod.save_policy_file(tmp_path / "student.pt", net.meta, s)
        header = torch.load(again, weights_only=True)
        assert header["network"] == {"kind": "mlp", "hidden_dims": [256, 128, 64]} and "hidden_dims" not in header
        torch.testing.assert_close(policy_mod.load_policy_file(again)(x), net(x), rtol=0, atol=0)


@pytest.mark.parametrize("network, message", [
    ({"kind": "cnn"}, "header field network must be a dict whose kind is one of mlp, transformer"),
    ("mlp", "header field network must be a dict"),
    ({"kind": "transformer", "d_model": 64, "num_heads": 4, "num_layers": 2}, "header field network of kind transformer has the fields .*, got no ff_dim"),
    ({"kind": "transformer", "d_model": 64, "num_heads": 4, "num_layers": 2, "ff_dim": 8}, "header field network of kind transformer has the fields .*, got no readout_ff_dim"),
    ({"kind": "mlp", "hidden_dims": [8], "d_model": 4}, "header field network of kind mlp has the fields kind, hidden_dims, got unknown d_model"),
    ({"kind": "mlp", "hidden_dims": []}, "header field network.hidden_dims must be a non-empty list"),
    ({"kind": "transformer", "d_model": 10, "num_heads": 4, "num_layers": 2, "ff_dim": 8, "readout_ff_dim": 8}, "header field network: TransformerSizes.d_model 10 must be a multiple of num_heads 4"),
    ({"kind": "transformer", "d_model": -1, "num_heads": 4, "num_layers": 2, "ff_dim": 8, "readout_ff_dim": 8}, "header field network.d_model must be an integer"),
])
def test_a_bad_network_header_is_refused_naming_file_and_field(network, message, tmp_path):
    path, _ = _save(tmp_path / "p.pt", _meta(2, SMALL))
    payload = torch.load(path, weights_only=True)
    payload["network"] = network
    torch.save(payload, path)
    with pytest.raises(policy_mod.CheckpointError, match=f"checkpoint {path}: {message}"):
        policy_mod.load_policy_file(path)


def test_a_network_header_with_hidden_dims_or_wrong_weights_is_refused(tmp_path):
    path, _ = _save(tmp_path / "p.pt", _meta(2, SMALL))
    payload = torch.load(path, weights_only=True)
    torch.save({**payload, "hidden_dims": [8]}, path)
    with pytest.raises(policy_mod.CheckpointError, match="header fields network and hidden_dims"):
        policy_mod.load_policy_file(path)
    for field in ("ff_dim", "readout_ff_dim"):  # the weights are of 32 / 48
        torch.save({**payload, "network": {**payload["network"], field: 64}}, path)
        with pytest.raises(policy_mod.CheckpointError, match=f"checkpoint {path}: state dict does not match its network"):
            policy_mod.load_policy_file(path)


def test_a_learned_controller_refuses_a_file_of_another_kind_or_history(tmp_path):
    transformer, _ = _save(tmp_path / "t25.pt", _meta(25, SMALL))
    h10, _ = _save(tmp_path / "h10.pt", _meta(10))
    leader_h50, _ = _save(tmp_path / "lh50.pt", _meta(50, role="leader"))
    for name, path in (("student-transformer", transformer), ("student-h10", h10), ("student-leader-h50", leader_h50)):
        ctrl = policy_mod.make_policy_controller(name, path)
        assert (ctrl.name, ctrl.net.meta.history) == (name, LEARNED[name].history)
        assert ctrl.observer.dims["student"] == LEARNED[name].history * F_DIM
    for name, path, have, want in (
            ("student", transformer, "follower student (transformer, 25 frames)", "follower student (mlp, 25 frames)"),
            ("student-transformer", h10, "follower student (mlp, 10 frames)", "follower student (transformer, 25 frames)"),
            ("student-h50", h10, "follower student (mlp, 10 frames)", "follower student (mlp, 50 frames)"),
            ("student-h50", leader_h50, "leader student (mlp, 50 frames)", "follower student (mlp, 50 frames)")):
        message = f"checkpoint {path}: holds a {have}, {name!r} needs a {want}"
        with pytest.raises(policy_mod.CheckpointError, match=f"^{re.escape(message)}$"):
            policy_mod.make_policy_controller(name, path)
    # the ablations' shipped file names
    assert [LEARNED[n].file for n in ("student-transformer", "student-h10", "student-h50", "student-leader-h10",
                                      "student-leader-h50")] == ["student_transformer.pt", "student_h10.pt",
                                                                 "student_h50.pt", "student_leader_h10.pt",
                                                                 "student_leader_h50.pt"]


def test_the_suites_default_set_has_a_learned_controller_only_where_its_file_is(tmp_path, monkeypatch):
    from hybrid_cola import registry

    _save(tmp_path / "student_h10.pt", _meta(10))
    monkeypatch.setattr(policy_mod, "CHECKPOINT_DIR", tmp_path)
    assert registry.available_controllers() == ("wbc", "locomotion", "admittance", "admittance-ft", "admittance-leader",
                                                "student-h10")
