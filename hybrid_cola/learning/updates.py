"""The update rules of a training iteration besides rsl_rl's PPO / distillation updates: the
teacher's behaviour cloning of the expert (`BCConfig`), its critic warm-up, the student's DAgger
step and the PPO expert regularisation, all fitted on the aggregated dataset.

`UpdateRules` is mixed into the run (`learning.train._Run`), which holds `alg` (the rsl_rl
algorithm), `cfg` (the train config), `dataset` and `dataset_group`.
"""

from __future__ import annotations

import numpy as np

from hybrid_cola.learning.dataset import DatasetConfig


def scale_output_layer(model, scale: float) -> None:
    import torch

    last = [m for m in model.mlp.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.mul_(scale)
        last.bias.mul_(scale)


class UpdateRules:
    """BC, critic warm-up, DAgger and expert-regularisation steps of a training run."""

    @property
    def _regularised(self) -> bool:
        return self.kind == "teacher" and self.dataset is not None and self.cfg.bc.ppo_regularisation > 0

    def _fit_dataset(self, model, dataset_cfg: DatasetConfig, loss_fn=None, extra_loss=None, scale: float = 1.0) -> float:
        """`updates_per_iteration` Adam steps of scale x loss_fn(model(obs), label) (default MSE) on
        dataset mini-batches; the mean (unscaled) BC loss. extra_loss: a callable whose loss is added
        to each step (the teacher's value regression).
        """
        import torch
        from tensordict import TensorDict

        alg, total = self.alg, 0.0
        for _ in range(dataset_cfg.updates_per_iteration):
            obs_b, label_b = self.dataset.sample(dataset_cfg.batch_size)
            batch = TensorDict({self.dataset_group: obs_b}, batch_size=[obs_b.shape[0]])
            out = model(batch)
            bc_loss = loss_fn(out, label_b) if loss_fn is not None else torch.mean((out - label_b) ** 2)
            loss = scale * bc_loss + (extra_loss() if extra_loss is not None else 0.0)
            alg.optimizer.zero_grad()
            loss.backward()
            max_norm = getattr(alg, "max_grad_norm", None)
            if max_norm:
                torch.nn.utils.clip_grad_norm_([p for g in alg.optimizer.param_groups for p in g["params"]], max_norm)
            alg.optimizer.step()
            total += bc_loss.item()
        return total / dataset_cfg.updates_per_iteration

    def _bc_update(self) -> dict[str, float]:
        """The teacher's BC step (`BCConfig`): aggregate the rollout, fit; the critic regresses the rollout's returns."""
        import torch

        alg, bc = self.alg, self.cfg.bc
        st = alg.storage
        obs = st.observations.flatten(0, 1)
        returns = st.returns.flatten(0, 1)
        self.dataset.add(obs["teacher"], obs["expert"])
        values = []

        def value_loss():
            v = torch.mean((alg.critic(obs) - returns) ** 2)
            values.append(v.item())
            return bc.value_loss_coef * v

        bc_loss = self._fit_dataset(alg.actor, bc.dataset, extra_loss=value_loss)
        alg.actor.update_normalization(obs)
        alg.critic.update_normalization(obs)
        st.clear()
        return {"behaviour_cloning": bc_loss, "value": float(np.mean(values)), "dataset": float(len(self.dataset))}

    def _critic_update(self) -> dict[str, float]:
        """A critic warm-up step: PPO's epochs x mini-batches of value regression on the rollout's
        returns (the critic's observation normaliser updated first, as in PPO); the actor is untouched."""
        import torch

        alg, ppo = self.alg, self.cfg.ppo
        st = alg.storage
        obs = st.observations.flatten(0, 1)
        returns = st.returns.flatten(0, 1)
        alg.critic.update_normalization(obs)
        params = list(alg.critic.parameters())
        n, total, steps = returns.shape[0], 0.0, 0
        for _ in range(ppo.num_learning_epochs):
            for batch in torch.randperm(n).chunk(ppo.num_mini_batches):
                loss = torch.mean((alg.critic(obs[batch]) - returns[batch]) ** 2)
                alg.optimizer.zero_grad()
                (ppo.value_loss_coef * loss).backward()
                torch.nn.utils.clip_grad_norm_(params, ppo.max_grad_norm)
                alg.optimizer.step()
                total, steps = total + loss.item(), steps + 1
        st.clear()
        return {"value": total / steps}

    def _recompute_masked_log_probs(self) -> None:
        """Before a PPO update with `replan_masked_exploration`: the rollout's old log-probabilities
        from the stored flags (`replan_masked_actor`; at act time the actor saw the previous step's)."""
        import torch

        alg = self.alg
        st = alg.storage
        with torch.no_grad():
            log_prob = alg.actor.log_prob_of(st.observations.flatten(0, 1), st.actions.flatten(0, 1))
        st.actions_log_prob.copy_(log_prob.view_as(st.actions_log_prob))

    def _student_update(self) -> dict[str, float]:
        """The student's DAgger step: aggregate (student observation, teacher action) of the rollout, fit."""
        alg = self.alg
        st = alg.storage
        obs = st.observations.flatten(0, 1)
        self.dataset.add(obs["student"], st.privileged_actions.flatten(0, 1))
        loss = self._fit_dataset(alg.student, self.cfg.dataset, loss_fn=alg.loss_fn)
        alg.student.update_normalization(obs)
        st.clear()
        return {"behavior": loss, "dataset": float(len(self.dataset))}
