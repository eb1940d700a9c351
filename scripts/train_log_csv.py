"""A training run's `train_log.txt` (rsl_rl's per-iteration console log) as CSV: one row per
iteration, one column per logged statistic (sorted), the iteration first; durations in seconds
without their unit ("0.300s" -> "0.300"), "Time elapsed" as logged (h:mm:ss).

    python scripts/train_log_csv.py RUN_DIR/train_log.txt OUT.csv
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from pathlib import Path

ITERATION_RE = re.compile(r"Learning iteration (\d+)/\d+")
ROW_RE = re.compile(r"^\s*([^:]+?):\s+(\S+)\s*$")
ANSI_RE = re.compile(r"\x1b\[[0-9;]*m")
SECONDS_RE = re.compile(r"^([-+0-9.eE]+)s$")


def parse_train_log(text: str) -> list[dict[str, str]]:
    """[{"iteration": "0", statistic: value, ...}, ...] in the order of the log."""
    rows: list[dict[str, str]] = []
    for line in ANSI_RE.sub("", text).splitlines():
        match = ITERATION_RE.search(line)
        if match:
            rows.append({"iteration": match.group(1)})
            continue
        match = ROW_RE.match(line)
        if rows and match and not match.group(1).startswith("ETA"):
            rows[-1][match.group(1).strip()] = SECONDS_RE.sub(r"\1", match.group(2))
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("train_log", type=Path)
    parser.add_argument("out", type=Path)
    args = parser.parse_args()
    if not args.train_log.is_file():
        print(f"train_log_csv: error: {args.train_log}: no such file", file=sys.stderr)
        return 2
    rows = parse_train_log(args.train_log.read_text(errors="replace"))
    columns = ["iteration"] + sorted({k for row in rows for k in row} - {"iteration"})
    with args.out.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    print(f"{len(rows)} iterations -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
