"""Paired comparison of bench result folders that ran the same episodes (same suite, seeds, count).

    python scripts/paired_episodes.py BASE_DIR [BASE_DIR2 ...] -- OTHER_DIR [OTHER_DIR2 ...] \
        [--metric partner_force_N] [--base-controller NAME] [--other-controller NAME]

The folders before `--` are one side, those after it the other (e.g. `--seed 1000` and `--seed
1020` of each); episodes are matched by (folder position, episode index) and must have the same
seeds. Prints each side's success count and metric mean +- 95 % CI (Student t, every episode, up
to its fall, as the bench table), and the paired difference other - base over the episodes that
neither side fell in, with its 95 % CI, and the discordant episodes (one side fell). A folder that
holds several controllers is read for the one named by --base-controller / --other-controller.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats


def load(folder: Path, controller: str | None) -> list[dict]:
    path = folder / "episodes.jsonl"
    if not path.is_file():
        sys.exit(f"paired_episodes: {path} not found")
    episodes = sorted((json.loads(line) for line in path.read_text().splitlines() if line.strip()), key=lambda e: e["index"])
    if controller is not None:
        episodes = [e for e in episodes if e["controller"] == controller]
    if len({e["controller"] for e in episodes}) > 1:
        sys.exit(f"paired_episodes: {folder} holds several controllers; name one (--base-controller / --other-controller)")
    return episodes


def mean_ci(x: np.ndarray) -> tuple[float, float]:
    if x.size < 2:
        return float(x.mean()) if x.size else float("nan"), float("nan")
    return float(x.mean()), float(stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))


def main() -> None:
    argv = sys.argv[1:]
    options = {"--metric": "partner_force_N", "--base-controller": None, "--other-controller": None}
    for flag in options:
        if flag in argv:
            i = argv.index(flag)
            if i + 1 >= len(argv):
                sys.exit(f"paired_episodes: {flag} needs a value")
            options[flag] = argv[i + 1]
            argv = argv[:i] + argv[i + 2:]
    metric = options["--metric"]
    if argv.count("--") != 1:
        sys.exit("paired_episodes: give BASE folders, then --, then OTHER folders")
    cut = argv.index("--")
    base_dirs, other_dirs = [Path(a) for a in argv[:cut]], [Path(a) for a in argv[cut + 1:]]
    if len(base_dirs) != len(other_dirs) or not base_dirs:
        sys.exit("paired_episodes: the two sides need the same number of folders (at least one)")
    base = [e for d in base_dirs for e in load(d, options["--base-controller"])]
    other = [e for d in other_dirs for e in load(d, options["--other-controller"])]
    if [e["seed"] for e in base] != [e["seed"] for e in other]:
        sys.exit("paired_episodes: the two sides did not run the same episodes (seeds differ)")
    for name, side in (("base", base), ("other", other)):
        x = np.array([e["metrics"][metric] for e in side])
        m, ci = mean_ci(x)
        print(f"{name}: {sum(not e['fell'] for e in side)}/{len(side)} without a fall, {metric} {m:.3f} +- {ci:.3f}")
    both = [(b["metrics"][metric], o["metrics"][metric]) for b, o in zip(base, other) if not b["fell"] and not o["fell"]]
    d = np.array([o - b for b, o in both])
    m, ci = mean_ci(d)
    base_mean = float(np.mean([b for b, _ in both])) if both else float("nan")
    print(f"paired other - base over the {d.size} episodes both finish: {m:+.3f} +- {ci:.3f} "
          f"({100 * m / base_mean:+.1f} % of base's {base_mean:.3f})")
    for b, o in zip(base, other):
        if b["fell"] != o["fell"]:
            print(f"  discordant: {b['scenario']} / {b['object']} seed {b['seed']}: base {'fell' if b['fell'] else 'ok'}, "
                  f"other {'fell' if o['fell'] else 'ok'}")


if __name__ == "__main__":
    main()
