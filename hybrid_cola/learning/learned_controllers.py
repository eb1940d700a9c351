"""The registered learned controllers: name -> the shipped policy file and what it must hold.

`policy.make_policy_controller(name)` loads `CHECKPOINT_DIR / LEARNED[name].file` (or a given file)
and refuses a file whose observation group, role, network kind (`networks.NETWORK_KINDS`),
history (frames) or action kind (`types.ACTION_KINDS`) is not the entry's; `acts_as` is the role a
controller runs a unified file as. A name whose shipped file is absent is left out of the
suites' default controller set (`registry.available_controllers`).
"""

from __future__ import annotations

from dataclasses import dataclass

from hybrid_cola.learning.observations import STUDENT_HISTORY, TEACHER_HISTORY

__all__ = ["LearnedController", "LEARNED", "SHIPPED"]


@dataclass(frozen=True)
class LearnedController:
    """A registered learned controller: its shipped file (in CHECKPOINT_DIR) and what the file must hold."""

    file: str
    obs_group: str
    role: str
    kind: str = "mlp"
    history: int = STUDENT_HISTORY
    acts_as: str = ""  # a unified file's controller role ("follower" / "leader"); "" = the file's role
    action: str = "residual"  # `types.ACTION_KINDS`: "goal" = the WBC command alone (no joint channel)

    def file_contents(self) -> tuple[str, str, str, int, str]:
        """(observation group, role, network kind, history, action kind) the file must hold."""
        return self.obs_group, self.role, self.kind, self.history, self.action

    @property
    def controller_role(self) -> str:
        """The role the controller runs the policy as (`residual.ROLES`)."""
        return self.acts_as or self.role

    def describe(self) -> str:
        """E.g. "follower student (mlp, 25 frames)"; "..., goal action)" for the action kind "goal"."""
        action = ", goal action" if self.action == "goal" else ""
        return f"{self.role} {self.obs_group} ({self.kind}, {self.history} frames{action})"


LEARNED = {
    "teacher": LearnedController("teacher.pt", "teacher", "follower", history=TEACHER_HISTORY),
    "student": LearnedController("student.pt", "student", "follower"),
    "student-leader": LearnedController("student_leader.pt", "student", "leader"),
    "teacher-leader": LearnedController("teacher_leader.pt", "teacher", "leader", history=TEACHER_HISTORY),
    # the student ablations of the paper's Table III (`train student --network / --history`)
    "student-transformer": LearnedController("student_transformer.pt", "student", "follower", kind="transformer"),
    "student-h10": LearnedController("student_h10.pt", "student", "follower", history=10),
    "student-h50": LearnedController("student_h50.pt", "student", "follower", history=50),
    "student-leader-h10": LearnedController("student_leader_h10.pt", "student", "leader", history=10),
    "student-leader-h50": LearnedController("student_leader_h50.pt", "student", "leader", history=50),
    # one student for both roles (`train ... --role unified`), run as COLA-F (zero goal) or COLA-L (the goal)
    "cola": LearnedController("cola.pt", "student", "unified", acts_as="follower"),
    "cola-leader": LearnedController("cola.pt", "student", "unified", acts_as="leader"),
    # Explicit Goal Estimation: a teacher cloned from the oracle command alone (`train teacher --action goal`)
    # and its student, both giving the WBC command with no joint-target channel
    "goal-estimation": LearnedController("goal_estimation.pt", "student", "follower", action="goal"),
    # Vanilla MLP: a proprioceptive actor trained by PPO alone (`train teacher --actor-group student --bc-iterations 0`)
    "vanilla-mlp": LearnedController("vanilla_mlp.pt", "student", "follower"),
}
SHIPPED = {name: entry.file for name, entry in LEARNED.items()}
