"""The user's guide docs/identification.md names only commands, options, files and sections that exist.

Every ``tjff-ocp ...`` and ``python3 -m ...`` command line of the guide (in code blocks and inline code) is
checked against the real argparse parsers, without running anything heavy: the subcommand must exist, every
``--option`` must be one of its options (after a bare ``--`` the blind runner passes the rest to ``identify``, so
those are checked against ``identify``), and a command without placeholders (the quick start) must parse
completely, values included. The files the guide says ``identify`` writes must be the ones it writes
(:data:`tjff_ocp.outdir.OUTPUT_NAMES`), the repository paths it names must exist, and every section it points to
(``see "..."``) must be a heading.
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

from tjff_ocp.cli import build_parser
from tjff_ocp.outdir import OUTPUT_NAMES

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "identification.md"

#: ``python3 -m MODULE`` programs the guide may name, besides the ``tjff-ocp`` command line itself.
BENCH_MODULES = ("benchmarks.blind.run", "benchmarks.blind.coverage", "benchmarks.discovery_on_truth",
                 "benchmarks.bench_ident", "benchmarks.bench_coverage", "benchmarks.blind.real_files")


#: Run in a child process from the project root (where ``benchmarks`` is the top-level folder, not
#: ``tests/benchmarks``): capture the parser each program builds at its first parse (nothing else runs), then
#: report its options and whether each given argument list parses.
_CHILD = r"""
import argparse, importlib, inspect, json, runpy, sys
class Captured(Exception):
    pass
def grab(self, *args, **kwargs):
    raise Captured(self)
orig = argparse.ArgumentParser.parse_args, argparse.ArgumentParser.parse_known_args
jobs, out = json.loads(sys.argv[1]), {}
for module, argvs in jobs.items():
    argparse.ArgumentParser.parse_args = argparse.ArgumentParser.parse_known_args = grab
    parser = None
    try:
        mod = importlib.import_module(module)
        if "argv" in inspect.signature(getattr(mod, "main", lambda: None)).parameters:
            mod.main([])
        else:
            runpy.run_module(module, run_name="__main__")
    except Captured as cap:
        parser = cap.args[0]
    argparse.ArgumentParser.parse_args, argparse.ArgumentParser.parse_known_args = orig
    if parser is None:
        out[module] = None
        continue
    rcs = []
    for argv in argvs:
        try:
            parser.parse_args(argv)
            rcs.append(0)
        except SystemExit as exc:
            rcs.append(exc.code)
    out[module] = {"options": sorted(s for a in parser._actions for s in a.option_strings), "parse": rcs}
print(json.dumps(out))
"""


@functools.lru_cache(maxsize=None)
def _bench_parsers_cached(key: str) -> dict[str, dict]:
    return _bench_parsers(json.loads(key))


def _bench_parsers(argvs: dict[str, list[list[str]]]) -> dict[str, dict]:
    """Per benchmark program: its options and the exit code of parsing each of ``argvs[module]``."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-c", _CHILD, json.dumps({m: argvs.get(m, []) for m in BENCH_MODULES})],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    missing = [m for m in BENCH_MODULES if not got.get(m)]
    assert not missing, f"no argument parser built by {missing}"
    return got


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {s for a in parser._actions for s in a.option_strings}


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    raise AssertionError("tjff-ocp has no subcommands")


