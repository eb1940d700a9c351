"""Where the time goes, from a py-spy raw (collapsed-stack) profile: inclusive share per call site.

    py-spy record -r 200 [--native] -f raw -o prof.txt -- python ...
    python scripts/pyspy_summary.py prof.txt --root "CollabEnv.step" [--top 40] [--lines]
    python scripts/pyspy_summary.py prof.txt --root "CollabEnv.step" --components

Only the samples whose stack passes through a frame containing --root count (start-up and resets
outside it are left out). A call site is a Python frame "function (file:line)"; its share is the
fraction of those samples whose stack holds it (inclusive). Native frames (--native) are folded
into the nearest Python frame above them, except that --native-groups names libraries
(mujoco, placo, pinocchio, eigenpy/boost, numpy, libm) whose time is also reported apart.
"""

from __future__ import annotations

import argparse
import re
from collections import Counter
from pathlib import Path

# native library -> group label (first match wins)
NATIVE_GROUPS = (("libmujoco", "mujoco"), ("placo", "placo"), ("pinocchio", "pinocchio"), ("eiquadprog", "placo"),
                 ("boost_python", "boost.python/eigenpy"), ("eigenpy", "boost.python/eigenpy"),
                 ("_multiarray_umath", "numpy"), ("libopenblas", "blas"), ("libscipy_openblas", "blas"),
                 ("libm.so", "libm"), ("libpython", "python interpreter"), ("python3", "python interpreter"))
_PY_FRAME = re.compile(r"^(?P<func>.+) \((?P<file>[^()]+\.py):(?P<line>\d+)\)$")
# --components: the innermost package frame's (file, function) -> component of a policy step (first
# match wins; "" matches any function). Helpers (math, types, validation, robot model conversions)
# are skipped, so that their time goes to the component that called them.
HELPER_FILES = ("hybrid_cola/mathutil.py", "hybrid_cola/types.py", "hybrid_cola/validation.py",
                "hybrid_cola/robots/models.py", "hybrid_cola/robots/g1.py", "hybrid_cola/controllers/base.py")
COMPONENTS = (
    ("sim/termination.py", "CheckedStepper.step", "MuJoCo mj_step"),
    ("controllers/wbc/dynamics_qp.py", "DynamicsQP._qp_torques", "torque QP solve (PlaCo)"),
    ("controllers/wbc/dynamics_qp.py", "", "torque QP set-up (tasks, contacts, loads)"),
    ("controllers/wbc/walk_reference.py", "", "walk reference (PlaCo walk generator + kinematic IK)"),
    ("controllers/wbc/", "", "WBC tick glue (controller, disturbance observer)"),
    ("controllers/force_estimation.py", "MomentumObserver.update", "force estimate: momentum observer (Pinocchio)"),
    ("controllers/force_estimation.py", "", "force estimate: hand/torso least squares"),
    ("controllers/admittance.py", "", "force estimate: hand/torso least squares"),
    ("sim/termination.py", "", "fall check"),
    ("sim/partner.py", "", "partner and scenario"),
    ("sim/scenarios.py", "", "partner and scenario"),
    ("sim/scene_state.py", "partner", "partner and scenario"),
    ("sim/scene_state.py", "set_partner", "partner and scenario"),
    ("sim/scene_state.py", "", "object state"),
    ("sim/sensors.py", "", "sensors (proprioception, foot forces, F/T)"),
    ("sim/episode_log.py", "", "episode log"),
    ("sim/episode.py", "EpisodeSim.__init__", "episode start (scene build, WBC set-up)"),
    ("sim/scene.py", "", "episode start (scene build, WBC set-up)"),
    ("sim/episode.py", "", "episode loop glue (tick, torques, goal)"),
    ("learning/observations.py", "", "policy observation and expert label"),
    ("learning/expert.py", "", "policy observation and expert label"),
    ("learning/env.py", "CollabEnv._observe", "policy observation and expert label"),
    ("learning/rewards.py", "", "reward"),
    ("learning/env.py", "reward_inputs", "reward"),
    ("learning/env.py", "safe_total_reward", "reward"),
    ("learning/env.py", "CollabEnv.reset", "episode start (scene build, WBC set-up)"),
    ("learning/residual.py", "", "residual action"),
    ("learning/policy.py", "", "policy network"),
    ("learning/", "", "env step glue"),
)


