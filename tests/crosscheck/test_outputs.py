"""Output sets, Ctrl-C and output locations: written whole or not at all, checked first.

Each test reproduces one class of defect (the docstring says what happened before the fix).
Interrupts are real SIGINTs delivered to the process running ``crosscheck.cli.main``, at a
chosen point of the run (a patched stage sends it), so the tests are exact and fast.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

import crosscheck.figures as figs
import native_model.study as study
from crosscheck.cli import main
from crosscheck.outputs import MARKER, OutputSet
from native_model.errors import InputError, NumericalError

SIM = ("simulate", "--cycles", "1", "--subintervals", "60", "--control", "off")


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def last_line(err: str) -> str:
    """The last line on stderr (a progress bar may come before it); no traceback anywhere."""
    assert "Traceback" not in err, err
    return err.strip().splitlines()[-1]


def leftovers(folder):
    """Temporary siblings a run may leave (the lock file is meant to stay)."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".") and not p.name.endswith(".lock"))


def sigint_then(action):
    """A stand-in stage that delivers a real SIGINT to this process, then does `action`."""
    def stage(*args, **kwargs):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)  # the handler runs here
        except KeyboardInterrupt:
            return action()
        raise AssertionError("SIGINT was not delivered")
    return stage


@pytest.fixture
def previous_run(tmp_path, capsys):
    """A finished ``simulate --out DIR`` and a copy of its files' contents."""
    out = tmp_path / "sim"
    code, _, err = run_cli(capsys, *SIM, "--out", out)
    assert code == 0, err
    return out, {p.name: p.read_bytes() for p in out.iterdir()}


def test_an_interrupted_run_leaves_the_previous_output_set_whole(previous_run, capsys, monkeypatch):
    """Before: a Ctrl-C during ``simulate --out DIR`` could leave a new results.json beside the
    previous run's figures. Interrupted after results.json and timeseries.npz of the new set
    are written (at the first figure), DIR still holds exactly the previous set."""
    out, before = previous_run
    monkeypatch.setattr(figs, "fig3_response", sigint_then(lambda: None))
    code, _, err = run_cli(capsys, *SIM, "--control", "on", "--out", out)
    assert code == 130 and last_line(err) == "flexlink simulate: interrupted"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert leftovers(out.parent) == []


def test_a_finished_run_replaces_the_whole_set(previous_run, capsys):
    """No file of the previous set survives beside the new one (here: fig4 of a controlled run)."""
    out, before = previous_run
    code, _, err = run_cli(capsys, *SIM, "--control", "both", "--out", out)
    assert code == 0, err
    assert "fig4_voltages.png" in {p.name for p in out.iterdir()}
    code, _, err = run_cli(capsys, *SIM, "--out", out)
    assert code == 0, err
    assert {p.name for p in out.iterdir()} == set(before) and (out / MARKER).is_file()
    assert leftovers(out.parent) == []


def test_a_concurrent_writer_of_the_same_folder_is_refused(tmp_path, capsys):
    """Before: two concurrent runs into one DIR mixed their files."""
    with OutputSet(tmp_path / "sim"):
        code, _, err = run_cli(capsys, *SIM, "--out", tmp_path / "sim")
    assert code == 2 and "being written by another run" in err and err.count("\n") == 1
    with OutputSet(tmp_path / "sim"):  # the lock went with the first set
        pass


def test_a_folder_of_other_files_is_not_replaced(tmp_path, capsys):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("x")
    code, _, err = run_cli(capsys, *SIM, "--out", tmp_path / "mine")
    assert code == 2 and "did not write" in err
    assert (tmp_path / "mine" / "thesis.tex").read_text() == "x"


def test_export_reference_into_a_folder_leaves_no_orphan_archive(tmp_path, capsys):
    """Before: ``export-reference --out X`` with X a folder wrote X's .npz, then crashed."""
    (tmp_path / "b.json").mkdir()
    code, _, err = run_cli(capsys, "export-reference", "--out", tmp_path / "b.json")
    assert code == 2 and "--out" in err and "is a folder" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.json"]


