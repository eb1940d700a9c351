"""The controller registry: every controller name and the factory that builds it.

Entries are "module:attr" strings, imported on first use, so that reading the names costs no
import of the controllers or of torch. The registry sits above `controllers` and `learning` (it
reaches both) and below `bench` and `cli`, which build controllers by name through it; `sim`
runs an episode with a controller it is given.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from hybrid_cola.types import check_ablation


@dataclass(frozen=True)
class ControllerEntry:
    """A registered controller.

    factory: "module:attr" of a callable that returns the controller. A learned entry's factory
        is called `factory(name, policy_file)` (policy_file None: the shipped checkpoint), the
        others' `factory()`.
    learned: the controller runs a policy file (teacher, student, ...).
    core: in the default controller set of the suites (`CORE_CONTROLLERS`); the Table III
        ablations and the leader baseline of the lead suite are run where asked for (and by collab-test).
    """

    factory: str
    learned: bool = False
    core: bool = True

    def load(self) -> Any:
        """The factory callable (imports its module)."""
        module, _, attr = self.factory.partition(":")
        return getattr(importlib.import_module(module), attr)


_POLICY = "hybrid_cola.learning.policy:make_policy_controller"
_ADMITTANCE = "hybrid_cola.controllers.admittance"
REGISTRY: dict[str, ControllerEntry] = {
    "wbc": ControllerEntry("hybrid_cola.controllers.base:GoalFollowingController"),
    "locomotion": ControllerEntry(f"{_ADMITTANCE}:make_locomotion"),
    "admittance": ControllerEntry(f"{_ADMITTANCE}:make_admittance"),
    "admittance-ft": ControllerEntry(f"{_ADMITTANCE}:make_admittance_ft"),
    "admittance-leader": ControllerEntry(f"{_ADMITTANCE}:make_admittance_leader", core=False),
    "teacher": ControllerEntry(_POLICY, learned=True),
    "student": ControllerEntry(_POLICY, learned=True),
    "student-leader": ControllerEntry(_POLICY, learned=True),
    "teacher-leader": ControllerEntry(_POLICY, learned=True),
    # the student ablations (network kind, history length); their files: `learning.learned_controllers.LEARNED`
    "student-transformer": ControllerEntry(_POLICY, learned=True, core=False),
    "student-h10": ControllerEntry(_POLICY, learned=True, core=False),
    "student-h50": ControllerEntry(_POLICY, learned=True, core=False),
    "student-leader-h10": ControllerEntry(_POLICY, learned=True, core=False),
    "student-leader-h50": ControllerEntry(_POLICY, learned=True, core=False),
    "cola": ControllerEntry(_POLICY, learned=True, core=False),
    "cola-leader": ControllerEntry(_POLICY, learned=True, core=False),
    "goal-estimation": ControllerEntry(_POLICY, learned=True, core=False),
    "vanilla-mlp": ControllerEntry(_POLICY, learned=True, core=False),
}
CONTROLLERS = tuple(REGISTRY)
CORE_CONTROLLERS = tuple(name for name, entry in REGISTRY.items() if entry.core)


def is_learned(name: str) -> bool:
    """True for the controllers that run a policy file (teacher, student, ...)."""
    entry = REGISTRY.get(name)
    return entry is not None and entry.learned


def check_controller(name: str, policy_file: str | None = None) -> None:
    """ValueError naming the choices for an unknown controller, or a policy file for one that runs none."""
    if name not in REGISTRY:
        raise ValueError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")
    if policy_file and not is_learned(name):
        learned = ", ".join(c for c in CONTROLLERS if is_learned(c))
        raise ValueError(f"controller {name!r} runs no policy: a policy file is for {learned}")


def make_controller(name: str, policy_file: str | None = None, ablate: str = "") -> Any:
    """Build a registered controller (a `controllers.base.Controller`); ValueError naming the choices otherwise.

    policy_file: for a learned controller (`is_learned`), its policy file instead of the shipped
    checkpoint; must be None (or "") for the others. A missing or corrupt checkpoint raises
    `learning.policy.CheckpointError` (a ValueError) naming the file.
    ablate: "" or a `types.RESIDUAL_ABLATIONS` channel that a learned controller zeroes at test time
    (`learning.residual.ResidualPolicyController.set_ablation`); the others run as they are.
    """
    check_controller(name, policy_file)
    check_ablation(ablate)
    entry = REGISTRY[name]
    factory = entry.load()
    if entry.learned:
        controller = factory(name, policy_file or None)
        controller.set_ablation(ablate)
        return controller
    return factory()


def available_controllers() -> tuple[str, ...]:
    """The registered controllers that can be built here (the learned ones need their shipped
    checkpoint file); the default controller set of the benchmark suites. A shipped file that is
    corrupt raises `CheckpointError` naming it rather than silently dropping the controller."""
    from hybrid_cola.learning.policy import CHECKPOINT_DIR, SHIPPED

    names = []
    for name in CONTROLLERS:
        if name in SHIPPED and not (CHECKPOINT_DIR / SHIPPED[name]).is_file():
            continue  # not shipped here: left out; a file that IS there but corrupt raises, naming it
        make_controller(name)
        names.append(name)
    return tuple(names)
