"""Where the time goes, from a py-spy raw (collapsed-stack) profile: inclusive share per call site.

    py-spy record -r 200 [--native] -f raw -o prof.txt -- python ...
    python scripts/pyspy_summary.py prof.txt --root "CollabEnv.step" [--top 40] [--depth 8]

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
    args = parser.parse_args(argv)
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
