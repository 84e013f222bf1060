"""Mutation testing: put small bugs into the code and check that the module's fast tests fail.

``make mutation`` runs this. mutmut 3 (configured under ``[tool.mutmut]`` in pyproject.toml:
which files, which fast tests, which lines are message text) writes each mutant into a copy of
the code under ``mutants/`` and runs only the tests that reach the mutated function. This script
chooses the scopes below, runs mutmut on them, and writes a report: the score per scope, and
every survivor, either as a hole the tests still have or as an equivalent mutant named in
``tests/mutation/equivalent/*.toml`` with the reason it cannot be told from the right code.

    score = killed / (mutants - equivalent)

A timeout or a crash counts as killed (the bug did not pass unnoticed); a mutant no test
reaches counts as a survivor. Usage: ``python tests/mutation/run.py [--out FILE] [--scope NAME]``.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
EQUIVALENT_DIR = Path(__file__).with_name("equivalent")  # one TOML file per module


@dataclass(frozen=True)
class Scope:
    name: str
    goal: float
    patterns: tuple[str, ...]  # fnmatch patterns over mutmut's mutant names


def _functions(module: str, *names: str) -> tuple[str, ...]:
    """mutmut's names for these functions' mutants (``Class.method`` for methods)."""
    out = []
    for name in names:
        if "." in name:
            cls, method = name.split(".")
            out.append(f"{module}.xǁ{cls}ǁ{method}__mutmut_*")
        else:
            out.append(f"{module}.x_{name}__mutmut_*")
    return tuple(out)


#: What issue 9 asks to be measured, with its goals. The importers are measured on their
#: functions that handle units, axes and frame timing (parsing, forward kinematics, rates, gaps).
SCOPES = (
    Scope("safety filter", 0.85, ("robot_bridge.safety.*",)),
    Scope("metrics", 0.85, ("controller.metrics.*",)),
    Scope("model file", 0.75, ("motionmesh.model_artifact.*",)),
    Scope("backend lifecycle", 0.75, ("robot_bridge.backend.*",)),
    Scope("importers: units, axes, frame timing", 0.75,
          _functions("learning.demos.asf_amc", "parse_asf", "parse_amc", "_rotation", "forward_kinematics",
                     "read_asf_amc")
          + _functions("learning.demos.bvh", "_parse_motion", "forward_kinematics", "read_bvh")
          + _functions("learning.demos.trc", "read_trc", "objects_on_body_time")
          + _functions("learning.demos.deepmimic", "_quat", "_rot_z", "parse_clip", "forward_kinematics",
                       "read_deepmimic")
          + _functions("learning.demos.skeleton_map", "rate_from_period", "resample_uniform",
                       "FrameConversion.apply", "parse_up_axis", "up_rotation", "_dominant_axis",
                       "standing_height", "skeleton_to_keypoints")
          + _functions("learning.demonstration", "fill_gaps")),
)

# mutmut's exit codes (mutmut.stats.status_by_exit_code): 1 and 3 killed, 0 survived, 5 and 33 no
# tests, timeouts and signals (the mutant hung or crashed the interpreter) are killed too.
_SURVIVED, _NO_TESTS = {0}, {5, 33}
_NOT_RUN = {None, 2, 34}


def readable(mutant: str) -> str:
    """``pkg.mod.xǁCǁm__mutmut_3`` -> ``pkg.mod.C.m``; ``pkg.mod.x_f__mutmut_3`` -> ``pkg.mod.f``."""
    base = re.sub(r"__mutmut_\d+$", "", mutant)
    module, _, func = base.rpartition(".")
    if func.startswith("xǁ"):
        cls, method = func[2:].split("ǁ")
        return f"{module}.{cls}.{method}"
    return f"{module}.{func[2:] if func.startswith('x_') else func}"


def changed_lines(diff: str) -> tuple[str, str]:
    """The removed and the added lines of a mutant's diff, whitespace-trimmed and joined."""
    minus = [line[1:].strip() for line in diff.splitlines() if line.startswith("-") and not line.startswith("---")]
    plus = [line[1:].strip() for line in diff.splitlines() if line.startswith("+") and not line.startswith("+++")]
    return " / ".join(minus), " / ".join(plus)


