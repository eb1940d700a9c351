"""The WBC's envelope under constant commands: `wbc` walks a command held after the settling
second (the walk suite's episode, its schedule replaced by one constant command), no object,
estimated state unless --state true. One line per command and seed: fell (and why), the
gait-averaged and instantaneous linear-velocity errors (m/s), the instantaneous yaw-rate error
(rad/s) and the footsteps.

    python scripts/constant_command_walk.py --command 0.3,0,0 --command=-0.4,0,0 --seeds 0 1 --duration 7
    python scripts/constant_command_walk.py --command 0.8,0,0 --command 1.0,0,0 --gains '{"pelvis_yaw_weight": 0.0}'

--command vx,vy,wz (m/s, m/s, rad/s), repeatable (a negative first value needs the `=` form);
--max-vx sets `WBCConfig.max_vx_mps` (the forward command clamp, default 1.0 m/s); --gains: JSON `QPGains` overrides; --walk: JSON `WalkConfig` overrides (the gait).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

from hybrid_cola.controllers.wbc.config import QPGains, WalkConfig, WBCConfig
from hybrid_cola.sim.episode import EpisodeConfig, run_episode
from hybrid_cola.sim.scenarios import WalkCommandRanges


def parse_command(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(f"--command: {text!r} is not vx,vy,wz")
    return float(parts[0]), float(parts[1]), float(parts[2])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--command", action="append", default=None, help="vx,vy,wz (repeatable)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--root-height", type=float, default=0.72)
    ap.add_argument("--max-vx", type=float, default=None)
    ap.add_argument("--gains", default="{}")
    ap.add_argument("--walk", default="{}", help="JSON WalkConfig overrides (the gait)")
    ap.add_argument("--state", default="estimated", choices=("estimated", "true"))
    args = ap.parse_args()
    try:
        commands = [parse_command(c) for c in (args.command or ["0.3,0,0"])]
        gains = replace(QPGains(), **json.loads(args.gains))
        walk = replace(WalkConfig(), **json.loads(args.walk))
    except (ValueError, TypeError) as exc:
        print(f"constant_command_walk: error: {exc}", file=sys.stderr)
        return 2
    wbc = WBCConfig(gains=gains, walk=walk)
    if args.max_vx is not None:
        wbc = replace(wbc, max_vx_mps=args.max_vx)
    for vx, vy, wz in commands:
        held = WalkCommandRanges(vx_mps=(vx, vx), vy_mps=(vy, vy), wz_radps=(wz, wz),
                                 root_height_m=(args.root_height, args.root_height))
        for seed in args.seeds:
            r = run_episode(EpisodeConfig(controller="wbc", scenario="walk", object=None, seed=seed, duration_s=args.duration,
                                          suite="walk", wbc=wbc, state=args.state, walk_ranges=held))
            m = r.metrics
            print(f"vx {vx:+.2f} vy {vy:+.2f} wz {wz:+.2f} seed {seed}: fell {r.fell} "
                  f"lin {m['lin_vel_err_mps']:.3f} lin inst {m['lin_vel_err_inst_mps']:.3f} "
                  f"yaw inst {m['yaw_rate_err_inst_radps']:.3f} steps {m['steps']:.0f} {r.failure_reason or ''}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
