"""The training env as a Gymnasium environment: `hybrid_cola/CollabCarry-v0`, one carry scene.

    import gymnasium as gym
    import hybrid_cola.learning.gym_env  # registers the id (or: gym.make("hybrid_cola.learning.gym_env:hybrid_cola/CollabCarry-v0"))
    env = gym.make("hybrid_cola/CollabCarry-v0", observation="teacher", scenario="turn", object="rod")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

`CollabCarryEnv` wraps one `learning.env.CollabEnv` (the env the rsl_rl trainer steps, which stays
the main contract) whose episodes all come from one scene: the partner scenario, the object and
the partner speed given here (`CollabEnvConfig` with random_fraction 0 and one-element draws);
each episode has its own seed, so domain randomisation (on by default) still varies friction,
object mass and partner gains. A step is one policy step (50 Hz, 4 physics steps) of the residual
action (33,) in [-1, 1] (`learning.residual`); the observation is the flat history of the student
(proprioception, 25 x 107 = 2675 numbers) or of the teacher (with the privileged object and partner
state, 10 x 129 = 1290), float32. `terminated`: a fall or a dropped object (the reward then holds
the termination penalty); `truncated`: the episode's `duration_s` ran out. `info["reward_terms"]`:
the weighted reward terms (`learning.env.REWARD_TERMS`); `info["command_replanned"]`: the walk
reference planned footsteps from the command during the step; at the end of an episode,
`info["episode"]`: its `EPISODE_METRICS`. The same seed gives the same episode.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

from hybrid_cola.learning.env import EPISODE_METRICS, REWARD_TERMS, CollabEnv, CollabEnvConfig
from hybrid_cola.learning.residual import ACTION_DIM
from hybrid_cola.sim.objects import OBJECTS
from hybrid_cola.sim.scenarios import SCENARIOS

ENV_ID = "hybrid_cola/CollabCarry-v0"
OBSERVATIONS = ("student", "teacher")

__all__ = ["ENV_ID", "OBSERVATIONS", "CollabCarryEnv", "register"]


class CollabCarryEnv(gym.Env):
    """One carry scene of the training env (see the module docstring).

    observation: "student" or "teacher". scenario: a carry scenario of `sim.scenarios.SCENARIOS`
    other than "random" ("stand", "straight", "turn", ...). object: one of `sim.objects.OBJECTS`.
    speed_mps: the partner's speed (m/s, 0-1). role: "follower" (zero goal command) or "leader".
    duration_s: episode length (s). randomize: domain randomisation per episode. config: a
    `CollabEnvConfig` for everything else (its seed, scene draws and role are replaced by the
    arguments here). Seeds: `reset(seed=s)` starts the episode sequence of seed s (episode k of
    it is a function of s and k); `reset()` without a seed goes on to the next episode.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, observation: str = "student", scenario: str = "straight", object: str = "box",
                 speed_mps: float = 0.3, role: str = "follower", duration_s: float = 20.0, randomize: bool = True,
                 config: CollabEnvConfig | None = None, render_mode: str | None = None):
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
        if scenario not in SCENARIOS or scenario == "random":
            carry = ", ".join(s for s in SCENARIOS if s != "random")
            raise ValueError(f"scenario must be one of {carry}, got {scenario!r}")
        if object not in OBJECTS:
            raise ValueError(f"object must be one of {', '.join(OBJECTS)}, got {object!r}")
        if render_mode is not None:
            raise ValueError(f"render_mode: this env renders nothing (use hybrid-cola run --view), got {render_mode!r}")
        base = config if config is not None else CollabEnvConfig()
        speed = float(speed_mps)
        self.config = dataclasses.replace(base, role=role, duration_s=float(duration_s), random_fraction=0.0,
                                          carry_scenarios=(scenario,), objects=(object,), speed_range_mps=(speed, speed),
                                          randomize=bool(randomize))
        self.observation_group = observation
        self.render_mode = None
        self.env = CollabEnv(self.config)
        dim = self.env.dims[observation]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)
        self._needs_reset = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode: with `seed`, episode 0 of that seed's sequence; else the next one."""
        super().reset(seed=seed)
        if seed is not None:
            self.env.cfg = dataclasses.replace(self.config, seed=int(seed))
            obs = self.env.reset(epoch=0)
        else:
            obs = self.env.reset()
        self._needs_reset = False
        return obs[self.observation_group], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One policy step of the residual action (33,); after terminated or truncated, call `reset`."""
        if self._needs_reset:
            raise RuntimeError("CollabCarryEnv.step: call reset() first (at the start and after an episode ends)")
        r = self.env.step(np.asarray(action, dtype=float), auto_reset=False)
        info: dict[str, Any] = {"reward_terms": dict(zip(REWARD_TERMS, r.terms.tolist())),
                                "command_replanned": bool(r.command_replanned)}
        if r.episode is not None:
            info["episode"] = dict(zip(EPISODE_METRICS, r.episode.tolist()))
            self._needs_reset = True
        return r.obs[self.observation_group], float(r.reward), bool(r.terminated), bool(r.time_out), info


def register() -> None:
    """Register `ENV_ID` with Gymnasium (once; importing this module does it)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="hybrid_cola.learning.gym_env:CollabCarryEnv")


register()
