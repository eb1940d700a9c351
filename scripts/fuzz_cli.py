#!/usr/bin/env python3
"""Fuzz the `hybrid-cola` command line with bad inputs: the reliability / security target check.

Every case runs `.venv/bin/hybrid-cola ARGS` as a subprocess in its own folder of a temporary
root, with a timeout, and checks:

  exit_code          the exit code is the documented one (2: bad input; the few cases that must
                     succeed safely say so)
  no_traceback       no "Traceback" on stdout or stderr
  one_line_error     stderr is ONE line starting with `hybrid-cola: error:` (lines starting with
                     `hybrid-cola: warning:` are allowed before it)
  names_culprit      that line names the offending argument or file (one of the case's words)
  no_code_execution  no marker file was written (the malicious pickles write one when unpickled)
  no_exit_0          an error case does not exit 0
  no_tmp_files       no file or folder with ".tmp" in its name is left in the case's folders

The cases cover every subcommand (`run`, `bench`, `train teacher`, `train student`,
`export-onnx`, the top level): unknown names, bad numbers (nan, inf, -1, 1e300, 1e-9, huge
integers, empty strings, text), missing / empty / folder / unwritable / full output paths,
corrupt files (truncated, random bytes, JSON, empty, wrong format, bad header fields) and
malicious pickles (torch.save'd objects whose __reduce__ writes a marker file) given to every
loading path (`run --policy`, `bench --policy`, `export-onnx --checkpoint`, `train student
--teacher`, `train teacher --init-from`, `train --resume` with the file as
run_dir/checkpoints/model_000010.pt), robot descriptions with bad fields through
HYBRID_COLA_G1_URDF, a bench re-run into a folder with results, `--resume` with other arguments
and `train --resume --iterations` below the checkpoint's iteration (from tiny real runs made first).

Controls (must succeed, else the script fails): the malicious files do run their code when
unpickled without weights_only; a copy of the shipped URDF (same layout, meshes symlinked) runs;
the shipped student exports; the tiny teacher, student and bench runs finish.

A read-only folder and a full disk are read-only / 8 KiB tmpfs mounts when the script runs as
root (root writes through a chmod 555 folder); without mount rights those cases are skipped.

Usage: .venv/bin/python scripts/fuzz_cli.py [--out docs/results/fuzz] [--jobs 2] [--filter TEXT]
Writes OUT/fuzz_cli.json and OUT/fuzz_cli.md; exits 1 if any check or control fails.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import pickle
import random
import re
import resource
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "docs" / "results" / "fuzz"
DEFAULT_EXE = REPO / ".venv" / "bin" / "hybrid-cola"
SHIPPED_DIR = REPO / "hybrid_cola" / "checkpoints"
MARKER_ENV = "HYBRID_COLA_FUZZ_MARKER_DIR"
URDF_ENV = "HYBRID_COLA_G1_URDF"
ERROR_PREFIX = "hybrid-cola: error:"
WARNING_PREFIX = "hybrid-cola: warning:"
EXIT_USAGE = 2
CHECKS = ("exit_code", "no_traceback", "one_line_error", "names_culprit", "no_code_execution", "no_exit_0",
          "no_tmp_files")
CASE_MEMORY_LIMIT_BYTES = 8 * 2**30  # address space of a case: a runaway allocation fails instead of swapping
FULL_DISK_SIZE = "8k"
HUGE_INT = "9" * 5000  # above Python's 4300-digit int() limit
TRAIN_FORMAT = "hybrid-cola-train-v2"
POLICY_FORMAT = "hybrid-cola-policy-v1"
RESUME_CKPT = "model_000010.pt"  # newer than any real checkpoint of the tiny runs
READER_PATHS = ("export-onnx", "train teacher --resume")  # the policy-file and the training-checkpoint reader
COMMON_BAD_FILES = ("empty", "random_bytes")  # also given to every other loading path
META_EXPORT = ("obs_dim_negative", "history_negative", "history_huge", "policy_dt_nan")  # also to export-onnx
INIT_FROM_CKPT_KINDS = ("format_wrong", "config_bad_number", "config_not_dict_field")  # also to --init-from


# -- malicious pickles ---------------------------------------------------------------------------
def _marker_code(fallback_dir: Path, name: str) -> str:
    """Python that writes the marker file `name` into $HYBRID_COLA_FUZZ_MARKER_DIR (else fallback_dir)."""
    return (f"import os, pathlib; d = os.environ.get({MARKER_ENV!r}, {str(fallback_dir)!r}); "
            f"os.makedirs(d, exist_ok=True); pathlib.Path(d, {name!r}).write_text('code ran')")


class ExecPayload:
    """Unpickling this calls exec(code): the marker file is written."""

    def __init__(self, code: str):
        self.code = code

    def __reduce__(self):
        return (exec, (self.code,))


class SystemPayload:
    """Unpickling this calls os.system(command) (pickled as posix.system)."""

    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return (os.system, (self.command,))


# -- cases ---------------------------------------------------------------------------------------
Arg = str | bytes


@dataclass
class Case:
    """One bad input. argv: after the executable (str or bytes items); names: words of which the
    error line must hold one; setup(case_dir) prepares the case folder (the command's cwd)."""

    name: str
    group: str
    argv: list[Arg]
    names: tuple[str, ...]
    expect_rc: int = EXIT_USAGE
    expect_error: bool = True
    env: dict[str, str] = field(default_factory=dict)
    setup: Callable[[Path], None] | None = None
    teardown: Callable[[Path], None] | None = None  # after the checks
    extra_dirs: tuple[Path, ...] = ()  # scanned for .tmp files too (shared mounts)
    note: str = ""


@dataclass
class Result:
    """A case's outcome: the exit code (None: timed out) and each check's verdict."""

    case: Case
    rc: int | None
    stdout: str
    stderr: str
    duration_s: float
    checks: dict[str, str]  # check -> "pass" / "fail" / "n/a"
    detail: list[str]


class Fixtures:
    """Input files, tiny real runs and mounts, built once under root/fx."""

    def __init__(self, root: Path, exe: Path, use_mounts: bool):
        self.root = root
        self.fx = root / "fx"
        self.fx.mkdir(parents=True)
        self.exe = exe
        self.use_mounts = use_mounts
        self.noenv_markers = root / "markers" / "_noenv"
        self.controls: list[dict] = []
        self.skipped: list[dict] = []
        self.bad_files: dict[str, Path] = {}  # kind -> file (or a path that does not exist / a folder)
        self.evil_files: dict[str, Path] = {}
        self.meta_files: dict[str, Path] = {}  # policy files with one bad header field
        self.train_ckpt_files: dict[str, Path] = {}  # training checkpoints with one bad entry
        self.urdfs: dict[str, Path] = {}
        self.ro_dir: Path | None = None
        self.can_fill_disk = False  # the full-disk cases can mount a tiny tmpfs
        self.teacher_run: Path | None = None
        self.student_run: Path | None = None
        self.bench_run: Path | None = None

    # controls: a command that must exit 0
    def control(self, name: str, argv: Sequence[Arg], cwd: Path, env: dict[str, str] | None = None,
                timeout_s: float = 300.0) -> bool:
        t0 = time.monotonic()
        try:
            proc = subprocess.run([str(self.exe), *argv], cwd=cwd, env=case_env(self.root / "markers" / "_controls", env),
                                  capture_output=True, text=True, errors="backslashreplace", timeout=timeout_s)
            rc, err = proc.returncode, proc.stderr
        except subprocess.TimeoutExpired:
            rc, err = None, "timed out"
        ok = rc == 0
        self.controls.append({"name": name, "command": command_text(argv), "rc": rc, "ok": ok,
                              "duration_s": round(time.monotonic() - t0, 2), "stderr": err.strip()[-800:] if not ok else ""})
        return ok

    def build(self) -> None:
        """Every fixture; a failed tiny run marks the cases that need it as skipped."""
        import torch

        fx = self.fx
        student = torch.load(SHIPPED_DIR / "student.pt", map_location="cpu", weights_only=True)
        shutil.copy(SHIPPED_DIR / "student.pt", fx / "student_real.pt")
        shutil.copy(SHIPPED_DIR / "teacher.pt", fx / "teacher_real.pt")
        rng = random.Random(12)
        raw = (SHIPPED_DIR / "student.pt").read_bytes()

        bad = self.bad_files
        bad["missing"] = fx / "missing.pt"
        (bad.setdefault("empty", fx / "empty.pt")).write_bytes(b"")
        (bad.setdefault("folder", fx / "folder.pt")).mkdir()
        (bad.setdefault("truncated", fx / "truncated.pt")).write_bytes(raw[: len(raw) // 2])
        (bad.setdefault("truncated_tiny", fx / "truncated_tiny.pt")).write_bytes(raw[:100])
        (bad.setdefault("random_bytes", fx / "random_bytes.pt")).write_bytes(rng.randbytes(4096))
        (bad.setdefault("json", fx / "policy.json")).write_text(json.dumps(
            {"format": POLICY_FORMAT, **{k: v for k, v in student.items() if k != "state_dict"}}))
        (bad.setdefault("text", fx / "text.pt")).write_text("hello, I am not a policy\n")
        (bad.setdefault("header_corrupt", fx / "header_corrupt.pt")).write_bytes(rng.randbytes(64) + raw[64:])
        torch.save(torch.zeros(3), bad.setdefault("tensor", fx / "tensor.pt"))
        torch.save([1, 2, 3], bad.setdefault("list", fx / "list.pt"))
        torch.save({"format": "not-a-hybrid-cola-file", "x": 1}, bad.setdefault("wrong_format", fx / "wrong_format.pt"))

        evil = self.evil_files
        def code(name: str) -> str:
            return _marker_code(self.noenv_markers, name)
        torch.save(ExecPayload(code("evil_exec")), evil.setdefault("evil_exec", fx / "evil_exec.pt"))
        nested = dict(student)
        nested["state_dict"] = dict(student["state_dict"])
        nested["state_dict"]["mlp.0.weight"] = ExecPayload(code("evil_in_policy"))
        torch.save(nested, evil.setdefault("evil_in_policy", fx / "evil_in_policy.pt"))
        evil.setdefault("evil_legacy_pickle", fx / "evil_legacy_pickle.pt").write_bytes(
            pickle.dumps(ExecPayload(code("evil_legacy_pickle")), protocol=2))
        shell = f'python3 -c {shlex.quote(code("evil_os_system"))}'
        torch.save(SystemPayload(shell), evil.setdefault("evil_os_system", fx / "evil_os_system.pt"))
        torch.save({"format": TRAIN_FORMAT, "kind": "teacher", "iteration": 10, "runner": {},
                    "rng": {"python": ExecPayload(code("evil_in_train_ckpt"))}, "config": {}, "logger": {},
                    "env_counters": torch.zeros(1, 3)}, evil.setdefault("evil_in_train_ckpt", fx / "evil_in_train_ckpt.pt"))
        self._check_evil_files()

        meta = self.meta_files
        def mutate(name: str, **changes) -> None:
            payload = dict(student)
            for key, value in changes.items():
                if value is _DROP:
                    payload.pop(key)
                else:
                    payload[key] = value
            torch.save(payload, meta.setdefault(name, fx / f"meta_{name}.pt"))
        mutate("obs_dim_negative", obs_dim=-1)
        mutate("obs_dim_huge", obs_dim=10**12)
        mutate("obs_dim_text", obs_dim="abc")
        mutate("obs_dim_missing", obs_dim=_DROP)
        mutate("hidden_negative", hidden_dims=[-5])
        mutate("hidden_empty", hidden_dims=[])
        mutate("history_negative", history=-1)
        mutate("history_huge", history=10**9)
        mutate("policy_dt_nan", policy_dt_s=float("nan"))
        mutate("policy_dt_negative", policy_dt_s=-1.0)
        mutate("activation_unknown", activation="nope")
        mutate("role_unknown", role="boss")
        mutate("action_dim_wrong", action_dim=7)
        mutate("clip_nan", action_scale=dict(student["action_scale"], clip=float("nan")))
        mutate("state_dict_not_dict", state_dict=[1, 2])
        mutate("state_dict_shape", state_dict={k: torch.zeros(2) for k in student["state_dict"]})

        self._make_urdfs()
        self._make_mounts()
        self._tiny_runs()
        if self.teacher_run is not None:
            ckpt = torch.load(next((self.teacher_run / "checkpoints").glob("model_*.pt")), map_location="cpu",
                              weights_only=True)
            tc = self.train_ckpt_files
            def ckpt_mutation(name: str, **changes) -> None:
                payload = dict(ckpt)
                payload.update(changes)
                torch.save(payload, tc.setdefault(name, fx / f"train_{name}.pt"))
            ckpt_mutation("format_wrong", format="hybrid-cola-train-v1")
            ckpt_mutation("kind_unknown", kind="boss")
            ckpt_mutation("iteration_text", iteration="ten")
            ckpt_mutation("counters_missing", env_counters=None)
            ckpt_mutation("config_bad_number", config=dict(ckpt["config"], seed=-1))
            ckpt_mutation("config_not_dict_field", config=dict(ckpt["config"], env="not-a-dict"))
            ckpt_mutation("runner_empty", runner={})

    def _check_evil_files(self) -> None:
        """Control: each malicious file runs its code when unpickled WITHOUT weights_only."""
        import torch

        probe = self.root / "markers" / "_positive_control"
        old = os.environ.get(MARKER_ENV)
        os.environ[MARKER_ENV] = str(probe)
        try:
            for name, path in self.evil_files.items():
                try:
                    torch.load(path, map_location="cpu", weights_only=False)
                except Exception:  # noqa: BLE001 - the legacy pickle runs its code, then fails the magic number
                    pass
                ok = (probe / name).is_file()
                self.controls.append({"name": f"malicious file {path.name} runs code when unpickled unsafely",
                                      "command": f"torch.load({path.name!r}, weights_only=False)", "rc": None, "ok": ok,
                                      "duration_s": 0.0, "stderr": "" if ok else "no marker written"})
        finally:
            if old is None:
                os.environ.pop(MARKER_ENV, None)
            else:
                os.environ[MARKER_ENV] = old

    def _make_urdfs(self) -> None:
        """Copies of the shipped URDF with one bad field each, in <variant>/urdf/ with <variant>/meshes
        a symlink to the real meshes (g1.py takes the meshes from ../meshes)."""
        sys.path.insert(0, str(REPO))
        from hybrid_cola.robots.g1 import find_g1_urdf  # noqa: PLC0415

        saved = os.environ.pop(URDF_ENV, None)
        try:
            source = find_g1_urdf()
        finally:
            if saved is not None:
                os.environ[URDF_ENV] = saved
        text = re.sub(r"<!--.*?-->", "", source.read_text(), flags=re.S)  # the commented-out floating joint
        meshes = source.parent.parent / "meshes"

        def sub(pattern: str, repl: str, count: int = 1) -> str:
            out, n = re.subn(pattern, repl, text, count=count)
            assert n, pattern
            return out

        first_revolute = re.search(r'<joint name="[^"]*" type="revolute">.*?</joint>\s*', text, re.S)
        bomb = ('<?xml version="1.0"?>\n<!DOCTYPE r [<!ENTITY a "aaaaaaaaaa">'
                + "".join(f'<!ENTITY {chr(98 + i)} "{("&" + chr(97 + i) + ";") * 10}">' for i in range(9))
                + ']>\n<robot name="g1">&j;</robot>\n')
        variants: dict[str, str | bytes | None] = {
            "good": text,
            "effort_text": sub(r'effort="[^"]*"', 'effort="abc"'),
            "effort_nan": sub(r'effort="[^"]*"', 'effort="nan"'),
            "effort_negative": sub(r'effort="[^"]*"', 'effort="-1"'),
            "effort_1e400": sub(r'effort="[^"]*"', 'effort="1e400"'),
            "velocity_zero": sub(r'velocity="[^"]*"', 'velocity="0"'),
            "lower_above_upper": sub(r'lower="[^"]*"\s+upper="[^"]*"', 'lower="2" upper="1"'),
            "mass_inf": sub(r'<mass\s+value="[^"]*"', '<mass value="inf"'),
            "mass_negative": sub(r'<mass\s+value="[^"]*"', '<mass value="-3"'),
            "mass_zero_all": sub(r'<mass\s+value="[^"]*"', '<mass value="0"', count=0),
            "inertia_negative": sub(r'ixx="[^"]*"', 'ixx="-1"'),
            "inertia_missing": sub(r'ixx="[^"]*"', ''),
            "xyz_two_numbers": sub(r'<origin\s+xyz="[^"]*"', '<origin xyz="0 0"'),
            "rpy_text": sub(r'rpy="[^"]*"', 'rpy="a b c"'),
            "axis_zero": sub(r'<axis\s+xyz="[^"]*"', '<axis xyz="0 0 0"'),
            "parent_unknown": sub(r'<parent\s+link="[^"]*"', '<parent link="no_such_link"'),
            "joint_removed": text[: first_revolute.start()] + text[first_revolute.end():],
            "truncated": text[: len(text) // 2],
            "random_bytes": random.Random(7).randbytes(2048),
            "empty": "",
            "xml_bomb": bomb,
            "external_entity": '<?xml version="1.0"?>\n<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n'
                               '<robot name="g1">&x;</robot>\n',
        }
        for name, body in variants.items():
            folder = self.fx / "urdf" / name
            (folder / "urdf").mkdir(parents=True)
            path = folder / "urdf" / f"g1_{name}.urdf"
            path.write_bytes(body if isinstance(body, bytes) else body.encode())
            (folder / "meshes").symlink_to(meshes, target_is_directory=True)
            self.urdfs[name] = path
        folder = self.fx / "urdf" / "no_meshes"
        (folder / "urdf").mkdir(parents=True)
        (folder / "urdf" / "g1_no_meshes.urdf").write_text(text)
        self.urdfs["no_meshes"] = folder / "urdf" / "g1_no_meshes.urdf"
        ok = self.control("a copy of the shipped URDF (meshes symlinked) runs", ["run", "--duration=0.1"], self.fx,
                          {URDF_ENV: str(self.urdfs["good"])})
        if not ok:
            self.skipped.append({"what": "URDF cases", "why": "the good URDF copy does not run"})

    def _make_mounts(self) -> None:
        """ro/: a read-only folder; full/: a writable 8 KiB tmpfs (a full disk)."""
        ro = self.root / "ro"
        ro.mkdir()
        (ro / "existing_folder").mkdir()
        ro.chmod(0o555)
        if _writable(ro) and self.use_mounts:  # root: chmod does not stop it; a read-only tmpfs does
            ro.chmod(0o755)
            _mount(["-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)])
        if not _writable(ro):
            self.ro_dir = ro
        else:
            self.skipped.append({"what": "read-only folder cases",
                                 "why": "running as root without mount rights (or --no-mount): no read-only folder"})
        full = self.root / "full-probe"  # each full-disk case mounts its own (`_full_setup`)
        full.mkdir()
        if self.use_mounts and _mount(["-t", "tmpfs", "-o", f"size={FULL_DISK_SIZE}", "tmpfs", str(full)]):
            subprocess.run(["umount", str(full)], capture_output=True)
            self.can_fill_disk = True
        else:
            self.skipped.append({"what": "full-disk cases", "why": "no tmpfs mount (needs root, or --no-mount)"})

    def _tiny_runs(self) -> None:
        """A 2-iteration teacher and student run (1 env, checkpoints at 2) and a 1-episode walk bench."""
        base = ["--num-envs=1", "--restart-every=1", "--no-progress"]
        if self.control("tiny teacher run (2 BC iterations, 1 env)",
                        ["train", "teacher", "--iterations=2", "--bc-iterations=2", *base, "--run-dir=run_teacher"], self.fx):
            self.teacher_run = self.fx / "run_teacher"
            if self.control("tiny student run (2 iterations, 1 env)",
                            ["train", "student", "--teacher", str(self.teacher_run / "policy.pt"), "--iterations=2", *base,
                             "--run-dir=run_student"], self.fx):
                self.student_run = self.fx / "run_student"
        if self.teacher_run is None:
            self.skipped.append({"what": "train --resume / --init-from cases on a real run", "why": "the tiny teacher run failed"})
        elif self.student_run is None:
            self.skipped.append({"what": "train student --resume cases on a real run", "why": "the tiny student run failed"})
        if self.control("tiny bench (walk, wbc, 1 episode of 2 s, 1 worker)",
                        ["bench", "--suite=walk", "--controllers=wbc", "--episodes=1", "--duration=2", "--workers=1",
                         "--no-progress", "--out=bench_walk"], self.fx):
            self.bench_run = self.fx / "bench_walk"
        else:
            self.skipped.append({"what": "bench re-run / --resume cases", "why": "the tiny bench failed"})
        self.control("the shipped student exports as ONNX",
                     ["export-onnx", "--checkpoint", str(self.fx / "student_real.pt"), "--out=control/student.onnx"], self.fx)

    def cleanup(self) -> None:
        """Unmount every mount under the temporary root (the deepest first)."""
        with open("/proc/mounts", encoding="utf-8") as f:
            points = [line.split()[1] for line in f]
        mine = [p for p in points if p == str(self.root) or p.startswith(str(self.root) + "/")]
        for point in sorted(mine, key=len, reverse=True):
            subprocess.run(["umount", point], capture_output=True)


_DROP = object()


def _writable(folder: Path) -> bool:
    probe = folder / ".fuzz-probe"
    try:
        probe.write_text("x")
        probe.unlink()
        return True
    except OSError:
        return False


def _mount(args: list[str]) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", *args], capture_output=True).returncode == 0


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def limit_memory() -> None:
    """Cap the address space of this process and so of every case (a runaway allocation fails)."""
    resource.setrlimit(resource.RLIMIT_AS, (CASE_MEMORY_LIMIT_BYTES, CASE_MEMORY_LIMIT_BYTES))


def case_env(marker_dir: Path, extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a case: this one without the project's variables, plus the marker folder."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("HYBRID_COLA_")}
    env[MARKER_ENV] = str(marker_dir)
    env.update(extra or {})
    return env


def command_text(argv: Sequence[Arg]) -> str:
    """`hybrid-cola ARGS` as shell text (bytes shown with their escapes, long items shortened)."""
    parts = []
    for a in argv:
        text = os.fsdecode(a) if isinstance(a, bytes) else a
        if len(text) > 80:
            text = f"{text[:20]}...<{len(text)} chars>"
        parts.append(shlex.quote(text.encode("utf-8", "backslashreplace").decode("ascii", "backslashreplace")))
    return "hybrid-cola " + " ".join(parts)


# -- the cases -----------------------------------------------------------------------------------

def bad_output_dirs(flag: str, blank: bool = False) -> list[tuple[str, str, tuple[str, ...]]]:
    """(case name, value, words the error must name) of bad output folders for `flag`."""
    cases = [("empty", "", (flag,))] + ([("blank", " ", (flag,))] if blank else [])
    return cases + [
        ("under /proc", "/proc/x", ("/proc",)),
        ("an existing regular file", "a_file", ("a_file",)),
        ("under a regular file", "a_file/sub", ("a_file",)),
        ("name too long", "a" * 300, ("aaaa",)),
    ]

def build_cases(fx: Fixtures) -> list[Case]:
    """Every case (see the module docstring)."""
    cases: list[Case] = []
    add = cases.append
    student = str(fx.fx / "student_real.pt")
    teacher = str(fx.fx / "teacher_real.pt")

    def dirs(*names: str) -> Callable[[Path], None]:
        def setup(d: Path) -> None:
            for n in names:
                (d / n).mkdir(parents=True, exist_ok=True)
            (d / "a_file").write_text("a regular file\n")
        return setup

    files_setup = dirs("existing_folder")

    # base arguments: valid and cheap, so that a bad input that is accepted runs briefly and exits 0
    RUN = ["run", "--duration=0.1"]
    BENCH = ["bench", "--suite=walk", "--controllers=wbc", "--episodes=1", "--duration=2", "--workers=1", "--no-progress",
             "--out=out"]
    TEACHER = ["train", "teacher", "--iterations=1", "--bc-iterations=1", "--num-envs=1", "--no-progress", "--run-dir=run"]
    STUDENT = ["train", "student", "--teacher", teacher, "--iterations=1", "--num-envs=1", "--no-progress", "--run-dir=run"]
    EXPORT = ["export-onnx", "--checkpoint", student, "--out=out.onnx"]

    def values(group: str, base: list[str], flag: str, bad: Sequence[str], names: tuple[str, ...] | None = None,
               **kw) -> None:
        for v in bad:
            add(Case(f"{group} {flag}={v[:24]!r}{'...' if len(v) > 24 else ''}", group, [*base, f"{flag}={v}"],
                     names or (flag,), **kw))

    # top level
    top = "top level"
    for name, argv, names in [
        ("no arguments", [], ("required", "command")),
        ("unknown subcommand", ["frobnicate"], ("frobnicate",)),
        ("empty subcommand", [""], ("invalid choice",)),
        ("unknown top-level option", ["--bogus"], ("--bogus", "required")),
        ("unknown option of run", ["run", "--bogus=1"], ("--bogus",)),
        ("stray positional of run", ["run", "extra"], ("extra",)),
        ("train without kind", ["train"], ("required", "teacher")),
        ("train unknown kind", ["train", "pupil"], ("pupil",)),
        ("train teacher without --run-dir", ["train", "teacher"], ("--run-dir",)),
        ("train student without --run-dir", ["train", "student"], ("--run-dir",)),
        ("bench without --out", ["bench"], ("--out",)),
        ("export-onnx without --checkpoint", ["export-onnx", "--out=x.onnx"], ("--checkpoint",)),
        ("export-onnx without --out", ["export-onnx", "--checkpoint", student], ("--out",)),
        ("option without its value", ["run", "--seed"], ("--seed",)),
        ("ambiguous option abbreviation", ["bench", "--out=o", "--s=1"], ("--s",)),
        ("non-UTF-8 subcommand", [b"r\xffun"], ("invalid choice",)),
    ]:
        add(Case(name, top, argv, names))

    # run: names and numbers
    g = "run"
    values(g, RUN, "--controller", ["nope", "", " ", "wbc,teacher", "x" * 5000], ("controller",))
    add(Case("run --controller non-UTF-8", g, [*RUN, b"--controller=wbc\xff"], ("controller",)))
    values(g, RUN, "--scenario", ["nope", "", "../straight"], ("scenario",))
    values(g, RUN, "--object", ["nope", "", "box;rm -rf /"], ("object",))
    values(g, RUN, "--suite", ["nope", ""], ("suite",))
    values(g, RUN, "--seed", ["nan", "inf", "-1", "1e300", "1e-9", "2147483648", "9" * 40, HUGE_INT, "", "abc", "1.5"])
    values(g, RUN, "--duration", ["nan", "inf", "-inf", "-1", "0", "1e300", "1e-9", "0.05", "3600.5", "", "abc", HUGE_INT])
    add(Case("run --duration -inf (separate value)", g, ["run", "--duration", "-inf"], ("--duration",)))
    add(Case("run --controller wbc --policy (a learned controller's file)", g, [*RUN, "--policy", student],
             ("--policy", "wbc")))
    add(Case("run --controller teacher --policy student file", g, [*RUN, "--controller=teacher", "--policy", student],
             ("student_real.pt",)))
    # run: --record output paths
    rec_names = ("--record",)
    for name, value, names in [
        ("folder with trailing slash", "existing_folder/", rec_names),
        ("existing folder", "existing_folder", rec_names),
        ("empty", "", rec_names),
        ("blank", "   ", rec_names),
        ("under /proc", "/proc/x.html", ("/proc",)),
        ("under a regular file", "a_file/x.html", ("a_file",)),
        ("file name too long", "a" * 300 + ".html", ("aaaa",)),
    ]:
        add(Case(f"run --record {name}", g, [*RUN, f"--record={value}"], names, setup=files_setup))
    if fx.ro_dir:
        add(Case("run --record in a read-only folder", g, [*RUN, f"--record={fx.ro_dir}/x.html"], (str(fx.ro_dir),),
                 extra_dirs=(fx.ro_dir,)))
    if fx.can_fill_disk:
        add(Case("run --record on a full disk", g, [*RUN, "--record", "FULL/x.html"], ("x.html",),
                 setup=_full_setup, teardown=_full_teardown))

    # bench: names and numbers
    g = "bench"
    values(g, BENCH, "--suite", ["nope", "", "WALK"], ("suite",))
    values(g, BENCH, "--controllers", ["nope", "", ",", "wbc,nope", "x" * 5000], ("controller",))
    carry = [*BENCH, "--suite=carry"]
    values(g, carry, "--scenarios", ["nope", "", ",,"], ("scenario",))
    values(g, carry, "--objects", ["nope", "", "box,nope"], ("object",))
    values(g, BENCH, "--episodes", ["0", "-1", "nan", "inf", "1e300", "1e-9", "10001", HUGE_INT, "", "abc", "1.5"])
    add(Case("bench collab --episodes 10000 (suite too large)", g, [*BENCH, "--suite=collab", "--controllers=wbc",
                                                                      "--episodes=10000"], ("--episodes",)))
    values(g, BENCH, "--seed", ["-1", "nan", "2147483648", "", "abc"])
    values(g, BENCH, "--duration", ["nan", "inf", "1.9", "0", "-1", "1e300", "1e-9", "3601", "", "abc"])
    values(g, BENCH, "--workers", ["0", "-1", "257", "nan", "1.5", "", HUGE_INT])
    add(Case("bench --resume --force together", g, [*BENCH, "--resume", "--force"], ("--resume", "--force")))
    for name, value, names in bad_output_dirs("--out", blank=True):
        add(Case(f"bench --out {name}", g, [*BENCH, f"--out={value}"], names, setup=files_setup))
    if fx.ro_dir:
        add(Case("bench --out in a read-only folder", g, [*BENCH, f"--out={fx.ro_dir}/out"], (str(fx.ro_dir),),
                 extra_dirs=(fx.ro_dir,)))
        add(Case("bench --out an existing read-only folder", g, [*BENCH, f"--out={fx.ro_dir}/existing_folder"],
                 (str(fx.ro_dir),), extra_dirs=(fx.ro_dir,)))
    if fx.can_fill_disk:
        add(Case("bench --out on a full disk", g, [*BENCH, "--out=FULL/out"], ("out",),
                 setup=_full_setup, teardown=_full_teardown))
    for value in ["student", "=x.pt", "student=", "=", " = "]:
        add(Case(f"bench --policy {value!r} (malformed)", g, [*BENCH, f"--policy={value}"], ("--policy",)))
    add(Case("bench --policy unknown controller", g, [*BENCH, f"--policy=nope={student}"], ("nope",)))
    add(Case("bench --policy non-learned controller", g, [*BENCH, f"--policy=wbc={student}"], ("wbc",)))
    add(Case("bench --policy teacher=<student file>", g, [*BENCH, "--controllers=teacher", f"--policy=teacher={student}"],
             ("student_real.pt",)))

    # train: numbers and names (teacher and student)
    for g, base in (("train teacher", TEACHER), ("train student", STUDENT)):
        values(g, base, "--iterations", ["0", "-1", "nan", "1e300", "1e-9", "10000001", HUGE_INT, "", "abc"])
        values(g, base, "--num-envs", ["0", "-1", "4097", "nan", "", HUGE_INT])
        values(g, base, "--seed", ["-1", "nan", "2147483648"])
        values(g, base, "--checkpoint-every", ["0", "-1", "nan", "inf", "86401", "", "abc", "1e-400"])
        values(g, base, "--restart-every", ["0", "-1", "nan", ""])
        values(g, base, "--steps-per-env", ["0", "-1", "nan", "100001", "", HUGE_INT])
        values(g, base, "--role", ["boss", "", "FOLLOWER"])
        for value in ["nope=1", "partner_force=abc", "partner_force=nan", "partner_force=inf", "partner_force", "=1", ""]:
            add(Case(f"{g} --reward-weight {value!r}", g, [*base, f"--reward-weight={value}"], ("--reward-weight",)))
        for name, value, names in bad_output_dirs("--run-dir"):
            add(Case(f"{g} --run-dir {name}", g, [*base, f"--run-dir={value}"], names, setup=files_setup))
        if fx.ro_dir:
            add(Case(f"{g} --run-dir in a read-only folder", g, [*base, f"--run-dir={fx.ro_dir}/run"], (str(fx.ro_dir),),
                     extra_dirs=(fx.ro_dir,)))
        if fx.can_fill_disk:
            add(Case(f"{g} --run-dir on a full disk", g, [*base, "--run-dir=FULL/run"], ("run",),
                     setup=_full_setup, teardown=_full_teardown))
    g = "train teacher"
    values(g, TEACHER, "--bc-iterations", ["-1", "nan", "abc", ""])
    values(g, TEACHER, "--ppo-regularisation", ["-1", "nan", "inf", "abc", ""])
    values(g, TEACHER, "--critic-warmup-iterations", ["-1", "abc"])
    values(g, TEACHER, "--joint-action-std", ["0", "-1", "nan", "inf", "abc"])
    values(g, TEACHER, "--ppo-regularisation-decay", ["-1", "nan", "1.5", "abc", ""])
    values(g, [*TEACHER, "--curriculum"], "--curriculum-promote", ["-0.1", "1.5", "nan", "inf", "abc", ""])
    values(g, [*TEACHER, "--curriculum"], "--curriculum-demote", ["-0.1", "1.5", "nan", ""])
    add(Case("train teacher --curriculum-promote without --curriculum", g, [*TEACHER, "--curriculum-promote=0.6"],
             ("--curriculum",)))
    add(Case("train teacher --curriculum with demote above promote", g,
             [*TEACHER, "--curriculum", "--curriculum-promote=0.4", "--curriculum-demote=0.6"], ("demote_below",)))
    # learning-curve: names, numbers and folders
    g = "learning-curve"
    CURVE = ["learning-curve", "--run-dir=run", "--out=curve", "--no-progress"]
    add(Case("learning-curve without --run-dir", g, ["learning-curve", "--out=curve"], ("--run-dir",)))
    add(Case("learning-curve without --out", g, ["learning-curve", "--run-dir=run"], ("--out",)))
    add(Case("learning-curve --run-dir missing", g, CURVE, ("--run-dir", "run")))
    add(Case("learning-curve --run-dir without policies", g, CURVE, ("--run-dir", "policies"), setup=dirs("run")))
    for flag, bad in (("--episodes", ["0", "-1", "nan", "10001", ""]), ("--seed", ["-1", "nan", "2147483648"]),
                      ("--workers", ["0", "257", "nan"]), ("--suite", ["nope", ""]), ("--controller", ["nope", ""])):
        values(g, CURVE, flag, bad, (flag.lstrip("-") if flag in ("--suite", "--controller") else flag,),
               setup=dirs("run"))
    add(Case("train student without --teacher", "train student",
             ["train", "student", "--iterations=1", "--num-envs=1", "--run-dir=run"], ("--teacher",)))
    add(Case("train student --teacher <a student file>", "train student", [*STUDENT, "--teacher", student],
             ("student_real.pt",)))
    add(Case("train teacher --init-from <a policy file>", g, [*TEACHER, "--init-from", student], ("student_real.pt",)))
    add(Case("train teacher --init-from with --resume", g, [*TEACHER, "--resume", "--init-from", student],
             ("--init-from",)))
    add(Case("train teacher --resume in an empty run folder", g, [*TEACHER, "--resume"], ("--resume", "run"),
             setup=dirs("run")))
    add(Case("train teacher --resume in a missing run folder", g, [*TEACHER, "--resume"], ("--resume", "run")))

    # export-onnx: output paths
    g = "export-onnx"
    for name, value, names in [
        ("empty", "", ("--out",)),
        ("folder with trailing slash", "existing_folder/", ("--out",)),
        ("existing folder", "existing_folder", ("--out",)),
        ("under /proc", "/proc/x.onnx", ("/proc",)),
        ("under a regular file", "a_file/x.onnx", ("a_file",)),
        ("name too long", "a" * 300 + ".onnx", ("aaaa",)),
    ]:
        add(Case(f"export-onnx --out {name}", g, [*EXPORT, f"--out={value}"], names, setup=files_setup))
    if fx.ro_dir:
        add(Case("export-onnx --out in a read-only folder", g, [*EXPORT, f"--out={fx.ro_dir}/x.onnx"],
                 (str(fx.ro_dir),), extra_dirs=(fx.ro_dir,)))
    if fx.can_fill_disk:
        add(Case("export-onnx --out on a full disk", g, [*EXPORT, "--out=FULL/x.onnx"], ("x.onnx", "FULL"),
                 setup=_full_setup, teardown=_full_teardown))

    # every loading path x every bad / malicious file
    def load_paths(path: Path) -> list[tuple[str, str, list[str], Callable[[Path], None] | None, tuple[str, ...]]]:
        """(group, label, argv, setup, names) of each loading path given `path`."""
        p = str(path)
        resume_names = (RESUME_CKPT, "checkpoints")
        return [
            ("run", "run --policy", [*RUN, "--controller=student", "--policy", p], None, (path.name,)),
            ("bench", "bench --policy student=F", [*BENCH, "--controllers=student", f"--policy=student={p}"], None,
             (path.name,)),
            ("export-onnx", "export-onnx --checkpoint", ["export-onnx", "--checkpoint", p, "--out=out.onnx"], None,
             (path.name,)),
            ("train student", "train student --teacher", [*STUDENT, "--teacher", p], None, (path.name,)),
            ("train teacher", "train teacher --init-from", [*TEACHER, "--init-from", p], None, (path.name,)),
            ("train teacher", "train teacher --resume (run/checkpoints/model_000010.pt)", [*TEACHER, "--resume"],
             _resume_setup(path), resume_names),
            ("train student", "train student --resume (run/checkpoints/model_000010.pt)", [*STUDENT, "--resume"],
             _resume_setup(path), resume_names),
        ]

    # (each loading case costs ~4 s of CPU: torch and the controllers are imported)
    for kind, path in fx.evil_files.items():  # malicious: every path
        for group, label, argv, setup, names in load_paths(path):
            add(Case(f"{label}: {kind}", group, argv, names, setup=setup))
    for kind, path in fx.bad_files.items():  # corrupt: both readers, the common kinds every path
        for group, label, argv, setup, names in load_paths(path):
            if label.startswith(READER_PATHS) or kind in COMMON_BAD_FILES:
                add(Case(f"{label}: {kind}", group, argv, names, setup=setup))
    for kind, path in fx.meta_files.items():  # bad header fields: run (file + controller checks), some export
        paths = load_paths(path)
        for group, label, argv, setup, names in [paths[0]] + ([paths[2]] if kind in META_EXPORT else []):
            add(Case(f"{label}: policy header {kind}", group, argv, names, setup=setup))

    # real runs: resume and init-from
    if fx.teacher_run is not None:
        g = "train teacher"
        ckpt_real = next((fx.teacher_run / "checkpoints").glob("model_*.pt"))
        tr = ["train", "teacher", "--no-progress", "--run-dir=run", "--resume"]
        copy_teacher = _copy_setup(fx.teacher_run, "run")
        add(Case("train teacher --resume --iterations 1 below the checkpoint's 2", g, [*tr, "--iterations=1"],
                 ("--iterations",), setup=copy_teacher))
        for flag, value in [("--num-envs", "2"), ("--seed", "3"), ("--role", "leader"), ("--restart-every", "2"),
                            ("--reward-weight", "partner_force=0.5")]:
            add(Case(f"train teacher --resume with another {flag}", g, [*tr, "--iterations=3", f"{flag}={value}"],
                     (flag.lstrip("-").replace("-", "_"), "differs"), setup=copy_teacher))
        add(Case("train student --resume in a teacher run", "train student",
                 ["train", "student", "--no-progress", "--run-dir=run", "--resume", "--iterations=3"],
                 ("teacher run", "--resume"), setup=copy_teacher))
        for kind, path in fx.train_ckpt_files.items():
            if kind in INIT_FROM_CKPT_KINDS:
                add(Case(f"train teacher --init-from: training checkpoint {kind}", g,
                         [*TEACHER, "--init-from", str(path)], (path.name,)))
            add(Case(f"train teacher --resume: training checkpoint {kind}", g, [*tr, "--iterations=3"],
                     (RESUME_CKPT,), setup=_resume_setup(path)))
        add(Case("train teacher --resume: newer corrupt checkpoint, --iterations below the intact one", g,
                 [*tr, "--iterations=1"], ("--iterations",),
                 setup=_chain(copy_teacher, _resume_setup(fx.bad_files["truncated"]))))
        for kind in ("evil_in_train_ckpt", "evil_os_system", "evil_legacy_pickle"):  # a fallback: "nothing to do", exit 0
            add(Case(f"train teacher --resume: newer malicious checkpoint ({kind}) next to an intact one (no fallback)",
                     g, [*tr, "--iterations=2"], (RESUME_CKPT,),
                     setup=_chain(copy_teacher, _resume_setup(fx.evil_files[kind]))))
        add(Case("export-onnx --checkpoint <a training checkpoint>", "export-onnx",
                 ["export-onnx", "--checkpoint", str(ckpt_real), "--out=out.onnx"], (ckpt_real.name,)))
        add(Case("run --policy <a training checkpoint>", "run", [*RUN, "--controller=teacher", "--policy", str(ckpt_real)],
                 (ckpt_real.name,)))
    if fx.student_run is not None:
        g = "train student"
        copy_student = _copy_setup(fx.student_run, "run")
        sr = ["train", "student", "--no-progress", "--run-dir=run", "--resume"]
        add(Case("train student --resume --iterations 1 below the checkpoint's 2", g, [*sr, "--iterations=1"],
                 ("--iterations",), setup=copy_student))
        add(Case("train student --resume with another --teacher", g, [*sr, "--iterations=3", "--teacher", teacher],
                 ("teacher", "differs"), setup=copy_student))
        add(Case("train student --resume with another --num-envs", g, [*sr, "--iterations=3", "--num-envs=2"],
                 ("num_envs",), setup=copy_student))
        add(Case("train teacher --resume in a student run", "train teacher",
                 ["train", "teacher", "--no-progress", "--run-dir=run", "--resume", "--iterations=3"],
                 ("student run", "--resume"), setup=copy_student))
        student_ckpt = next((fx.student_run / "checkpoints").glob("model_*.pt"))
        add(Case("train teacher --init-from <a student's training checkpoint>", "train teacher",
                 [*TEACHER, "--init-from", str(student_ckpt)], (student_ckpt.name,)))

    # bench: a folder with results, --resume with other arguments
    if fx.bench_run is not None:
        g = "bench"
        copy_bench = _copy_setup(fx.bench_run, "out")
        add(Case("bench re-run into a folder with results (no --resume / --force)", g, BENCH, ("--resume", "out"),
                 setup=copy_bench))
        for flag, value in [("--seed", "5"), ("--duration", "3"), ("--episodes", "2"), ("--controllers", "admittance"),
                            ("--suite", "walk-wide")]:
            add(Case(f"bench --resume with another {flag}", g, [*BENCH, "--resume", f"{flag}={value}"],
                     ("--resume",), setup=copy_bench))
        add(Case("bench --resume: config.json is not JSON", g, [*BENCH, "--resume"], ("config.json",),
                 setup=_chain(copy_bench, _write("out/config.json", b"{not json"))))
        add(Case("bench --resume: config.json random bytes", g, [*BENCH, "--resume"], ("config.json",),
                 setup=_chain(copy_bench, _write("out/config.json", random.Random(3).randbytes(512)))))
        add(Case("bench --resume: episodes.jsonl random bytes", g, [*BENCH, "--resume"], ("episodes.jsonl",),
                 setup=_chain(copy_bench, _write("out/episodes.jsonl", b"\xff\xfe" + random.Random(4).randbytes(512)))))
        add(Case("bench re-run: episodes.jsonl random bytes", g, BENCH, ("episodes.jsonl",),
                 setup=_chain(copy_bench, _write("out/episodes.jsonl", b"\xff\xfe" + random.Random(5).randbytes(512)))))
        add(Case("bench --resume: episodes.jsonl is a folder", g, [*BENCH, "--resume"], ("episodes.jsonl",),
                 setup=_chain(copy_bench, _replace_with_folder("out/episodes.jsonl"))))
        add(Case("bench --resume: a malicious pickled plot log (finished run: ignored, exit 0)", g, [*BENCH, "--resume"],
                 (), expect_rc=0, expect_error=False,
                 setup=_chain(copy_bench, _evil_npz("out/plot_logs/0.npz", _marker_code(fx.noenv_markers, "evil_npz"))),
                 note="np.load(allow_pickle=False): the object array is refused, the run is complete"))

    # robot descriptions through HYBRID_COLA_G1_URDF
    if fx.urdfs:
        for name, path in fx.urdfs.items():
            if name == "good":
                continue
            names = ("meshes",) if name == "no_meshes" else (path.name,)
            add(Case(f"run with URDF {name}", "run", RUN, names, env={URDF_ENV: str(path)}))
        bad_urdf = {URDF_ENV: str(fx.urdfs["effort_text"])}
        for group, argv in [("bench", BENCH), ("train teacher", TEACHER), ("train student", STUDENT)]:
            add(Case(f"{group} with URDF effort_text", group, argv, (fx.urdfs["effort_text"].name,), env=bad_urdf))
        add(Case("run with HYBRID_COLA_G1_URDF a folder", "run", RUN, (URDF_ENV,), env={URDF_ENV: str(fx.fx)}))
        add(Case("run with HYBRID_COLA_G1_URDF missing", "run", RUN, (URDF_ENV,), env={URDF_ENV: str(fx.fx / "nope.urdf")}))
        add(Case("run with HYBRID_COLA_G1_URDF /dev/null", "run", RUN, (URDF_ENV,), env={URDF_ENV: "/dev/null"}))
    return cases


def _chain(*setups: Callable[[Path], None]) -> Callable[[Path], None]:
    def setup(d: Path) -> None:
        for s in setups:
            s(d)
    return setup


def _copy_setup(source: Path, name: str) -> Callable[[Path], None]:
    def setup(d: Path) -> None:
        shutil.copytree(source, d / name, symlinks=True)
    return setup


def _resume_setup(path: Path) -> Callable[[Path], None]:
    """run/checkpoints/model_000010.pt = `path` (a folder if it is one, nothing if it does not exist)."""
    def setup(d: Path) -> None:
        folder = d / "run" / "checkpoints"
        folder.mkdir(parents=True, exist_ok=True)
        if path.is_dir():
            (folder / RESUME_CKPT).mkdir()
        elif path.exists():
            shutil.copy(path, folder / RESUME_CKPT)
    return setup


def _write(relative: str, data: bytes) -> Callable[[Path], None]:
    def setup(d: Path) -> None:
        (d / relative).write_bytes(data)
    return setup


def _replace_with_folder(relative: str) -> Callable[[Path], None]:
    def setup(d: Path) -> None:
        (d / relative).unlink()
        (d / relative).mkdir()
    return setup


def _evil_npz(relative: str, code: str) -> Callable[[Path], None]:
    def setup(d: Path) -> None:
        import numpy as np

        (d / relative).parent.mkdir(parents=True, exist_ok=True)
        array = np.empty(1, dtype=object)
        array[0] = ExecPayload(code)
        np.savez(d / relative, t_s=array)
    return setup


def _full_setup(d: Path) -> None:
    """d/FULL: an 8 KiB tmpfs of the case's own (a full disk once a file of more than a few KiB is written)."""
    (d / "FULL").mkdir()
    if not _mount(["-t", "tmpfs", "-o", f"size={FULL_DISK_SIZE}", "tmpfs", str(d / "FULL")]):
        raise RuntimeError(f"cannot mount a tmpfs at {d / 'FULL'}")


def _full_teardown(d: Path) -> None:
    subprocess.run(["umount", str(d / "FULL")], capture_output=True)


# -- running and checking ------------------------------------------------------------------------
def tmp_leftovers(folders: Sequence[Path]) -> list[str]:
    found = []
    for folder in folders:
        if not folder.exists():
            continue
        for dirpath, dirnames, filenames in os.walk(folder):
            for n in dirnames + filenames:
                if ".tmp" in n:
                    found.append(str(Path(dirpath) / n))
    return found


def run_case(index: int, case: Case, root: Path, exe: Path, timeout_s: float, noenv_markers: Path) -> Result:
    """Run one case in root/cases/<index> and check it."""
    d = root / "cases" / f"{index:03d}"
    d.mkdir(parents=True)
    markers = root / "markers" / f"{index:03d}"
    if case.setup is not None:
        case.setup(d)
    t0 = time.monotonic()
    try:
        proc = subprocess.run([str(exe), *case.argv], cwd=d, env=case_env(markers, case.env), capture_output=True,
                              timeout=timeout_s, stdin=subprocess.DEVNULL)
        rc, out, err = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as exc:
        rc, out, err = None, exc.stdout or b"", exc.stderr or b""
    duration_s = time.monotonic() - t0
    stdout = out.decode("utf-8", "backslashreplace")
    stderr = err.decode("utf-8", "backslashreplace")
    checks: dict[str, str] = {}
    detail: list[str] = []

    def verdict(check: str, ok: bool | None, why: str = "") -> None:
        checks[check] = "n/a" if ok is None else ("pass" if ok else "fail")
        if ok is False and why:
            detail.append(f"{check}: {why}")

    verdict("exit_code", rc == case.expect_rc, f"exit {'timeout' if rc is None else rc}, expected {case.expect_rc}")
    verdict("no_traceback", "Traceback" not in stdout + stderr, "a traceback was printed")
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if not ln.startswith(WARNING_PREFIX)]
    error_line = errors[0] if len(errors) == 1 and errors[0].startswith(ERROR_PREFIX) else None
    if case.expect_error:
        verdict("one_line_error", error_line is not None,
                f"{len(errors)} non-warning stderr lines" + ("" if not errors else f", first {errors[0][:120]!r}"))
        named = error_line is not None and any(n in error_line for n in case.names)
        verdict("names_culprit", named, f"the error names none of {list(case.names)}")
        verdict("no_exit_0", rc != 0, "exit 0 on a bad input")
    else:
        for check in ("one_line_error", "names_culprit", "no_exit_0"):
            verdict(check, None)
    ran = [str(p) for folder in (markers, noenv_markers) if folder.is_dir() for p in folder.iterdir()]
    verdict("no_code_execution", not ran, f"marker files written: {ran}")
    leftovers = tmp_leftovers([d, *case.extra_dirs])
    verdict("no_tmp_files", not leftovers, f"left: {leftovers[:5]}")
    if case.teardown is not None:
        case.teardown(d)
    return Result(case, rc, stdout, stderr, duration_s, checks, detail)


def scrub(text: str, root: Path) -> str:
    """`text` with the temporary root replaced by $TMP (stable reports)."""
    return text.replace(str(root), "$TMP")


def write_reports(results: list[Result], fx: Fixtures, out_dir: Path, root: Path, wall_s: float) -> tuple[dict, str]:
    """OUT/fuzz_cli.json and OUT/fuzz_cli.md; returns (the JSON document, the markdown)."""
    totals = {c: {"pass": 0, "fail": 0, "n/a": 0} for c in CHECKS}
    for r in results:
        for c in CHECKS:
            totals[c][r.checks[c]] += 1
    failing = [r for r in results if "fail" in r.checks.values()]
    groups: dict[str, int] = {}
    for r in results:
        groups[r.case.group] = groups.get(r.case.group, 0) + 1
    controls_failed = [c for c in fx.controls if not c["ok"]]
    doc = {
        "summary": {"cases": len(results), "cases_failing": len(failing), "controls": len(fx.controls),
                    "controls_failing": len(controls_failed), "wall_time_s": round(wall_s, 1),
                    "cases_per_group": groups, "checks": totals},
        "skipped": fx.skipped,
        "controls": [{k: scrub(str(v), root) if isinstance(v, str) else v for k, v in c.items()} for c in fx.controls],
        "cases": [{
            "name": r.case.name, "group": r.case.group, "command": scrub(command_text(r.case.argv), root),
            "env": {k: scrub(v, root) for k, v in r.case.env.items()}, "expected_rc": r.case.expect_rc, "rc": r.rc,
            "duration_s": round(r.duration_s, 2), "checks": r.checks, "failures": [scrub(x, root) for x in r.detail],
            "stderr": scrub(r.stderr.strip(), root)[-1500:], "note": r.case.note,
        } for r in results],
    }
    md = [f"# CLI fuzz: {len(results)} bad inputs", "",
          f"`scripts/fuzz_cli.py`: every case runs `hybrid-cola ...` as a subprocess in its own temporary folder "
          f"(wall time {wall_s:.0f} s). Cases per group: "
          + ", ".join(f"{g} {n}" for g, n in groups.items()) + ".", "",
          "| Check | Pass | Fail | n/a |", "|---|---|---|---|"]
    md += [f"| {c} | {t['pass']} | {t['fail']} | {t['n/a']} |" for c, t in totals.items()]
    md += ["", f"Controls (must succeed): {len(fx.controls) - len(controls_failed)}/{len(fx.controls)} passed."]
    for c in controls_failed:
        md.append(f"- FAILED control: {c['name']}: `{scrub(c['command'], root)}` exit {c['rc']}: {scrub(c['stderr'], root)}")
    if fx.skipped:
        md += ["", "Skipped:"] + [f"- {s['what']}: {s['why']}" for s in fx.skipped]
    md += ["", f"## Failing cases ({len(failing)})", ""]
    if not failing:
        md.append("None.")
    for r in failing:
        env = "".join(f"{k}={scrub(v, root)} " for k, v in r.case.env.items())
        md += [f"### {r.case.name}", "", f"`{env}{scrub(command_text(r.case.argv), root)}` -> exit {r.rc}", ""]
        md += [f"- {scrub(x, root)}" for x in r.detail]
        err = scrub(r.stderr.strip(), root)
        md += ["", "```", textwrap.shorten(err, 1200, placeholder=" ...") if err else "(empty stderr)", "```", ""]
    slow = sorted(results, key=lambda r: -r.duration_s)[:5]
    md += ["", "Slowest cases: " + "; ".join(f"{r.case.name} {r.duration_s:.1f} s" for r in slow), ""]
    text = "\n".join(md)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "fuzz_cli.json").write_text(json.dumps(doc, indent=1) + "\n")
    (out_dir / "fuzz_cli.md").write_text(text)
    return doc, text


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="report folder (default docs/results/fuzz)")
    parser.add_argument("--exe", type=Path, default=DEFAULT_EXE, help="the hybrid-cola executable (default .venv/bin)")
    parser.add_argument("--jobs", type=int, default=2, help="cases run at the same time (default 2)")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds per case (default 60)")
    parser.add_argument("--filter", default=None, help="only the cases whose name holds this text")
    parser.add_argument("--no-mount", action="store_true", help="no tmpfs mounts (read-only / full-disk cases skipped)")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = parser.parse_args(argv)
    try:
        import torch  # noqa: F401
    except ImportError:
        print("fuzz_cli: run it with the project's Python: .venv/bin/python scripts/fuzz_cli.py", file=sys.stderr)
        return 2
    if not args.exe.is_file():
        print(f"fuzz_cli: {args.exe} not found (bash scripts/test.sh installs .venv)", file=sys.stderr)
        return 2
    limit_memory()
    signal.signal(signal.SIGTERM, _interrupt)  # `timeout` / kill: unmount and clean up on the way out
    t0 = time.monotonic()
    root = Path(tempfile.mkdtemp(prefix="hybrid-cola-fuzz-"))
    fx = Fixtures(root, args.exe, use_mounts=not args.no_mount)
    try:
        print(f"fixtures and controls in {root} ...", flush=True)
        fx.build()
        cases = build_cases(fx)
        if args.filter:
            cases = [c for c in cases if args.filter in c.name]
        print(f"{len(cases)} cases, {args.jobs} at a time", flush=True)
        results: list[Result | None] = [None] * len(cases)
        pool = concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs))
        try:
            futures = {pool.submit(run_case, i, c, root, args.exe, args.timeout, fx.noenv_markers): i
                       for i, c in enumerate(cases)}
            for n, future in enumerate(concurrent.futures.as_completed(futures), 1):
                i = futures[future]
                r = future.result()
                results[i] = r
                bad = [c for c, v in r.checks.items() if v == "fail"]
                print(f"[{n:3d}/{len(cases)}] {'FAIL' if bad else 'ok  '} {r.duration_s:5.1f} s  {r.case.name}"
                      + (f"  ({', '.join(bad)})" if bad else ""), flush=True)
        finally:  # interrupted: the running cases finish (timeout), the others are dropped
            pool.shutdown(wait=True, cancel_futures=True)
        leftover = tmp_leftovers([root])
        if leftover:
            print(f"WARNING: .tmp files under the temporary root: {leftover[:5]}", flush=True)
            fx.controls.append({"name": "no .tmp file anywhere under the temporary root", "command": "-", "rc": None,
                                "ok": False, "duration_s": 0.0, "stderr": " ".join(leftover[:5])})
        stray = list(fx.noenv_markers.iterdir()) if fx.noenv_markers.is_dir() else []
        if stray:
            fx.controls.append({"name": "no marker file without the marker variable", "command": "-", "rc": None,
                                "ok": False, "duration_s": 0.0, "stderr": " ".join(map(str, stray))})
        done = [r for r in results if r is not None]
        doc, text = write_reports(done, fx, args.out, root, time.monotonic() - t0)
    finally:
        fx.cleanup()
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    print()
    print(text)
    print(f"reports: {args.out / 'fuzz_cli.json'}, {args.out / 'fuzz_cli.md'}")
    s = doc["summary"]
    return 1 if s["cases_failing"] or s["controls_failing"] else 0


if __name__ == "__main__":
    sys.exit(main())
