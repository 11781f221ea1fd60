"""The one error path of ``tjff-ocp``: help, version, exit codes, the last-resort handler, Ctrl-C,
the wall-clock budget and the output-folder guard."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tjff_ocp import cli
from tjff_ocp.cli import EXAMPLES, build_parser, main
from tjff_ocp.outdir import OUTPUT_NAMES

ROOT = Path(__file__).resolve().parents[2]
COMMANDS = ("simulate", "solve", "linearize", "identify", "evaluate", "synth", "fit-thruster")
ENV = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")


@pytest.mark.parametrize("command", COMMANDS)
def test_every_help_names_format_units_and_an_example(command, capsys):
    assert main([command, "--help"]) == 0
    text = capsys.readouterr().out
    assert "example:" in text and f"tjff-ocp {command} " in text.split("example:")[1]
    assert "--time-budget" in text
    assert "%%" not in text
    assert any(u in text for u in ("[s]", "[rad/s]", "[m]", "[Hz]", "rad/s", " s)"))  # units named
    if command != "fit-thruster" and command != "synth":
        assert "--force" in text


def test_synth_help_lists_its_effects_and_they_match_the_simulator(capsys):
    from tjff_ocp.ident.cli import SYNTH_EFFECTS
    from tjff_ocp.ident.synth import EFFECTS

    assert tuple(EFFECTS) == SYNTH_EFFECTS
    main(["synth", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert all(e in text for e in EFFECTS)


def test_examples_cover_every_command():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(COMMANDS) <= set(sub.choices) and set(COMMANDS) <= set(EXAMPLES)


def test_each_command_is_registered_by_its_own_module():
    """``main`` registers only the module of the command it runs: the map must name every command,
    and each module's parser must take the same arguments as the full one."""
    full = next(a for a in build_parser()._actions if a.dest == "command").choices
    assert set(full) == set(cli.COMMAND_MODULES)
    for name in full:
        one = next(a for a in build_parser(name)._actions if a.dest == "command").choices
        assert name in one and len(one) <= 5  # simulate (defined in cli.py) + the module's own
        assert sorted(one[name]._option_string_actions) == sorted(full[name]._option_string_actions)
        assert one[name].epilog == full[name].epilog


