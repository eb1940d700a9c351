"""The PPO policy gradient's noise scale at a teacher checkpoint: is one rollout's gradient signal or noise?

From a training checkpoint (a teacher run after its critic warm-up, e.g. `--critic-warmup-iterations
N --iterations N`), the policy is held fixed and K rollouts of num_envs x steps_per_env samples are
collected as in training (the actor's noisy actions, GAE with the run's critic, advantages
normalised per rollout). For each rollout the gradient of PPO's surrogate at ratio 1,
g_k = -grad mean(A log pi(a|s)) over the actor's parameters, is computed. With N samples per
rollout, mean g, S = sum_k |g_k - mean g|^2 / (K - 1) (the trace of one rollout gradient's
covariance) and |G|^2 = |mean g|^2 - S / K (an unbiased estimate of the true gradient's squared norm),

    B_noise = N S / |G|^2      (McCandlish et al. 2018, "An empirical model of large-batch training")

is the batch size in samples at which a gradient step's noise equals its signal; a batch much
smaller than B_noise makes each update mostly noise. Also printed: the mean cosine between the
gradients of two different rollouts, the critic's explained variance of the returns and the falls.

    python scripts/ppo_gradient_noise.py --checkpoint RUN/checkpoints/model_000060.pt --rollouts 32 --json OUT.json
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from hybrid_cola.learning.gradient_noise import noise_scale
from hybrid_cola.learning.residual import ACTION_DIM
from hybrid_cola.learning.train import _Run
from hybrid_cola.learning.train_config import TeacherTrainConfig, config_from_dict
from hybrid_cola.learning.vec_env import CollabVecEnv
from hybrid_cola.robots.g1 import NUM_JOINTS


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True, help="a teacher training checkpoint (model_*.pt)")
    p.add_argument("--rollouts", type=int, default=32, help="K rollouts (default 32)")
    p.add_argument("--command-std", type=float, default=None, help="set the command dims' action std (default: the checkpoint's)")
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    args = p.parse_args(argv)
    ckpt = torch.load(args.checkpoint, weights_only=True)
    cfg = config_from_dict(TeacherTrainConfig, ckpt["config"])
    env = CollabVecEnv(cfg.env, cfg.num_envs)
    tmp = Path(tempfile.mkdtemp(prefix="gns_"))
    log_file = open(tmp / "log.txt", "w")
    try:
        run = _Run(cfg, tmp, env, log_file)
        start = run.restore(args.checkpoint, ckpt)
        obs = run.restart_envs(start)
        alg = run.alg
        if args.command_std is not None:
            with torch.no_grad():
                alg.actor.distribution.std_param[NUM_JOINTS:] = args.command_std
        alg.train_mode()
        params = [p for p in alg.actor.parameters() if p.requires_grad]
        std_param = alg.actor.distribution.std_param
        mean_params = [p for p in params if p is not std_param]
        grads_all, grads_mean_net, grads_std_cmd, grads_std_joint = [], [], [], []
        grads_part = {f"{part}{layers}": [] for part in ("joint", "command", "horizontal_command",
                                                           "horizontal_command_at_replans") for layers in ("", "_hidden")}
        replan_fraction = []
        falls = episodes = 0
        expl_var, returns_mean = [], []
        n = cfg.num_envs * cfg.num_steps_per_env
        for k in range(args.rollouts):
            replan_flags = []
            with torch.inference_mode():
                for _ in range(cfg.num_steps_per_env):
                    actions = alg.act(obs)
                    obs, rewards, dones, extras = env.step(actions)
                    replan_flags.append(extras["command_replanned"].float())
                    fell = extras["log"].get("/episode/fell")
                    if fell is not None:
                        falls, episodes = falls + int((fell > 0.5).sum()), episodes + len(fell)
                    alg.process_env_step(obs, rewards, dones, extras)
                alg.compute_returns(obs)
            st = alg.storage
            ret, val = st.returns.flatten(), st.values.flatten()
            expl_var.append(float(1.0 - torch.var(ret - val) / torch.var(ret)))
            returns_mean.append(float(ret.mean()))
            batch_obs = st.observations.flatten(0, 1)
            acts = st.actions.flatten(0, 1).clone()
            adv = st.advantages.flatten().clone()
            alg.actor(batch_obs, stochastic_output=True)
            logp_dims = alg.actor.distribution._distribution.log_prob(acts)  # (N, ACTION_DIM)
            loss = -(adv * logp_dims.sum(dim=-1)).mean()
            loss_joint = -(adv * logp_dims[:, :NUM_JOINTS].sum(dim=-1)).mean()
            loss_cmd = -(adv * logp_dims[:, NUM_JOINTS:].sum(dim=-1)).mean()
            replan = torch.stack(replan_flags).flatten()  # (T * N,), the storage's order
            replan_fraction.append(float(replan.mean()))
            horizontal = logp_dims[:, NUM_JOINTS:NUM_JOINTS + 3].sum(dim=-1)  # vx, vy, wz corrections
            loss_h_all = -(adv * horizontal).mean()
            loss_h_replans = -(adv * replan * horizontal).mean()
            g_mean = torch.autograd.grad(loss, mean_params, retain_graph=True)
            for part, part_loss in (("joint", loss_joint), ("command", loss_cmd), ("horizontal_command", loss_h_all),
                                    ("horizontal_command_at_replans", loss_h_replans)):
                g_part = torch.autograd.grad(part_loss, mean_params, retain_graph=True)
                grads_part[part].append(torch.cat([g.flatten() for g in g_part]).numpy().astype(np.float64))
                grads_part[part + "_hidden"].append(
                    torch.cat([g.flatten() for g in g_part[:-2]]).numpy().astype(np.float64))
            g_std = torch.autograd.grad(loss, [std_param])[0]
            vec = torch.cat([g.flatten() for g in g_mean]).numpy().astype(np.float64)
            grads_mean_net.append(vec)
            grads_std_joint.append(g_std[:NUM_JOINTS].numpy().astype(np.float64))
            grads_std_cmd.append(g_std[NUM_JOINTS:ACTION_DIM].numpy().astype(np.float64))
            grads_all.append(np.concatenate([vec, g_std.numpy().astype(np.float64)]))
            st.clear()
            print(f"rollout {k + 1}/{args.rollouts}: |g| {np.linalg.norm(grads_all[-1]):.4g}, "
                  f"explained variance {expl_var[-1]:.3f}", file=sys.stderr, flush=True)
        result = {"checkpoint": str(args.checkpoint), "iteration": start, "command_std": args.command_std,
                  "all_actor_parameters": asdict(noise_scale(np.array(grads_all), n)),
                  "mean_network": asdict(noise_scale(np.array(grads_mean_net), n)),
                  **{f"mean_network_{part}_log_prob": asdict(noise_scale(np.array(g), n)) for part, g in grads_part.items()},
                  "std_joint_dims": asdict(noise_scale(np.array(grads_std_joint), n)),
                  "std_command_dims": asdict(noise_scale(np.array(grads_std_cmd), n)),
                  "critic_explained_variance_mean": float(np.mean(expl_var)),
                  "replanned_step_fraction": float(np.mean(replan_fraction)),
                  "return_mean": float(np.mean(returns_mean)),
                  "episodes_ended": episodes, "episodes_fell": falls,
                  "action_std": alg.actor.distribution.std_param.detach().numpy().tolist()}
        print(json.dumps(result, indent=2))
        if args.json is not None:
            args.json.write_text(json.dumps(result, indent=2))
    finally:
        with contextlib.suppress(Exception):
            log_file.close()
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