@dataclass
class Equivalents:
    """Survivors named as equivalent: (function, removed line, added line) -> reason."""

    by_change: dict[tuple[str, str, str], str] = field(default_factory=dict)

    @classmethod
    def load(cls, folder: Path) -> "Equivalents":
        out = cls()
        for path in sorted(folder.glob("*.toml")):
            try:
                entries = tomllib.loads(path.read_text("utf-8")).get("equivalent", [])
                for entry in entries:
                    out.by_change[(entry["function"], entry["from"].strip(), entry["to"].strip())] = entry["why"]
            except (tomllib.TOMLDecodeError, KeyError, AttributeError) as exc:
                raise SystemExit(f"mutation: {path}: bad equivalent entry ({exc!r})") from None
        return out

    used: set[tuple[str, str, str]] = field(default_factory=set)

    def reason(self, function: str, removed: str, added: str) -> str | None:
        key = (function, removed, added)
        if key in self.by_change:
            self.used.add(key)
        return self.by_change.get(key)

    def unused(self) -> list[tuple[str, str, str]]:
        """Entries no survivor matched: the code or the tests changed; delete them."""
        return sorted(set(self.by_change) - self.used)


def run_mutmut(patterns: list[str], max_children: int) -> None:
    cmd = [sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children), *patterns]
    print("$", " ".join(cmd[2:5]), f"... ({len(patterns)} name patterns)", flush=True)
    done = subprocess.run(cmd, cwd=ROOT)
    if done.returncode != 0:
        sys.exit(f"mutation: mutmut failed (exit {done.returncode}); see its output above")


def results() -> dict[str, int | None]:
    """Every mutant's exit code, from mutmut's per-file results under mutants/."""
    out: dict[str, int | None] = {}
    for meta in (ROOT / "mutants").rglob("*.py.meta"):
        out.update(json.loads(meta.read_text("utf-8"))["exit_code_by_key"])
    return out


def diff_of(mutant: str) -> str:
    from mutmut.mutation.diff_apply import get_diff_for_mutant  # needs cwd = ROOT (mutmut's config)

    return get_diff_for_mutant(mutant)


def report(scopes, codes, equivalents: Equivalents, seconds: float) -> tuple[str, dict, bool]:
    lines = ["# Mutation testing report", "",
             "Written by `make mutation` (`tests/mutation/run.py`, mutmut "
             f"{_mutmut_version()})" + (f"; {seconds / 60:.1f} min on this machine. " if seconds else ". ") +
             "score = killed / (mutants - equivalent); a mutant no test reaches is a survivor.", "",
             "| scope | mutants | killed | survived | equivalent | no tests | score | goal | met |",
             "|---|---|---|---|---|---|---|---|---|"]
    summary, details, all_met = {}, [], True
    per_module: dict[str, list[int]] = {}  # module -> [mutants, killed, equivalent]
    for scope in scopes:
        names = sorted(k for k in codes if any(fnmatch.fnmatch(k, p) for p in scope.patterns))
        killed, survivors, equivalent, no_tests, not_run = [], [], [], [], []
        for name in names:
            code = codes[name]
            if code in _NOT_RUN:
                not_run.append(name)
                continue
            if code in _SURVIVED or code in _NO_TESTS:
                removed, added = changed_lines(diff_of(name))
                why = equivalents.reason(readable(name), removed, added)
                entry = (name, removed, added, why, code in _NO_TESTS)
                (equivalent if why else (no_tests if code in _NO_TESTS else survivors)).append(entry)
            else:
                killed.append(name)
        for group, index in ((names, 0), (killed, 1), (equivalent, 2)):
            for entry in group:
                name = entry if isinstance(entry, str) else entry[0]
                per_module.setdefault(name.rsplit(".", 1)[0], [0, 0, 0])[index] += 1
        counted = len(names) - len(not_run) - len(equivalent)
        score = len(killed) / counted if counted else 1.0
        met = score >= scope.goal and not not_run
        all_met &= met
        summary[scope.name] = {"mutants": len(names), "killed": len(killed), "survived": len(survivors),
                               "equivalent": len(equivalent), "no_tests": len(no_tests), "not_run": len(not_run),
                               "score": round(score, 4), "goal": scope.goal, "met": met}
        lines.append(f"| {scope.name} | {len(names)} | {len(killed)} | {len(survivors)} | {len(equivalent)} | "
                     f"{len(no_tests)} | {100 * score:.1f} % | {100 * scope.goal:.0f} % | {'yes' if met else 'NO'} |")
        details.append(f"\n## {scope.name}\n")
        if not_run:
            details.append(f"{len(not_run)} mutants were not run (interrupted?): rerun `make mutation`.\n")
        for title, group in (("Survivors (holes in the tests)", survivors), ("Reached by no test", no_tests)):
            if group:
                details.append(f"### {title}\n")
                details += [f"- `{readable(n)}` (`{n.rsplit('__', 1)[1]}`): `{r}` -> `{a}`" for n, r, a, _, _ in group]
                details.append("")
        if equivalent:
            details.append("### Equivalent (cannot be told from the right code)\n")
            details += [f"- `{readable(n)}`: `{r}` -> `{a}`: {why}" for n, r, a, why, _ in equivalent]
            details.append("")
    if len(scopes) == len(SCOPES) and equivalents.unused():
        details.append("\n## Equivalent entries no survivor matched (stale: delete them)\n")
        details += [f"- `{f}`: `{r}` -> `{a}`" for f, r, a in equivalents.unused()]
    lines += ["", "| module | mutants | killed | equivalent | score |", "|---|---|---|---|---|"]
    for module, (total, killed, equivalent) in sorted(per_module.items()):
        score = killed / (total - equivalent) if total > equivalent else 1.0
        lines.append(f"| `{module}` | {total} | {killed} | {equivalent} | {100 * score:.1f} % |")
    return "\n".join(lines + details) + "\n", summary, all_met