def _command_lines(text: str) -> list[tuple[int, str, str]]:
    """(line number, command, where: ``quick`` start, code ``block`` or ``inline`` code) of every command
    line of the guide."""
    found: list[tuple[int, str, str]] = []
    lines = text.splitlines()
    in_code, lang, section, pending, start = False, "", "", "", 0
    for no, line in enumerate(lines, 1):
        if line.startswith("## "):
            section = line[3:].strip()
        if line.startswith("```"):
            in_code, lang = (not in_code), line[3:].strip()
            continue
        quick = "quick" if section == "Quick start" else "block"
        if in_code and lang in ("", "bash", "sh"):
            body = line.split(" #", 1)[0].rstrip() if not line.lstrip().startswith("#") else ""
            if pending:
                pending += " " + body.rstrip("\\").strip()
                if not body.endswith("\\"):
                    found.append((start, pending, quick))
                    pending = ""
                continue
            if body.startswith(("tjff-ocp ", "python3 -m ")):
                if body.endswith("\\"):
                    pending, start = body.rstrip("\\").strip(), no
                else:
                    found.append((no, body.strip(), quick))
        elif not in_code:
            for span in re.findall(r"`([^`]+)`", line):
                if span.startswith(("tjff-ocp ", "python3 -m ")):
                    found.append((no, span, "inline"))
    return found


_PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_]*([.,][A-Za-z0-9_.,]*)?$|\.\.\.")


def _tokens(command: str) -> list[str]:
    """The command's tokens without the optional-part brackets of a synopsis (``[--force]``)."""
    toks = shlex.split(command)
    return [t.strip("[]") for t in toks if t.strip("[]")]


def _is_literal(args: list[str]) -> bool:
    return not any(_PLACEHOLDER.search(t) for t in args)


def _guide_bench_argv() -> dict[str, list[list[str]]]:
    """The literal argument lists of the guide's benchmark commands, per program (parsed in the child)."""
    argv: dict[str, list[list[str]]] = {}
    for _, cmd, where in _command_lines(GUIDE.read_text()):
        toks = _tokens(cmd)
        if where != "inline" and toks[:2] == ["python3", "-m"] and toks[2] in BENCH_MODULES and "--" not in toks and _is_literal(toks[3:]):
            argv.setdefault(toks[2], []).append(toks[3:])
    return argv


def test_every_command_line_names_existing_subcommands_and_options():
    text = GUIDE.read_text()
    subs = _subparsers(build_parser())
    commands = _command_lines(text)
    checked_options, parsed_fully, problems = 0, 0, []
    jobs: list[tuple[int, str, str, str, list[str]]] = []
    for no, cmd, where in commands:
        toks = _tokens(cmd)
        if toks[0] == "tjff-ocp":
            prog, rest = "tjff-ocp", toks[1:]
        elif toks[:3] == ["python3", "-m", "tjff_ocp.cli"]:
            prog, rest = "tjff-ocp", toks[3:]
        else:
            prog, rest = toks[2], toks[3:]
        if prog != "tjff-ocp" and prog not in BENCH_MODULES:
            problems.append(f"line {no}: {cmd!r}: program {prog} is not one the guide may name ({BENCH_MODULES})")
            continue
        if prog == "tjff-ocp" and (not rest or rest[0] not in subs):
            problems.append(f"line {no}: {cmd!r}: no subcommand {rest[:1]} (have {sorted(subs)})")
            continue
        jobs.append((no, cmd, where, prog, rest))
    bench_argv = _guide_bench_argv()
    bench = _bench_parsers_cached(json.dumps(bench_argv, sort_keys=True))
    bench_next = {m: iter(v["parse"]) for m, v in bench.items()}
    for no, cmd, where, prog, rest in jobs:
        if prog == "tjff-ocp":
            parser, args, opts = subs[rest[0]], rest[1:], _options(subs[rest[0]])
        else:
            parser, args, opts = None, rest, set(bench[prog]["options"])
        after_dashdash = False
        for t in args:
            if t == "--":
                opts, after_dashdash = _options(subs["identify"]), True   # the runner passes these to identify
                continue
            if t.startswith("--"):
                name = t.split("=", 1)[0]
                checked_options += 1
                if name not in opts:
                    problems.append(f"line {no}: {cmd!r}: {name} is not an option of {prog} "
                                    f"{rest[0] if prog == 'tjff-ocp' else ''}".rstrip())
        if where != "inline" and not after_dashdash and _is_literal(args):
            if parser is not None:
                try:
                    parser.parse_args(args)      # values, choices and required options too
                    rc = 0
                except SystemExit as exc:
                    rc = exc.code
            else:
                rc = next(bench_next[prog])
            parsed_fully += rc == 0
            if rc != 0:
                problems.append(f"line {no}: {cmd!r}: does not parse (exit {rc})")
        elif where == "quick":
            problems.append(f"line {no}: {cmd!r}: a quick-start command must be literal (no placeholders)")
    assert not problems, "\n".join(problems)
    # the quick start's five, the identify/evaluate synopses, the blind runner's and coverage commands, ...
    assert len(commands) >= 15, len(commands)
    assert checked_options >= 40, checked_options
    assert parsed_fully >= 8, parsed_fully
    assert sum(1 for _, _, w in commands if w == "quick") == 5