def test_solve_imports_only_its_own_command_module():
    code = ("import sys\nfrom tjff_ocp import cli\ncli.build_parser('solve')\n"
            "print(sorted(m for m in ('tjff_ocp.ident.cli', 'tjff_ocp.control.cli', 'tjff_ocp.thruster.cli', "
            "'tjff_ocp.study.cli', 'importlib.metadata', 'scipy', 'matplotlib') if m in sys.modules))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"


def test_console_exit_keeps_exit_code_and_output(tmp_path):
    """``python3 -m tjff_ocp.cli`` ends through console_main (exit handlers, then os._exit): the exit
    code and the last line still arrive."""
    p = subprocess.run([sys.executable, "-m", "tjff_ocp.cli", "solve", str(tmp_path / "none.yaml"), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, env=ENV, timeout=120)
    assert p.returncode == 2
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tjff-ocp solve: error:") and "none.yaml" in err[0]
    p = subprocess.run([sys.executable, "-m", "tjff_ocp.cli", "--version"], capture_output=True, text=True, env=ENV,
                       timeout=120)
    assert p.returncode == 0 and p.stdout.startswith("tjff-ocp ")


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("tjff-ocp ")


def test_help_imports_no_solver():
    code = ("import sys, contextlib, io\nfrom tjff_ocp.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    for c in ('--help', 'solve --help', 'linearize --help', 'identify --help', 'fit-thruster --help'):\n"
            "        assert main(c.split()) == 0\n"
            "print(sorted(m for m in ('casadi', 'scipy', 'control', 'matplotlib') if m in sys.modules))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"


def test_argument_errors_are_one_line(capsys):
    assert main(["synth", "--out", "x.csv", "--duration", "abc"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tjff-ocp synth: error:") and "--duration" in err[0]
    assert main(["no-such-command"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_unexpected_error_is_one_line_with_a_saved_traceback(monkeypatch, capsys, tmp_path):
    def boom(args):  # type: ignore[no-untyped-def]
        raise ZeroDivisionError("a bug")

    parser = build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda *only: parser)
    sub = next(a for a in parser._actions if a.dest == "command")
    sub.choices["simulate"].set_defaults(func=boom)
    out = tmp_path / "o"
    out.mkdir()
    assert main(["simulate", "x.yaml", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error: ZeroDivisionError: a bug" in err[0]
    log = Path(err[0].split("traceback saved in ")[1].split(" (please")[0])
    assert log.parent == out and "Traceback" in log.read_text() and "boom" in log.read_text()


def test_error_types_give_their_exit_codes(monkeypatch, capsys):
    from tjff_ocp.errors import SimulationError, SpecError

    parser = build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda *only: parser)
    sub = next(a for a in parser._actions if a.dest == "command").choices["simulate"]
    for exc, code in ((SpecError("f.yaml", "bad", key="k", line=3), 2), (SimulationError("diverged"), 1),
                      (KeyboardInterrupt(), 130)):
        def raise_it(args, exc=exc):  # type: ignore[no-untyped-def]
            raise exc
        sub.set_defaults(func=raise_it)
        assert main(["simulate", "x.yaml", "--out", "o"]) == code
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1
    assert err[0] == "tjff-ocp simulate: interrupted"


def test_time_budget_stops_a_run_with_one_line(tmp_path):
    # in a subprocess: the budget may stop the run in the middle of an import
    spec = ROOT / "problems" / "simulate_float.yaml"
    p = subprocess.run([sys.executable, "-m", "tjff_ocp.cli", "simulate", str(spec), "--out", str(tmp_path / "o"),
                        "--time-budget", "0.3"], capture_output=True, text=True, env=ENV, timeout=120)
    assert p.returncode == 1, p.stderr
    err = [ln for ln in p.stderr.strip().splitlines() if ln]
    assert "--time-budget" in err[-1] and "0.3 s" in err[-1] and "Traceback" not in p.stderr


def test_ctrl_c_during_start_up_says_interrupted(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "tjff_ocp.cli", "simulate", str(ROOT / "problems" / "simulate_float.yaml"),
                          "--out", str(tmp_path / "o")], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                         env=ENV)
    time.sleep(1.5)  # importing the model and the solvers
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    # 130 from main(); -2 (killed by SIGINT, shown as 130 by a shell) was seen once under heavy load
    # after the message, when the interrupt landed in an extension module's import
    assert p.returncode in (130, -signal.SIGINT), err
    lines = [ln for ln in err.strip().splitlines() if ln]
    # two honest endings: the interrupt stopped the start-up ("...: interrupted"), or, on a fast
    # machine, it landed inside a CasADi evaluation that swallows it and the run went on to its end
    # ("...: interrupted (Ctrl-C; the run went on to its end, its files are written)")
    assert "Traceback" not in err
    head, _, tail = lines[-1].partition(": interrupted")
    assert head in ("tjff-ocp", "tjff-ocp simulate"), lines[-1]
    assert tail in ("", " (Ctrl-C; the run went on to its end, its files are written)"), lines[-1]
    if tail:  # the progress view ran before the message
        assert (tmp_path / "o" / "summary.json").exists()
    else:
        assert len(lines) <= 2


def test_force_replaces_and_the_outputs_are_the_stated_ones(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    (out / "notes.txt").write_text("mine")
    spec = ROOT / "problems" / "simulate_float.yaml"
    assert main(["simulate", str(spec), "--out", str(out)]) == 2
    assert (out / "summary.json").read_text() == "{}"
    assert main(["simulate", str(spec), "--out", str(out), "--force"]) == 0
    assert json.loads((out / "summary.json").read_text())["status"] == "success"
    assert (out / "notes.txt").read_text() == "mine"
    written = {p.name for p in out.iterdir()} - {"notes.txt"}
    assert written == set(OUTPUT_NAMES["simulate"])


@pytest.mark.slow
def test_ctrl_c_during_a_solve_keeps_the_iterate_and_says_interrupted(tmp_path):
    out = tmp_path / "o"
    p = subprocess.Popen([sys.executable, "-m", "tjff_ocp.cli", "solve", str(ROOT / "problems" / "water_exit.yaml"),
                          "--out", str(out)], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=ENV)
    deadline = time.time() + 300
    log = ""
    while time.time() < deadline:  # wait for IPOPT's first iterations on stdout
        line = p.stdout.readline()
        log += line
        if line.lstrip().startswith("5 ") or "iter    objective" in log and log.count("\n") > 20:
            break
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("tjff-ocp solve: interrupted") and "Traceback" not in err
    assert "NonIpopt_Exception_Thrown" not in err.strip().splitlines()[-1]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["interrupted"] is True
    assert (out / "solution.npz").stat().st_size > 1000


@pytest.mark.slow
def test_solve_time_budget_is_ipopts_wall_time_and_keeps_the_best_iterate(tmp_path, capsys):
    out = tmp_path / "o"
    code = main(["solve", str(ROOT / "problems" / "water_exit.yaml"), "--out", str(out), "--quiet",
                 "--time-budget", "1", "--set", "transcription.refine=false"])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] != "success" and "WallTime" in summary["ipopt_status"]
    assert (out / "solution.npz").is_file()
