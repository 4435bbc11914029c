"""The command line never loses work: arguments checked by the parser, output places checked
before the work starts, system errors as one line with a non-zero exit, never a traceback."""

import subprocess
import sys
from pathlib import Path

import pytest

from pathcorr import __version__
from pathcorr.cli import main

READ_ONLY = Path("/sys")  # refuses new files even to root (permission bits do not stop root)


def fails_fast(capsys, argv: list[str], code: int = 1) -> str:
    """Run ``pathcorr argv``; assert the exit code and that no work was printed; the stderr."""
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    out, err = capsys.readouterr()
    assert rc == code, (rc, out, err)
    assert "Traceback" not in err and out == "", (out, err)
    lines = err.strip().splitlines()
    # one line; argparse puts its usage lines before it
    assert len([line for line in lines if "error:" in line]) == 1 and "error:" in lines[-1], err
    return err


@pytest.mark.parametrize("argv, message", [
    (["run", "--seed", "-1"], "argument --seed: expected an integer in 0..9223372036854775807, got -1"),
    (["run", "--seed", "x"], "argument --seed: expected an integer, got 'x'"),
    (["serve", "--port", "99999"], "argument --port: expected an integer in 0..65535, got 99999"),
    (["recompute", "a.zarr", "--workers", "0"], "argument --workers: expected an integer in 1..64, got 0"),
    (["robot-sim", "--robot", "meas", "--wait", "-2"],
     "argument --wait: expected a finite number of seconds"),
])
def test_arguments_are_range_checked_by_the_parser(capsys, argv, message):
    assert message in fails_fast(capsys, argv, code=2)


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.strip() == f"pathcorr {__version__}"


@pytest.mark.parametrize("option, path, message", [
    ("--json", "/no/such/dir/x.json", "--json /no/such/dir/x.json: cannot write: the folder /no/such/dir "
                                      "does not exist"),
    ("--json", str(READ_ONLY / "x.json"), f"--json {READ_ONLY}/x.json: cannot write in {READ_ONLY}"),
    ("--json", "/tmp", "--json /tmp: is a folder; give a file name"),
    ("--archive", str(READ_ONLY / "a.zarr"), f"--archive {READ_ONLY}/a.zarr: cannot write in {READ_ONLY}"),
])
def test_run_checks_its_output_places_before_the_job(capsys, option, path, message):
    err = fails_fast(capsys, ["run", option, path])
    assert err.startswith("pathcorr: error: ") and message in err, err


def test_an_archive_under_a_file_is_refused_before_the_job(capsys, tmp_path):
    (tmp_path / "file").write_text("x")
    err = fails_fast(capsys, ["run", "--archive", str(tmp_path / "file" / "a.zarr")])
    assert f"{tmp_path / 'file'} is a file, not a folder" in err


def test_the_default_archive_in_a_read_only_working_directory_says_cannot_write(capsys, monkeypatch):
    monkeypatch.chdir(READ_ONLY)
    err = fails_fast(capsys, ["run"])
    assert "cannot write in /sys" in err and "--no-archive" in err and "unreadable" not in err


def test_a_study_checks_its_folder_before_computing(capsys):
    err = fails_fast(capsys, ["study", "density", "--quick", "--out", str(READ_ONLY / "d")])
    assert f"--out {READ_ONLY}/d: cannot write in {READ_ONLY}" in err


def test_a_closed_pipe_is_one_line_and_no_traceback():
    # ``| true`` closes the pipe before pathcorr (a second to import) writes: always a broken pipe
    proc = subprocess.run(["bash", "-c", f"{sys.executable} -m pathcorr.cli cell show | true; "
                           "echo ${PIPESTATUS[0]}"], capture_output=True, text=True, timeout=120, check=True)
    assert proc.stdout.strip() == "141"
    assert proc.stderr.strip() == "pathcorr: output closed early (broken pipe)", proc.stderr