def component_of(frames: list[str]) -> str:
    """The COMPONENTS label of a stack (root -> leaf): its innermost package frame, helpers skipped."""
    for f in reversed(frames):
        m = _PY_FRAME.match(f)
        if not m or "hybrid_cola/" not in m["file"] or any(m["file"].endswith(h) for h in HELPER_FILES):
            continue
        for file_part, func_part, label in COMPONENTS:
            if file_part in m["file"] and func_part in m["func"]:
                return label
        return f"other: {m['func']} ({m['file']})"
    return "outside the package (interpreter, libraries)"


def parse(path: Path) -> list[tuple[list[str], int]]:
    """(frames root -> leaf, samples) per line of a py-spy raw file."""
    stacks = []
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if stack:
            stacks.append((stack.split(";"), int(count)))
    return stacks


def native_group(frame: str) -> str | None:
    """The NATIVE_GROUPS label of a native frame (None for a Python frame or an unknown library)."""
    if _PY_FRAME.match(frame):
        return None
    for key, label in NATIVE_GROUPS:
        if key in frame:
            return label
    return None


def summarize(stacks: list[tuple[list[str], int]], root: str, strip_lines: bool) -> tuple[int, Counter, Counter, Counter]:
    """(samples under root, inclusive samples per Python site, self samples per Python site, leaf native group)."""
    total, inclusive, self_time, leaf_group = 0, Counter(), Counter(), Counter()
    for frames, n in stacks:
        start = next((i for i, f in enumerate(frames) if root in f), None)
        if start is None:
            continue
        total += n
        py = []
        for f in frames[start:]:
            m = _PY_FRAME.match(f)
            if m:
                py.append(f"{m['func']} ({m['file']})" if strip_lines else f)
        for site in set(py):
            inclusive[site] += n
        if py:
            self_time[py[-1]] += n
        groups = [g for g in (native_group(f) for f in frames[start:]) if g is not None]
        leaf_group[groups[-1] if groups else "python (no native frame)"] += n
    return total, inclusive, self_time, leaf_group


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("profile", type=Path)
    parser.add_argument("--root", default="CollabEnv.step", help="count only samples under a frame containing this")
    parser.add_argument("--top", type=int, default=40)
    parser.add_argument("--lines", action="store_true", help="keep line numbers (a site per line, not per function)")
    parser.add_argument("--components", action="store_true",
                        help="the share of each component of a policy step (COMPONENTS) instead of call sites")
    args = parser.parse_args(argv)
    if args.components:
        counts, total = Counter(), 0
        for frames, n in parse(args.profile):
            start = next((i for i, f in enumerate(frames) if args.root in f), None)
            if start is not None:
                total += n
                counts[component_of(frames[start:])] += n
        if total == 0:
            raise SystemExit(f"no sample under {args.root!r} in {args.profile}")
        print(f"{total} samples under {args.root!r}")
        for label, n in counts.most_common():
            print(f"{100 * n / total:6.1f} %  {label}")
        return 0
    total, inclusive, self_time, leaf_group = summarize(parse(args.profile), args.root, not args.lines)
    if total == 0:
        raise SystemExit(f"no sample under {args.root!r} in {args.profile}")
    print(f"{total} samples under {args.root!r}")
    print(f"{'incl %':>7} {'self %':>7}  call site")
    for site, n in inclusive.most_common(args.top):
        print(f"{100 * n / total:7.1f} {100 * self_time[site] / total:7.1f}  {site}")
    if len(leaf_group) > 1 or "python (no native frame)" not in leaf_group:
        print("\ninnermost library of each sample (--native profiles):")
        for g, n in leaf_group.most_common():
            print(f"{100 * n / total:7.1f}  {g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
