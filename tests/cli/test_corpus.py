"""The checked-in fuzz corpus (tests/cli/corpus/cases.yaml), run in-process through the CLI.

Each case asserts its exit code, that the error on stderr is one line (the last; at most progress
lines such as ``fit-thruster: reading FILE`` come before it), that the line names the file,
key or option (without depending on the wording), that nothing listed in ``forbid`` leaks (the
contents of ``/etc/passwd``), and that the user's own files are untouched.
"""
from __future__ import annotations

import pytest

from cli_corpus import REAL, judge, load_cases, one_error_line, prepare, user_files_intact
from tjff_ocp.cli import main

CASES = load_cases()


@pytest.mark.parametrize("case", CASES, ids=[c["id"] for c in CASES])
def test_corpus_case(case, tmp_path, capsys, monkeypatch):
    if case.get("needs_real") and not REAL.is_dir():
        pytest.skip("../shared/real is not available")
    argv = prepare(case, tmp_path)
    monkeypatch.chdir(tmp_path)
    code = main(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert code == case["exit"], f"exit {code}, stderr: {err[-2000:]}"
    # the error is one line, the last; lines before it may only be progress ("reading FILE")
    assert lines and one_error_line(lines), f"the error is not one line: {err[-2000:]}"
    line = lines[-1]
    assert line.startswith(f"tjff-ocp {argv[0]}: error: ") or argv[0] not in ("simulate", "solve"), line
    for name in case.get("names", []):
        assert name.lower() in line.lower(), f"{name!r} not named in: {line}"
    for text in case.get("forbid", []):
        assert text not in err, f"leaked {text!r}: {line}"
    assert "Traceback" not in err and "internal error" not in err
    assert user_files_intact(case, tmp_path)
    assert judge(case, code, err, tmp_path) == "one-line error naming file/key"


def test_corpus_covers_every_command_and_kind():
    commands = {c["argv"][0] for c in CASES}
    assert {"simulate", "solve", "linearize", "identify", "evaluate", "synth", "fit-thruster"} <= commands
    kinds = {c["kind"] for c in CASES}
    assert {"yaml", "set", "vehicle", "data", "bench", "synth", "out", "warm", "simulate"} <= kinds
    assert len(CASES) >= 80
