"""A missing `lmp` gives LammpsNotFound with the fix, from the library and from the CLI."""

from __future__ import annotations


import pytest

from cntqc_calib import lammps
from cntqc_calib.__main__ import main
from cntqc_calib.lammps import LammpsNotFound, find_lmp


@pytest.fixture
def no_lmp(tmp_path, monkeypatch):
    monkeypatch.setenv("CNTQC_LMP", str(tmp_path / "nowhere" / "lmp"))
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setattr(lammps.os.sys, "executable", str(tmp_path / "python"))


def test_find_lmp_raises_with_the_fix(no_lmp):
    with pytest.raises(LammpsNotFound, match=r"make venv.*CNTQC_LMP"):
        find_lmp()


def test_cli_reports_missing_lmp(no_lmp, tmp_path, capsys):
    rc = main(["run", "--bridges", "sp3", "--records-dir", str(tmp_path / "records")])
    err = capsys.readouterr().err
    assert rc == 1
    assert "error: LAMMPS executable `lmp` not found" in err and "make venv" in err
    assert not (tmp_path / "records").exists()