def test_every_option_the_guide_names_exists():
    """Inline ``--option`` mentions (tables, prose) are options of identify, evaluate, synth, inspect,
    fit-thruster or the benchmarks; the options table of "Running it" lists exactly the options of identify."""
    text = GUIDE.read_text()
    subs = _subparsers(build_parser())
    known = set().union(*(_options(subs[c]) for c in ("identify", "evaluate", "synth", "inspect", "fit-thruster")),
                        *(set(v["options"]) for v in _bench_parsers_cached(json.dumps(_guide_bench_argv(), sort_keys=True)).values()))
    named = set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", text))
    assert len(named) >= 30, sorted(named)
    assert not sorted(named - known), sorted(named - known)
    table = text.split("### Options", 1)[1].split("\n### ", 1)[0]
    in_table = set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", table))
    ident = _options(subs["identify"])
    assert not sorted(in_table - ident), sorted(in_table - ident)
    assert not sorted(ident - in_table - {"-h", "--help"}), sorted(ident - in_table - {"-h", "--help"})


def test_the_files_identify_writes_are_the_ones_the_guide_lists():
    text = GUIDE.read_text()
    table = text.split("### What it writes", 1)[1].split("\n### ", 1)[0]
    listed = set(re.findall(r"^\| `([^`]+)`(?:, `([^`]+)`)?", table, flags=re.M))
    names = {n for pair in listed for n in pair if n}
    assert names == set(OUTPUT_NAMES["identify"]), (sorted(names), OUTPUT_NAMES["identify"])
    ev = text.split("### Evaluating a vehicle file on other data", 1)[1].split("\n## ", 1)[0]
    for name in OUTPUT_NAMES["evaluate"]:
        assert f"`{name}`" in ev, name


def test_paths_and_section_references_exist():
    text = GUIDE.read_text()
    flat = " ".join(text.split())
    paths = set(re.findall(r"`((?:docs|benchmarks|tests|tjff_ocp|problems)/[\w./-]+?)`", text))
    paths |= set(re.findall(r"(?<![\w/])((?:docs|benchmarks|tests|problems)/[\w/-]+\.(?:md|py|yaml))", text))
    missing = sorted(p for p in paths if not (ROOT / p.split("::")[0]).exists())
    assert len(paths) >= 10, sorted(paths)
    assert not missing, missing
    # result files named without their folder live in benchmarks/results/blind/
    results = ROOT / "benchmarks" / "results" / "blind"
    bare = set(re.findall(r"`([\w.-]+_(?:s12\w+|seed\d+|18dec\w*|01071b9|ids[\d_]+)\.md)`", text))
    assert len(bare) >= 8, sorted(bare)
    assert not sorted(b for b in bare if not (results / b).exists()), sorted(b for b in bare if not (results / b).exists())
    headings = [h.replace('"', "").strip() for h in re.findall(r"^#{2,4} (.+)$", text, flags=re.M)]
    refs = re.findall(r'(?:see|in|of) "([A-Z][^"]{2,60})"', flat)
    assert len(refs) >= 6, refs
    bad = [r for r in refs if not any(h.startswith(r) for h in headings)]
    assert not bad, (bad, headings)
    assert "Identification speed" in (ROOT / "BENCHMARKS.md").read_text()