@pytest.mark.parametrize("swallow", ["as a solver error", "silently"])
def test_ctrl_c_swallowed_by_a_library_still_stops_with_130(tmp_path, capsys, monkeypatch, swallow):
    """Before: in ``crosscheck`` a Ctrl-C during an Exudyn solve was reported as a numerical
    failure (exit 3; Exudyn turns an exception in a Python callback into its own error), and
    later in the run it was ignored (the run went on and exited 0). The stand-in stage does
    what Exudyn does: it catches the KeyboardInterrupt and raises a solver error, or goes on."""
    real = study.run_study

    def swallowed(cfg):
        if swallow == "silently":
            return real(cfg, "off", 1, 60)
        raise NumericalError("Exudyn time integration failed at t = 0.01 s of 0.45 s")

    monkeypatch.setattr(study, "run_study", lambda cfg, *a, **k: sigint_then(lambda: swallowed(cfg))())
    code, _, err = run_cli(capsys, *SIM, "--out", tmp_path / "sim")
    assert code == 130 and last_line(err) == "flexlink simulate: interrupted"
    assert not (tmp_path / "sim").exists() and leftovers(tmp_path) == []


def test_ctrl_c_during_a_real_run_exits_130_with_one_line(tmp_path):
    """Before: Ctrl-C in ``simulate`` printed a KeyboardInterrupt traceback. A real SIGINT, sent
    once the run is computing (its temporary output folder exists)."""
    proc = subprocess.Popen([sys.executable, "-m", "crosscheck.cli", "simulate", "--cycles", "3",
                             "--out", str(tmp_path / "sim"), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not any(p.name.startswith(".sim.new-") for p in tmp_path.iterdir()):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "flexlink simulate: interrupted" and "Traceback" not in err
    assert out == "" and sorted(p.name for p in tmp_path.iterdir()) == [".sim.lock"]


@pytest.mark.parametrize("kind", ["existing file", "unwritable location", "inside a file"])
def test_a_bad_out_path_is_refused_before_computing(tmp_path, capsys, monkeypatch, kind):
    """Before: an existing file, a read-only location and /sys each gave a traceback (exit 1),
    and ``crosscheck --quick --out FILE`` computed for 29 s first. Nothing may be computed."""
    (tmp_path / "f").write_text("x")
    out = {"existing file": tmp_path / "f", "unwritable location": "/proc/flexlink-out",
           "inside a file": tmp_path / "f" / "sub"}[kind]

    def no_computing(*args, **kwargs):
        raise AssertionError("computed before checking --out")
    import crosscheck.run as run

    monkeypatch.setattr(run, "run_crosscheck", no_computing)
    monkeypatch.setattr(study, "run_study", no_computing)
    for argv in (("crosscheck", "--quick"), SIM):
        code, _, err = run_cli(capsys, *argv, "--out", out)
        assert code == 2 and err.count("\n") == 1 and "--out: " in err, err
    assert (tmp_path / "f").read_text() == "x"


@pytest.mark.parametrize("stdout", ["closed", "/dev/full"])
def test_an_unwritable_stdout_is_one_line(stdout):
    """Before: a closed stdout or /dev/full gave a traceback."""
    cmd = [sys.executable, "-m", "crosscheck.cli", "kinematics", "--angles", "0", "--json"]
    if stdout == "closed":
        r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                           preexec_fn=lambda: os.close(1))
    else:
        with open("/dev/full", "w") as full:
            r = subprocess.run(cmd, stdout=full, stderr=subprocess.PIPE, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "cannot write the output" in r.stderr


def test_output_set_rejects_a_file_target(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match="not a folder") as exc:
        OutputSet(tmp_path / "f")
    assert exc.value.parameter == "out"


def test_ctrl_c_while_the_command_starts_is_one_line(tmp_path):
    """Before: a Ctrl-C while the libraries were still being imported (seconds on a loaded
    machine) gave a KeyboardInterrupt traceback. The SIGINT arrives while the parser imports
    the commands' modules."""
    code = ("import os, signal, sys, time\n"
            "import crosscheck.cli as cli\n"
            "real = cli.build_parser\n"
            "def build_parser():\n"
            "    os.kill(os.getpid(), signal.SIGINT)\n"
            "    time.sleep(1)\n"
            "    return real()\n"
            "cli.build_parser = build_parser\n"
            "sys.exit(cli.main(sys.argv[1:]))\n")
    r = subprocess.run([sys.executable, "-c", code, "simulate", "--out", str(tmp_path / "sim")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 130, r.stderr
    assert r.stderr == "flexlink: interrupted\n"
    assert not (tmp_path / "sim").exists()
