"""Benchmark suites: which episodes a suite runs (names, cells, seeds, default sizes).

`SuiteSpec` expands a suite name into `EpisodeConfig`s (`SuiteSpec.episode_configs`, `make_suite`);
`bench.runner.run_suite` runs them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from hybrid_cola import registry
from hybrid_cola.sim.disturbance import ForceDisturbance
from hybrid_cola.sim.objects import OBJECTS
from hybrid_cola.sim.scenarios import COLLAB_SCENARIOS
from hybrid_cola.types import STATE_MODES, check_ablation
from hybrid_cola.validation import is_finite_positive, is_int

SUITES = ("walk", "walk-wide", "carry", "collab", "collab-test", "lead", "force-ramp", "vertical-force", "push",
          "heldout")
# The walk suite's scenario: no object, the seeded random goal-command schedule
# (`hybrid_cola.sim.scenarios.make_command_schedule`), accepted by EpisodeConfig besides SCENARIOS.
WALK_SCENARIO = "walk"
WALK_WIDE_SCENARIO = "walk-wide"  # the same with the paper's WBC command ranges (sim.scenarios.WALK_COMMAND_RANGES)
CARRY_OBJECTS = ("box", "rod")
CARRY_SCENARIOS = ("straight", "turn", "backward", "squat")
CARRY_SPEEDS_MPS = (0.2, 0.3, 0.4)  # partner speed of episode k of a cell: CARRY_SPEEDS_MPS[k % 3]
# Desk-holding drift check of the carry suite: one `stand` episode per controller.
DESK_OBJECT = "desk"
DESK_SCENARIO = "stand"
DESK_DURATION_S = 60.0
# collab: the partner leads, every controller must follow it (see docs/suites.md for the budget).
COLLAB_OBJECTS = tuple(OBJECTS)
COLLAB_SPEEDS_MPS = (0.3, 0.4, 0.5)  # partner speed of episode k of a cell: COLLAB_SPEEDS_MPS[k % 3]
# collab-test: the collab cells on seeds that nothing is tuned on (collab's own seeds and the tuning
# runs' stay far below this offset): the suite the final Table III is reported on.
COLLAB_TEST_SEED_OFFSET = 1_000_000
# lead: the collab cells with the roles swapped: the robot gets the scenario's motion as its goal and
# the partner follows where the object pulls it (`sim.follower_partner`, EpisodeConfig.partner_mode).
LEAD_CONTROLLERS = ("wbc", "admittance-leader", "student-leader", "student")
# heldout: episodes drawn exactly as the training env draws them (`learning.env.episode_config` of
# the default `CollabEnvConfig`: Table II `random` partner half the time, every object, domain
# randomisation, 20 s), at a reset epoch that training runs do not reach (their reset epochs are
# the checkpoint iterations), env index k // HELDOUT_EPISODES_PER_ENV, episode k % that.
HELDOUT_EPOCH = 9999
HELDOUT_EPISODES_PER_ENV = 5
# Disturbance suites: the robot stands alone (no partner, no object) and a force acts on it.
DISTURBANCE_SCENARIO = "stand"
DISTURBANCE_SETTLE_S = 2.0  # the force starts here: the start-up sway (~0.05 m/s) has died out by then
FORCE_RAMP_END_N = 40.0  # force-ramp (Fig. 5a): forward on the palms, 0 -> 40 N over 10 s
FORCE_RAMP_DURATION_S = 10.0
VERTICAL_FORCES_PER_PALM_N = (10.0, 20.0)  # vertical-force (Fig. 5b): downward on each palm
PUSH_FORCE_N = 20.0  # push (Fig. 6): forward, on the torso vs on the palms, ramped in 1 s, held 5 s
PUSH_TORSO_FORCES_N = (20.0, 40.0)  # push: torso forces, ramped in 1 s and held, in each PUSH_DIRECTIONS
PUSH_DIRECTIONS = ((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0))  # forward, backward, left
PUSH_IMPULSE_N, PUSH_IMPULSE_S = 100.0, 0.1  # push: a 100 N x 0.1 s step on the torso, each direction
STEP_RAMP_S = 1.0  # ramp of the vertical-force and push forces
CARRY_LIKE_SUITES = ("carry", "collab", "collab-test", "lead")  # object x scenario cells, narrowable
# Default (controllers, episodes per cell, episode length s) of each suite; None = every controller.
SUITE_DEFAULTS: dict[str, tuple[tuple[str, ...] | None, int, float]] = {
    "walk": (("wbc",), 1, 20.0),
    "walk-wide": (("wbc",), 40, 20.0),
    "carry": (("wbc",), 1, 20.0),
    "collab": (None, 5, 8.0),  # 480 episodes with 4 controllers: ~8-11 min on 2 cores (docs/suites.md)
    "collab-test": (None, 5, 8.0),
    "lead": (LEAD_CONTROLLERS, 5, 8.0),
    "force-ramp": (None, 5, DISTURBANCE_SETTLE_S + FORCE_RAMP_DURATION_S + 1.0),
    "vertical-force": (None, 5, DISTURBANCE_SETTLE_S + STEP_RAMP_S + 5.0),
    "push": (None, 5, DISTURBANCE_SETTLE_S + STEP_RAMP_S + 5.0),
    "heldout": (None, 40, 20.0),  # 40 episodes per controller: ~1 min per learned controller on 2 cores
}


def check_suite_name(name: str) -> None:
    """ValueError naming the choices unless `name` is one of SUITES."""
    if name not in SUITES:
        raise ValueError(f"unknown suite {name!r}; choose from {', '.join(SUITES)}")


@dataclass(frozen=True)
class Cell:
    """One (scenario, object, disturbance) cell of a suite; every controller runs every cell.

    speeds_mps: partner speed of the cell's episode k is speeds_mps[k % len] (None: EpisodeConfig's).
    randomize: EpisodeConfig.randomize (seeded domain randomisation).
    episodes: episodes of this cell (None: the suite's `episodes`).
    partner_mode: EpisodeConfig.partner_mode ("follower": the robot leads, the `lead` suite).
    """

    scenario: str
    object: str | None
    duration_s: float
    disturbance: ForceDisturbance | None = None
    speeds_mps: tuple[float, ...] | None = None
    randomize: bool = False
    episodes: int | None = None
    partner_mode: str = "scripted"


def disturbance_cells(name: str, duration_s: float) -> list[Cell]:
    """The cells of a disturbance suite (force-ramp, vertical-force, push): robot alone, standing."""
    forward, down = (1.0, 0.0, 0.0), (0.0, 0.0, -1.0)
    t0 = DISTURBANCE_SETTLE_S
    if name == "force-ramp":
        forces = [ForceDisturbance("hands", forward, 0.0, FORCE_RAMP_END_N, t0, FORCE_RAMP_DURATION_S)]
    elif name == "vertical-force":  # the disturbance is the TOTAL force: per palm x 2
        forces = [ForceDisturbance("hands", down, 0.0, 2.0 * f, t0, STEP_RAMP_S) for f in VERTICAL_FORCES_PER_PALM_N]
    elif name == "push":
        forces = [ForceDisturbance("torso", d, 0.0, f, t0, STEP_RAMP_S) for f in PUSH_TORSO_FORCES_N for d in PUSH_DIRECTIONS]
        forces += [ForceDisturbance("torso", d, 0.0, PUSH_IMPULSE_N, t0, 0.0, hold_s=PUSH_IMPULSE_S) for d in PUSH_DIRECTIONS]
        forces.append(ForceDisturbance("hands", forward, 0.0, PUSH_FORCE_N, t0, STEP_RAMP_S))
    else:
        raise ValueError(f"suite: {name!r} is not a disturbance suite")
    return [Cell(DISTURBANCE_SCENARIO, None, duration_s, disturbance=f, randomize=True) for f in forces]


@dataclass(frozen=True)
class SuiteSpec:
    """A benchmark suite: which episodes to run.

    name: one of SUITES:
        "walk" / "walk-wide": no object, the scenario of that name (random goal commands in the
            walk or the paper's wider ranges), seeds seed, seed + 1, ... per controller;
        "carry": objects `CARRY_OBJECTS` x scenarios `CARRY_SCENARIOS` (partner speed cycling
            `CARRY_SPEEDS_MPS`, randomised), plus one `DESK_SCENARIO` episode with the `DESK_OBJECT`
            of `desk_duration_s`;
        "collab": objects `COLLAB_OBJECTS` x scenarios `COLLAB_SCENARIOS`, the partner leads at
            `COLLAB_SPEEDS_MPS` (cycled over a cell's episodes), randomised;
        "collab-test": the collab cells on seeds shifted by `COLLAB_TEST_SEED_OFFSET` (reporting);
        "lead": the collab cells with a following partner: the scenario's motion is the robot's
            goal (default controllers `LEAD_CONTROLLERS`);
        "force-ramp" / "vertical-force" / "push": the robot stands alone and an external force
            acts on its palms or torso (`disturbance_cells`), randomised (friction);
        "heldout": held-out episodes of the learning env's training distribution
            (`heldout_episode_configs`): how a policy does on what it was trained for.
    controllers: controller names, each gets every episode (same seeds: paired comparison);
        None = the suite default (`SUITE_DEFAULTS`: wbc for walk / carry, `LEAD_CONTROLLERS` for
        lead, every registered controller that can be built here (`registry.available_controllers`:
        the learned ones need their checkpoint) for collab-test, the full Table III, and those of
        them in `registry.CORE_CONTROLLERS` for the others).
    episodes: episodes (seeds) per controller (walk, heldout) or per cell, >= 1; None = suite default.
    seed: first seed.
    duration_s: episode length (s), > 0; None = suite default. The disturbance suites keep their
        force schedule (force on at DISTURBANCE_SETTLE_S) and cut or extend the hold.
    desk_duration_s: length of the carry suite's desk-holding episode (s), > 0.
    scenarios, objects: narrow collab / carry to these (None = all of the suite's).
    policy_files: (controller, policy file) pairs: these learned controllers run the given file
        instead of their shipped checkpoint (EpisodeConfig.policy_file).
    state: what the controllers act on, EpisodeConfig.state ("estimated" or "true").
    ablate: EpisodeConfig.ablate of the learned controllers ("" none, or a RESIDUAL_ABLATIONS
        channel zeroed at test time); the other controllers run as they are.
    """

    name: str
    controllers: tuple[str, ...] | None = None
    episodes: int | None = None
    seed: int = 0
    duration_s: float | None = None
    desk_duration_s: float = DESK_DURATION_S
    scenarios: tuple[str, ...] | None = None
    objects: tuple[str | None, ...] | None = None
    policy_files: tuple[tuple[str, str], ...] = ()
    state: str = "estimated"
    ablate: str = ""

    def __post_init__(self) -> None:
        check_ablation(self.ablate, "ablate:")
        if self.state not in STATE_MODES:
            raise ValueError(f"state: must be one of {', '.join(STATE_MODES)}, got {self.state!r}")
        if self.name not in SUITES:
            raise ValueError(f"suite: unknown suite {self.name!r}; choose from {', '.join(SUITES)}")
        default_controllers, default_episodes, default_duration_s = SUITE_DEFAULTS[self.name]
        if self.controllers is None:
            if not default_controllers:
                buildable = registry.available_controllers()
                names = registry.CONTROLLERS if self.name == "collab-test" else registry.CORE_CONTROLLERS
                default_controllers = tuple(c for c in names if c in buildable)
            object.__setattr__(self, "controllers", tuple(default_controllers))
        if self.episodes is None:
            object.__setattr__(self, "episodes", default_episodes)
        if self.duration_s is None:
            object.__setattr__(self, "duration_s", default_duration_s)
        if isinstance(self.controllers, str) or not self.controllers:
            raise ValueError(f"controllers: need a non-empty tuple of names, got {self.controllers!r}")
        object.__setattr__(self, "controllers", tuple(self.controllers))
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"controllers: duplicate names in {self.controllers!r}")
        if not is_int(self.episodes) or self.episodes < 1:
            raise ValueError(f"episodes: must be an integer >= 1, got {self.episodes!r}")
        if not is_int(self.seed) or self.seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")
        for field in ("duration_s", "desk_duration_s"):
            value = getattr(self, field)
            if not is_finite_positive(value):
                raise ValueError(f"{field}: must be a finite number > 0 s, got {value!r}")
        for field in ("scenarios", "objects"):
            value = getattr(self, field)
            if value is None:
                continue
            if isinstance(value, str) or not value:
                raise ValueError(f"{field}: need a non-empty tuple of names, got {value!r}")
            if self.name not in CARRY_LIKE_SUITES:
                raise ValueError(f"{field}: only the {', '.join(CARRY_LIKE_SUITES)} suites can be narrowed, "
                                 f"not {self.name!r}")
            object.__setattr__(self, field, tuple(value))
        pairs = tuple((str(c), str(p)) for c, p in self.policy_files)
        for controller, _ in pairs:
            if controller not in self.controllers:
                raise ValueError(f"policy_files: {controller!r} is not among the controllers {', '.join(self.controllers)}")
        if len({c for c, _ in pairs}) != len(pairs):
            raise ValueError(f"policy_files: one file per controller, got {pairs!r}")
        object.__setattr__(self, "policy_files", pairs)

    def num_episodes(self) -> int:
        """The number of episode configs `episode_configs` builds, without building them."""
        if self.name == "heldout":
            return len(self.controllers) * self.episodes
        return len(self.controllers) * sum(cell.episodes or self.episodes for cell in self.episode_cells())

    def episode_cells(self) -> list[Cell]:
        """The suite's cells, in suite order (the same for every controller)."""
        if self.name in (WALK_SCENARIO, WALK_WIDE_SCENARIO):
            return [Cell(self.name, None, self.duration_s)]
        if self.name in CARRY_LIKE_SUITES:
            carry = self.name == "carry"
            objects = self.objects or (CARRY_OBJECTS if carry else COLLAB_OBJECTS)
            scenarios = self.scenarios or (CARRY_SCENARIOS if carry else COLLAB_SCENARIOS)
            speeds = CARRY_SPEEDS_MPS if carry else COLLAB_SPEEDS_MPS
            mode = "follower" if self.name == "lead" else "scripted"
            cells = [Cell(s, o, self.duration_s, speeds_mps=speeds, randomize=True, partner_mode=mode)
                     for o in objects for s in scenarios]
            if carry:
                cells.append(Cell(DESK_SCENARIO, DESK_OBJECT, self.desk_duration_s, episodes=1))
            return cells
        return disturbance_cells(self.name, self.duration_s)

    def episode_configs(self, config_cls: type | None = None) -> list[Any]:
        """All episode configs, controller by controller, cell by cell, seed by seed.

        Seeds: cell c (suite order), episode k -> seed + c * episodes + k (+ COLLAB_TEST_SEED_OFFSET
        for collab-test), so every cell has its own seeds and all controllers share them (the carry
        suite's single desk episode, last, gets the next unused seed). Cells with partner speeds cycle them over their episodes;
        disturbance cells pass their `ForceDisturbance` as EpisodeConfig.disturbance.
        """
        if config_cls is None:
            from hybrid_cola.sim.episode import EpisodeConfig as config_cls
        policy_files = dict(self.policy_files)
        for controller in self.controllers:  # the names, and a policy file only for a learned controller
            registry.check_controller(controller)
            if controller in policy_files and not registry.is_learned(controller):
                raise ValueError(f"policy_file is for a learned controller, not {controller!r}")
        # what a controller's episodes add: its policy file, and the ablation of a learned controller
        per_controller: dict[str, dict[str, Any]] = {c: {} for c in self.controllers}
        for controller, fields in per_controller.items():
            if controller in policy_files:
                fields["policy_file"] = policy_files[controller]
            if self.ablate and registry.is_learned(controller):
                fields["ablate"] = self.ablate
        configs = []
        if self.name == "heldout":
            draws = heldout_episode_configs(self.episodes, self.seed, self.duration_s)
            for controller in self.controllers:
                configs += [config_cls(**{**{f.name: getattr(c, f.name) for f in dataclasses.fields(c)},
                                          "controller": controller, "suite": self.name, "state": self.state,
                                          **per_controller[controller]}) for c in draws]
            return configs
        seed0 = self.seed + (COLLAB_TEST_SEED_OFFSET if self.name == "collab-test" else 0)
        for controller in self.controllers:
            for c, cell in enumerate(self.episode_cells()):
                for k in range(cell.episodes or self.episodes):
                    extra: dict[str, Any] = dict(per_controller[controller])
                    if cell.partner_mode != "scripted":
                        extra["partner_mode"] = cell.partner_mode
                    if cell.speeds_mps:
                        extra["speed_mps"] = cell.speeds_mps[k % len(cell.speeds_mps)]
                    if cell.randomize:
                        extra["randomize"] = True
                    if cell.disturbance is not None:
                        extra["disturbance"] = cell.disturbance
                    configs.append(config_cls(
                        controller=controller, scenario=cell.scenario, object=cell.object,
                        seed=seed0 + c * self.episodes + k, duration_s=cell.duration_s, suite=self.name,
                        state=self.state, **extra,
                    ))
        return configs


def heldout_episode_configs(episodes: int, seed: int = 0, duration_s: float = 20.0) -> list[Any]:
    """The `heldout` suite's episodes (controller placeholder "wbc"): episode k is the training env's
    draw `learning.env.episode_config(CollabEnvConfig(seed=seed, duration_s=duration_s), k //
    HELDOUT_EPISODES_PER_ENV, HELDOUT_EPOCH, k % HELDOUT_EPISODES_PER_ENV)`."""
    from hybrid_cola.learning.env import CollabEnvConfig, episode_config

    cfg = CollabEnvConfig(seed=seed, duration_s=duration_s)
    return [episode_config(cfg, k // HELDOUT_EPISODES_PER_ENV, HELDOUT_EPOCH, k % HELDOUT_EPISODES_PER_ENV)
            for k in range(episodes)]


def make_suite(name: str, controllers: Sequence[str] | None = None, episodes: int | None = None, seed: int = 0,
               duration_s: float | None = None, **narrow: Any) -> list[Any]:
    """The `EpisodeConfig`s of suite `name` (see `SuiteSpec`; None = the suite default).

    narrow: `scenarios=` / `objects=` of SuiteSpec. Raises ValueError on bad input.
    """
    controllers = None if controllers is None else tuple(controllers)
    return SuiteSpec(name, controllers, episodes, seed, duration_s, **narrow).episode_configs()
