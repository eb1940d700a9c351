"""Policy files (the shipped checkpoints), their loading, ONNX export, and the deployed policy controllers.

A policy file is a plain dict saved with `torch.save` (atomically, `torch_files.atomic_torch_save`) and
loaded with `torch.load(weights_only=True)` (`torch_files.safe_torch_load`: a file that asks for any
Python object other than tensors and plain data is refused, so that loading one runs no code):

    {"format": "hybrid-cola-policy-v1", "obs_group": "student" | "teacher", "obs_dim": int,
     "action_dim": 33, "network": {"kind": "mlp", "hidden_dims": [...]}
                                | {"kind": "transformer", "d_model", "num_heads", "num_layers", "ff_dim",
                                |  "readout_ff_dim"},
     "activation": "elu", "obs_normalization": bool,
     "role": "follower" | "leader", "history": frames of the observation history,
     "policy_dt_s": 0.02, "action_scale": {"joint_scale_rad", "cmd_scale", "clip"} (`ResidualActionConfig`),
     "state_dict": the rsl_rl actor's state dict (observation normaliser, network, action-noise std)}

A file without "network" holds an MLP of its header field "hidden_dims" (the shipped files).
`learning.checkpoints.export_policy_checkpoint` writes one from a training checkpoint. `PolicyNetwork` is the
deterministic actor (normaliser + MLP or history transformer, `networks`; no noise). `PolicyController`
runs it at the policy rate on top of the WBC (a `ResidualPolicyController`), building its
observation with the same `observations.PolicyObserver` as the training env. The registered learned
controllers (`LEARNED`: name -> shipped file in `hybrid_cola/checkpoints/`, and the observation
group, role, network kind and history its file must hold) load them.
"""

from __future__ import annotations

import contextlib
import io
import logging
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from rsl_rl.modules import MLP, EmpiricalNormalization

from hybrid_cola.atomic_io import write_bytes_atomic
from hybrid_cola.controllers.base import Action, Observation
from hybrid_cola.controllers.wbc.config import WBCConfig
from hybrid_cola.controllers.wbc.controller import QPFailure
from hybrid_cola.learning.learned_controllers import LEARNED, SHIPPED, LearnedController
from hybrid_cola.learning.networks import NETWORK_KINDS, HistoryEncoder, TransformerSizes, linear_head
from hybrid_cola.learning.observations import PolicyObserver, frame_dim
from hybrid_cola.learning.residual import (
    ACTION_DIM,
    TRAINING_ROLES,
    ResidualActionConfig,
    ResidualPolicyController,
    action_kind,
    policy_goal,
)
from hybrid_cola.learning.torch_files import UnreadableFileError, UnsafeFileError, atomic_torch_save, safe_torch_load
from hybrid_cola.robots.g1 import load_g1

POLICY_FORMAT = "hybrid-cola-policy-v1"
CHECKPOINT_DIR = Path(__file__).resolve().parent.parent / "checkpoints"
POLICY_GROUPS = ("student", "teacher")

__all__ = ["CheckpointError", "UnsafeCheckpointError", "PolicyMeta", "PolicyNetwork", "save_policy_file", "load_policy_file", "policy_network_from",
           "export_onnx", "PolicyController", "make_policy_controller", "CHECKPOINT_DIR", "LEARNED", "SHIPPED"]


class CheckpointError(ValueError):
    """A missing, corrupt or incompatible checkpoint; the message names the file."""


class UnsafeCheckpointError(CheckpointError):
    """A file that asks to rebuild a Python object (code) other than tensors and plain data: refused."""


def load_plain_file(path: Path, what: str):
    """`safe_torch_load(path)`; UnsafeCheckpointError (refused) / CheckpointError (unreadable) naming
    the file as `what` ("checkpoint", "training checkpoint")."""
    try:
        return safe_torch_load(path)
    except UnsafeFileError as exc:
        raise UnsafeCheckpointError(f"{what} {path} {exc}") from None
    except UnreadableFileError as exc:
        raise CheckpointError(f"{what} {path} is corrupt: {exc}") from None


