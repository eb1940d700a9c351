"""Instructions per policy step (or per simulated second) of one or more source trees, counted by
valgrind's callgrind: a measure that other load on a shared machine does not disturb.

    python scripts/instructions.py /work/wt_perfbase /work/main [--case env] [--steps 200] [--jobs 2]

Each tree runs `--case` in a child `python` under `valgrind --tool=callgrind` with PYTHONPATH=<tree>;
only the measured part is counted (`--collect-atstart=no --toggle-collect=ffi_call*`: the child runs
it inside a ctypes callback, so imports, the scene build and the first steps are left out). Cases:
"env": one `CollabEnv` (seed 0), `--steps` policy steps of small random actions after 3 warm-up
steps; "carry", "walk", "admittance": an episode as in scripts/perf_ratio.py, `--steps` physics
steps after 20 warm-up steps. Prints instructions per policy step (env) or per simulated second
and, per tree, the share of the instructions spent in each library (the "self" instructions of
callgrind grouped by ELF object: MuJoCo, PlaCo, Pinocchio, numpy, the Python interpreter, libc,
...), and the ratio of each tree's count to the first tree's. Deterministic: one run per tree.
Slow: valgrind runs the child ~50x slower (a few minutes per tree).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

CASES = ("env", "carry", "walk", "admittance")

CHILD = r"""
import ctypes, sys
import numpy as np
case, n = sys.argv[1], int(sys.argv[2])
if case == "env":
    from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig
    from hybrid_cola.learning.residual import ACTION_DIM
    env = CollabEnv(CollabEnvConfig(seed=0))
    env.reset(0)
    actions = 0.1 * np.random.default_rng(0).standard_normal((n + 3, ACTION_DIM))
    for a in actions[:3]:
        env.step(a)
    def run():
        for a in actions[3:]:
            env.step(a)
else:
    from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim
    controller = None
    if case == "walk":
        cfg = EpisodeConfig(scenario="walk", object=None, seed=0, duration_s=30.0, suite="walk")
    elif case == "carry":
        cfg = EpisodeConfig(scenario="straight", object="box", seed=0, duration_s=30.0, speed_mps=0.3)
    else:
        from hybrid_cola.registry import make_controller
        cfg = EpisodeConfig(controller="admittance", scenario="turn", object="box", seed=0, duration_s=30.0,
                            suite="collab", speed_mps=0.4, randomize=True)
        controller = make_controller("admittance")
    sim = EpisodeSim(cfg, controller)
    for _ in range(20):
        sim.physics_step()
    def run():
        for _ in range(n):
            sim.physics_step()
ctypes.CFUNCTYPE(None)(run)()
"""
# ELF object (a substring of its path) -> label
LIBRARIES = (("libmujoco", "MuJoCo"), ("placo", "PlaCo"), ("pinocchio", "Pinocchio"), ("eiquadprog", "PlaCo"),
             ("_multiarray_umath", "numpy"), ("_umath_linalg", "numpy"), ("openblas", "BLAS"),
             ("libpython", "Python interpreter"), ("bin/python", "Python interpreter"), ("libc.so", "libc (malloc, memset)"),
             ("libm.so", "libm"), ("boost_python", "Boost.Python / eigenpy"), ("eigenpy", "Boost.Python / eigenpy"),
             ("_mujoco", "MuJoCo Python bindings"), ("libstdc++", "libstdc++"))
_OBJECT = re.compile(r"\[([^\[\]]+)\]\s*$")
_COUNT = re.compile(r"^\s*([\d,]+)\s")


def count(tree: Path, case: str, steps: int, out: Path) -> int:
    """Run the case under callgrind; the collected instruction count (writes the callgrind file `out`)."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(["valgrind", "--tool=callgrind", "--collect-atstart=no", "--toggle-collect=ffi_call*",
                           f"--callgrind-out-file={out}", sys.executable, "-c", CHILD, case, str(steps)],
                          env=env, capture_output=True, text=True, cwd=str(tree))
    found = re.findall(r"Collected : (\d+)", proc.stderr)
    if proc.returncode != 0 or not found:
        raise SystemExit(f"{tree}: valgrind failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return int(found[-1])


def library_shares(out: Path) -> Counter:
    """Self instructions per library label (LIBRARIES; others by their file name) of a callgrind file."""
    text = subprocess.run(["callgrind_annotate", "--inclusive=no", "--threshold=100", str(out)],
                          capture_output=True, text=True, check=True).stdout
    shares: Counter = Counter()
    for line in text.splitlines():
        m, o = _COUNT.match(line), _OBJECT.search(line)
        if not m or not o or "PROGRAM TOTALS" in line:
            continue
        path = o.group(1)
        label = next((lab for key, lab in LIBRARIES if key in path), Path(path).name)
        shares[label] += int(m.group(1).replace(",", ""))
    return shares


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trees", nargs="+", type=Path)
    parser.add_argument("--case", default="env", choices=CASES)
    parser.add_argument("--steps", type=int, default=200, help="policy steps (env) or physics steps (episodes)")
    parser.add_argument("--jobs", type=int, default=2, help="valgrind runs at once")
    parser.add_argument("--keep", type=Path, default=None, help="folder to keep the callgrind files in")
    args = parser.parse_args(argv)
    per = "policy step" if args.case == "env" else "simulated s"
    scale = 1.0 / args.steps if args.case == "env" else 200.0 / args.steps  # 200 physics steps per simulated s
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        outs = [folder / f"callgrind.{args.case}.{i}.out" for i in range(len(args.trees))]
        with ThreadPoolExecutor(args.jobs) as pool:
            counts = list(pool.map(lambda t_o: count(t_o[0], args.case, args.steps, t_o[1]), zip(args.trees, outs)))
        shares = [library_shares(o) for o in outs]
    print(f"case {args.case}, {args.steps} {'policy' if args.case == 'env' else 'physics'} steps")
    for i, (tree, n, sh) in enumerate(zip(args.trees, counts, shares)):
        ratio = f", {n / counts[0]:.3f} x tree 1" if i else ""
        print(f"tree {i + 1} {tree}: {n * scale / 1e6:.2f} M instructions per {per}{ratio}")
        total = sum(sh.values())
        for label, k in sh.most_common(10):
            print(f"    {100 * k / total:5.1f} %  {label}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
