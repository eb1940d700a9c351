"""Deterministic evaluation of a follower teacher on the TRAINING env's episode distribution.

40 held-out episodes (`env.episode_config(CollabEnvConfig(), env_index 0-7, epoch 9999, episode 0-4)`:
20 s, `random` with probability 0.5, domain randomisation), run as `teacher` from a policy file
through the bench runner on 2 workers. Usage (from the repository root):

    python docs/results/experiments/ppo_finetune/training_distribution/eval_train_dist.py POLICY.pt OUT_DIR
"""

import json
import sys
from dataclasses import replace

import numpy as np

from hybrid_cola.bench import runner
from hybrid_cola.learning.env import CollabEnvConfig, episode_config

if __name__ == "__main__":
    path, out = sys.argv[1], sys.argv[2]
    configs = [replace(episode_config(CollabEnvConfig(), i, 9999, k), controller="teacher", policy_file=path)
               for i in range(8) for k in range(5)]
    runner.run_suite(configs, out, 2, progress=False, write_report=False)
    rows = [json.loads(line) for line in open(f"{out}/episodes.jsonl")]
    force = [r["metrics"]["partner_force_N"] for r in rows if r["metrics"].get("partner_force_N") is not None]
    vel = [r["metrics"]["lin_vel_err_mps"] for r in rows if r["metrics"].get("lin_vel_err_mps") is not None]
    by_scenario: dict[str, list[int]] = {}
    for r in rows:
        n_fell = by_scenario.setdefault(r["config"]["scenario"], [0, 0])
        n_fell[0] += 1
        n_fell[1] += int(r["fell"])
    print(f"{path}: falls {sum(r['fell'] for r in rows)}/{len(rows)}, partner force {np.mean(force):.2f} N, "
          f"lin. vel. err. {np.mean(vel):.3f} m/s; (episodes, falls) by scenario {by_scenario}")