@dataclass(frozen=True)
class PolicyMeta:
    """What a policy file says about its network (see the module docstring).

    hidden_dims: the MLP's hidden widths (() for a transformer). transformer: the history
    transformer's sizes (`networks`); None: an MLP.
    """

    obs_group: str
    obs_dim: int
    action_dim: int
    hidden_dims: tuple[int, ...]
    activation: str
    obs_normalization: bool
    role: str
    history: int
    policy_dt_s: float
    action: ResidualActionConfig
    transformer: TransformerSizes | None = None

    @property
    def kind(self) -> str:
        """The network kind, one of `networks.NETWORK_KINDS`."""
        return "mlp" if self.transformer is None else "transformer"

    def network(self) -> dict:
        """The header field "network": the kind and its sizes."""
        if self.transformer is None:
            return {"kind": "mlp", "hidden_dims": [int(h) for h in self.hidden_dims]}
        return {"kind": "transformer", **self.transformer.to_dict()}

    def to_dict(self) -> dict:
        """The file's header fields."""
        return {"obs_group": self.obs_group, "obs_dim": int(self.obs_dim), "action_dim": int(self.action_dim),
                "network": self.network(), "activation": self.activation,
                "obs_normalization": bool(self.obs_normalization), "role": self.role, "history": int(self.history),
                "policy_dt_s": float(self.policy_dt_s),
                "action_scale": {"joint_scale_rad": float(self.action.joint_scale_rad),
                                 "cmd_scale": [float(c) for c in self.action.cmd_scale], "clip": float(self.action.clip)}}