def _mutmut_version() -> str:
    from importlib.metadata import version

    return version("mutmut")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "mutants" / "report.md",
                        help="markdown report (a JSON summary is written beside it); default mutants/report.md")
    parser.add_argument("--scope", action="append", choices=[s.name for s in SCOPES],
                        help="only this scope (repeatable); default all")
    parser.add_argument("--max-children", type=int, default=2, help="mutants run at once (default 2: the cores)")
    parser.add_argument("--report-only", action="store_true", help="rewrite the report from the last run")
    parser.add_argument("--keep", action="store_true",
                        help="reuse mutants/ from the last run (faster; mutmut may keep stale test mappings)")
    args = parser.parse_args(argv)
    try:
        import mutmut  # noqa: F401
    except ImportError:
        print("mutation: mutmut is not installed; `make mutation` installs it (pip install -e '.[mutation]')",
              file=sys.stderr)
        return 2
    if args.out.exists() and args.out.is_dir():
        print(f"mutation: --out {args.out} is a directory; give a file name", file=sys.stderr)
        return 2
    scopes = [s for s in SCOPES if not args.scope or s.name in args.scope]
    start = time.monotonic()
    if not args.report_only:
        if not args.keep:
            # mutmut keeps its test -> function map across runs when only tests changed, so new
            # tests may never run against old mutants: start from a clean copy.
            shutil.rmtree(ROOT / "mutants", ignore_errors=True)
        run_mutmut([p for s in scopes for p in s.patterns], args.max_children)
        (ROOT / "mutants" / "run-seconds.txt").write_text(f"{time.monotonic() - start:.0f}\n")
    try:  # the duration of the run the report is about (also for --report-only)
        seconds = float((ROOT / "mutants" / "run-seconds.txt").read_text())
    except (OSError, ValueError):
        seconds = 0.0
    os.chdir(ROOT)
    codes = results()
    if not codes:
        print("mutation: no results under mutants/; run without --report-only first", file=sys.stderr)
        return 2
    text, summary, all_met = report(scopes, codes, Equivalents.load(EQUIVALENT_DIR), seconds)
    from motionmesh.atomic_file import write_atomic

    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(args.out, text.encode("utf-8"))
    write_atomic(args.out.with_suffix(".json"), (json.dumps(summary, indent=2) + "\n").encode("utf-8"))
    for name, s in summary.items():
        print(f"{name:40s} {100 * s['score']:5.1f} % (goal {100 * s['goal']:.0f} %)  killed {s['killed']}/"
              f"{s['mutants'] - s['equivalent']}, equivalent {s['equivalent']}")
    print(f"report: {args.out}")
    return 0 if all_met else 1


if __name__ == "__main__":
    sys.exit(main())
