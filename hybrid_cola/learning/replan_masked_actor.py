"""A Gaussian actor whose vx / vy / wz correction counts in PPO's likelihood only where it acts.

The walk reference plans the footsteps from the velocity command once per gait step, at the
replan right after lift-off (`controllers/wbc/walk_reference.py`; a residual controller's command
is planned as it is, without the preview's extrapolation). At the other ~20 policy steps of a gait
step the action's horizontal command correction changes nothing the robot does, yet its sampled
noise enters the score-function gradient of every step: measured at the shipped clone, PPO's
gradient of a 1024-sample update is then ~0.3 % signal (docs/learning.md, "Why PPO moves the
clone"). This actor drops those terms: its log-probability of an action is

    log pi(a | s) = sum_{d not horizontal} log N(a_d; mu_d, sigma_d)
                    + replanned(s) * sum_{d in vx, vy, wz} log N(a_d; mu_d, sigma_d)

with replanned(s) in {0, 1} read from the observation group `REPLAN_GROUP` (N, 1): 1 where the
walk reference planned footsteps during the step that the action was applied in. The rollout
stores that flag into the transition after the step (`train.py`) and recomputes the old
log-probabilities with it before the update, so that PPO's ratio and clipping see the masked
likelihood on both sides. The actor's parameters and its deterministic output are those of
rsl_rl's `MLPModel`: a policy file of this actor loads into the plain one. Measured at the clone,
the mask cuts the noise of the vx / vy / wz part of the gradient 19x (the replanned steps are
4.6 % of all) and leaves its expected value as it is.
"""

from __future__ import annotations

import torch
from rsl_rl.models import MLPModel
from torch.distributions import Normal

from hybrid_cola.robots.g1 import NUM_JOINTS

REPLAN_GROUP = "command_replanned"
# [vx, vy, wz] of the command correction [vx, vy, wz, root height] (`residual.py`); the root height
# acts at every tick and always counts
HORIZONTAL_COMMAND_DIMS = slice(NUM_JOINTS, NUM_JOINTS + 3)
CLASS_PATH = "hybrid_cola.learning.replan_masked_actor:ReplanMaskedMLPModel"


def masked_log_prob(log_prob_dims: torch.Tensor, replanned: torch.Tensor) -> torch.Tensor:
    """Sum over the action dims (N, D) -> (N,), the horizontal command dims weighted by `replanned` (N, 1) or (N,)."""
    weights = torch.ones_like(log_prob_dims)
    weights[:, HORIZONTAL_COMMAND_DIMS] = replanned.reshape(-1, 1).to(log_prob_dims.dtype)
    return (log_prob_dims * weights).sum(dim=-1)


class ReplanMaskedMLPModel(MLPModel):
    """rsl_rl `MLPModel` with `masked_log_prob` as its output log-probability (module docstring).

    The flag is taken from the observations of the last forward pass; without the group (or before
    any forward pass) every dim counts, as in `MLPModel`.
    """

    _replanned: torch.Tensor | None = None

    def forward(self, obs, masks=None, hidden_state=None, stochastic_output: bool = False) -> torch.Tensor:
        self._replanned = obs[REPLAN_GROUP] if REPLAN_GROUP in obs.keys() else None
        return super().forward(obs, masks=masks, hidden_state=hidden_state, stochastic_output=stochastic_output)

    def get_output_log_prob(self, outputs: torch.Tensor) -> torch.Tensor:
        if self._replanned is None:
            return super().get_output_log_prob(outputs)
        log_prob_dims = Normal(self.distribution.mean, self.distribution.std).log_prob(outputs)
        return masked_log_prob(log_prob_dims, self._replanned)

    def log_prob_of(self, obs, actions: torch.Tensor) -> torch.Tensor:
        """The masked log-probability (N,) of `actions` (N, D) at the observations `obs` (N rows, with
        `REPLAN_GROUP`), without sampling."""
        self.distribution.update(self.mlp(self.get_latent(obs)))
        self._replanned = obs[REPLAN_GROUP]
        return self.get_output_log_prob(actions)