class PolicyNetwork(torch.nn.Module):
    """Deterministic actor: obs (B, obs_dim) float32 -> action (B, action_dim) = MLP(normalise(obs)), or
    for a transformer head(encoder(normalise(obs))) (`networks.HistoryEncoder`, obs_dim = history x frame)."""

    def __init__(self, meta: PolicyMeta):
        super().__init__()
        self.meta = meta
        self.obs_normalizer = EmpiricalNormalization(meta.obs_dim) if meta.obs_normalization else torch.nn.Identity()
        if meta.transformer is None:
            self.encoder = None
            self.mlp = MLP(meta.obs_dim, meta.action_dim, list(meta.hidden_dims), meta.activation)
        else:
            self.encoder = HistoryEncoder(meta.obs_dim // meta.history, meta.history, meta.transformer, meta.activation)
            self.mlp = linear_head(meta.transformer.d_model, meta.action_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.obs_normalizer(obs)
        return self.mlp(x if self.encoder is None else self.encoder(x))


def save_policy_file(path: str | Path, meta: PolicyMeta, actor_state_dict: dict) -> Path:
    """Write a policy file atomically and durably (`torch_files.atomic_torch_save`: tmp + fsync +
    os.replace); returns the path. An OSError with `filename` = the file if it cannot be written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": POLICY_FORMAT, **meta.to_dict(),
               "state_dict": {k: v.detach().cpu().clone() for k, v in actor_state_dict.items()}}
    return atomic_torch_save(payload, path)


MAX_LAYER_WIDTH = 1_000_000  # the largest obs_dim / hidden width a header may give (a sanity bound)
MAX_HISTORY = 10_000  # frames
MAX_POLICY_DT_S = 1.0
ACTIVATIONS = ("elu", "selu", "relu", "crelu", "lrelu", "tanh", "sigmoid", "softplus", "gelu", "swish", "mish",
               "identity")  # rsl_rl.utils.resolve_nn_activation's names


def _int_field(value, path: Path, field: str, lo: int, hi: int) -> int:
    """`value` as an int in [lo, hi]; CheckpointError naming the file and the field."""
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise CheckpointError(f"checkpoint {path}: header field {field} must be an integer in [{lo}, {hi}], "
                              f"got {value!r}")
    return int(value)


def _mlp_weight_shapes(state: dict) -> list[tuple[int, ...]]:
    """The shapes of the state dict's `mlp.<i>.weight` tensors, in layer order (i ascending)."""
    found = []
    for key, value in state.items():
        match = re.fullmatch(r"mlp\.(\d+)\.weight", key)
        if match:
            found.append((int(match.group(1)), tuple(value.shape)))
    return [shape for _, shape in sorted(found)]


def _hidden_dims(hidden, path: Path, field: str) -> tuple[int, ...]:
    if not isinstance(hidden, (list, tuple)) or not hidden:
        raise CheckpointError(f"checkpoint {path}: header field {field} must be a non-empty list of layer "
                              f"widths, got {hidden!r}")
    return tuple(_int_field(h, path, field, 1, MAX_LAYER_WIDTH) for h in hidden)


_NETWORK_FIELDS = {"mlp": ("kind", "hidden_dims"), "transformer": ("kind", "d_model", "num_heads", "num_layers", "ff_dim",
                                                                  "readout_ff_dim")}


def _network_from(payload: dict, path: Path) -> tuple[tuple[int, ...], TransformerSizes | None]:
    """(hidden_dims, transformer) of a header (`PolicyMeta`); no "network" field: an MLP of "hidden_dims"."""
    if "network" not in payload:
        if "hidden_dims" not in payload:
            raise CheckpointError(f"checkpoint {path}: missing header field network")
        return _hidden_dims(payload["hidden_dims"], path, "hidden_dims"), None
    if "hidden_dims" in payload:
        raise CheckpointError(f"checkpoint {path}: header fields network and hidden_dims: the sizes of the "
                              f"network belong in network")
    network = payload["network"]
    kind = network.get("kind") if isinstance(network, dict) else None
    if kind not in NETWORK_KINDS:
        raise CheckpointError(f"checkpoint {path}: header field network must be a dict whose kind is one of "
                              f"{', '.join(NETWORK_KINDS)}, got {network!r:.80}")
    extra = sorted(str(k) for k in network if k not in _NETWORK_FIELDS[kind])
    missing = [k for k in _NETWORK_FIELDS[kind] if k not in network]
    if extra or missing:
        raise CheckpointError(f"checkpoint {path}: header field network of kind {kind} has the fields "
                              f"{', '.join(_NETWORK_FIELDS[kind])}, got {'unknown ' + extra[0] if extra else 'no ' + missing[0]}")
    if kind == "mlp":
        return _hidden_dims(network["hidden_dims"], path, "network.hidden_dims"), None
    sizes = {k: _int_field(network[k], path, f"network.{k}", 1, MAX_LAYER_WIDTH) for k in _NETWORK_FIELDS[kind][1:]}
    try:
        return (), TransformerSizes(**sizes)
    except ValueError as exc:
        raise CheckpointError(f"checkpoint {path}: header field network: {exc}") from None


def _meta_from(payload: dict, path: Path) -> PolicyMeta:
    """The header of a policy file, each field checked (type, range) and, where `payload["state_dict"]`
    is a dict of tensors, against its layer shapes; CheckpointError naming the file and the field."""
    missing = [k for k in ("obs_group", "obs_dim", "action_dim", "activation", "obs_normalization",
                           "role", "history", "policy_dt_s", "action_scale") if k not in payload]
    if missing:
        raise CheckpointError(f"checkpoint {path}: missing header field {missing[0]}")
    obs_dim = _int_field(payload["obs_dim"], path, "obs_dim", 1, MAX_LAYER_WIDTH)
    action_dim = _int_field(payload["action_dim"], path, "action_dim", 1, MAX_LAYER_WIDTH)
    hidden_dims, transformer = _network_from(payload, path)
    history = _int_field(payload["history"], path, "history", 1, MAX_HISTORY)
    dt = payload["policy_dt_s"]
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not 0.0 < float(dt) <= MAX_POLICY_DT_S:
        raise CheckpointError(f"checkpoint {path}: header field policy_dt_s must be a number in "
                              f"(0, {MAX_POLICY_DT_S}] s, got {dt!r}")
    activation = payload["activation"]
    if activation not in ACTIVATIONS:
        raise CheckpointError(f"checkpoint {path}: header field activation must be one of {', '.join(ACTIVATIONS)}, "
                              f"got {activation!r}")
    if not isinstance(payload["obs_normalization"], bool):
        raise CheckpointError(f"checkpoint {path}: header field obs_normalization must be true or false, "
                              f"got {payload['obs_normalization']!r}")
    try:
        scale = payload["action_scale"]
        action = ResidualActionConfig(float(scale["joint_scale_rad"]), tuple(float(c) for c in scale["cmd_scale"]),
                                      float(scale["clip"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path}: missing or bad header field action_scale ({exc})") from None
    meta = PolicyMeta(obs_group=str(payload["obs_group"]), obs_dim=obs_dim, action_dim=action_dim,
                      hidden_dims=hidden_dims, activation=activation, obs_normalization=payload["obs_normalization"],
                      role=str(payload["role"]), history=history, policy_dt_s=float(dt), action=action,
                      transformer=transformer)
    if meta.obs_group not in POLICY_GROUPS or meta.role not in TRAINING_ROLES or meta.action_dim != ACTION_DIM:
        raise CheckpointError(f"checkpoint {path}: unsupported obs_group {meta.obs_group!r}, role {meta.role!r} "
                              f"or action_dim {meta.action_dim}")
    frame = frame_dim(meta.obs_group)
    if obs_dim != history * frame:
        raise CheckpointError(f"checkpoint {path}: header fields obs_dim {obs_dim} and history {history} disagree: "
                              f"{history} {meta.obs_group} frames of {frame} give {history * frame}")
    state = payload.get("state_dict")
    if transformer is None and isinstance(state, dict) and all(isinstance(v, torch.Tensor) for v in state.values()):
        shapes = _mlp_weight_shapes(state)
        dims = (obs_dim, *hidden_dims, action_dim)
        want = [(dims[i + 1], dims[i]) for i in range(len(dims) - 1)]
        if shapes and shapes[0] != want[0]:
            raise CheckpointError(f"checkpoint {path}: header field obs_dim {obs_dim} does not match the first "
                                  f"layer's weight {list(shapes[0])} (mlp.0.weight)")
        if shapes != want:
            raise CheckpointError(f"checkpoint {path}: header field hidden_dims {list(hidden_dims)} does not match "
                                  f"the layer weights {[list(s) for s in shapes]}")
    return meta


def load_policy_file(path: str | Path) -> PolicyNetwork:
    """Load a policy file (weights_only: tensors and plain data only, nothing of the file runs) into an
    eval-mode `PolicyNetwork`; CheckpointError naming the file (UnsafeCheckpointError if it asks for
    a Python object)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} not found (train one: see docs/learning.md)")
    return policy_network_from(load_plain_file(path, "checkpoint"), path)


def policy_network_from(payload, path: Path) -> PolicyNetwork:
    """The loaded contents `payload` of the policy file `path` as an eval-mode `PolicyNetwork`;
    CheckpointError naming the file if they are not a policy file that fits its header."""
    if not isinstance(payload, dict) or payload.get("format") != POLICY_FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"checkpoint {path}: expected format {POLICY_FORMAT!r}, got {found!r}")
    meta = _meta_from(payload, path)
    net = PolicyNetwork(meta)
    raw = payload.get("state_dict")
    if not isinstance(raw, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in raw.items()):
        raise CheckpointError(f"checkpoint {path}: state_dict is not a dict of tensors")
    state = {k: v for k, v in raw.items() if k.startswith(("obs_normalizer.", "encoder.", "mlp."))}
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint {path}: state dict does not match its network: {exc}") from None
    return net.eval()


def export_onnx(policy_path: str | Path, out_path: str | Path) -> Path:
    """Write the policy of a policy file (either network kind) as ONNX: input "obs" (batch, obs_dim),
    output "actions" (batch, 33).

    The file is written atomically and durably (`atomic_io.write_bytes_atomic`); an OSError with
    `filename` = the file if it cannot be written."""
    net = load_policy_file(policy_path)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    example = (torch.zeros(2, net.meta.obs_dim),)
    batch = torch.export.Dim("batch", min=1)
    onnx_logger = logging.getLogger("torch.onnx")
    level = onnx_logger.level
    onnx_logger.setLevel(logging.ERROR)  # "torchvision is not installed" notices
    try:
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():  # the exporter's progress lines
            warnings.simplefilter("ignore")
            program = torch.onnx.export(net, example, dynamic_shapes=({0: batch},), input_names=["obs"],
                                        output_names=["actions"], opset_version=18, dynamo=True, verbose=False)
    finally:
        onnx_logger.setLevel(level)
    return write_bytes_atomic(out_path, program.model_proto.SerializeToString())


class PolicyController(ResidualPolicyController):
    """A trained policy on top of the WBC: every `policy_every_ticks` WBC ticks (50 Hz) it observes,
    runs the network and holds the new action (`ResidualPolicyController` applies it every tick).

    The observation is the training env's (`PolicyObserver`, previous action, goal of the role); a
    teacher also reads `Observation.privileged` (zeros without an object).
    """

    def __init__(self, name: str, net: PolicyNetwork, control_dt_s: float | None = None, role: str = ""):
        meta = net.meta
        control_dt_s = WBCConfig().control_dt_s if control_dt_s is None else control_dt_s
        ticks = round(meta.policy_dt_s / control_dt_s)
        if ticks < 1 or abs(ticks * control_dt_s - meta.policy_dt_s) > 1e-9:
            raise ValueError(f"{name}: policy period {meta.policy_dt_s} s is not a multiple of the WBC's {control_dt_s} s")
        self.net = net
        self.policy_every_ticks = ticks
        group = meta.obs_group
        self.needs_privileged = group == "teacher"
        self.observer = PolicyObserver(load_g1().nominal_joint_pos_rad(), meta.history, meta.history, groups=(group,))
        if self.observer.dims[group] != meta.obs_dim:
            raise ValueError(f"{name}: the network expects {meta.obs_dim} observations, the {group} history of "
                             f"{meta.history} frames gives {self.observer.dims[group]}")
        super().__init__(role or meta.role, meta.action, name=name)

    def reset(self) -> None:
        super().reset()
        self.observer.reset()
        self._ticks = 0

    def policy_action(self, obs: Observation) -> np.ndarray:
        """Observe `obs` (one policy step) and return the network's raw action (33,) (not clipped)."""
        goal = policy_goal(self.role, obs.goal).as_array()
        try:
            x = self.observer.observe(obs.proprio, obs.privileged, self.action, goal,
                                      self.last_estimate_world)[self.net.meta.obs_group]
        except ValueError as exc:  # a diverged state: end the episode as a failure, as a failed QP does
            raise QPFailure(f"{self.name}: {exc}") from None
        with torch.inference_mode():
            return self.net(torch.from_numpy(x).unsqueeze(0))[0].double().numpy()

    def act(self, obs: Observation) -> Action:
        if self._ticks % self.policy_every_ticks == 0:
            self.set_action(self.policy_action(obs))
        self._ticks += 1
        return super().act(obs)


def make_policy_controller(name: str, path: str | Path | None = None) -> PolicyController:
    """The registered learned controller `name` (`LEARNED`) from its shipped checkpoint (or `path`);
    CheckpointError (a ValueError) naming the file if it is missing or bad, or if its observation
    group, role, network kind or history is not the one `LEARNED` gives for `name`."""
    if name not in LEARNED:
        raise ValueError(f"no shipped checkpoint for {name!r}; choose from {', '.join(LEARNED)}")
    want = LEARNED[name]
    path = Path(path) if path is not None else CHECKPOINT_DIR / want.file
    net = load_policy_file(path)
    meta = net.meta
    have = LearnedController(want.file, meta.obs_group, meta.role, meta.kind, meta.history,
                             action=action_kind(meta.action))
    if have.file_contents() != want.file_contents():
        raise CheckpointError(f"checkpoint {path}: holds a {have.describe()}, {name!r} needs a {want.describe()}")
    return PolicyController(name, net, role=want.controller_role)
