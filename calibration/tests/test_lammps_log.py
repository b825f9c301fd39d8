"""Log parsing: record lines, LAMMPS errors, truncated logs."""

from __future__ import annotations

import pytest

from cntqc_calib.lammps_log import (LammpsErrorInLog, MalformedRecord, TruncatedLog, parse_line,
                                    parse_log)

ECHOED = '  print "CNTQC_RECORD increment=${incr} displacement_a=$(v_disp_a:%.6f)"'
RECORD = ("CNTQC_RECORD increment=3 displacement_a=0.150000 energy_ev=-10544.1402062358 "
          "force_ev_per_a=1.04286400 iterations=41 converged=1 fmax_ev_per_a=8.800e-05")
DONE = "CNTQC_DONE deck=pull increments=4 reason=released"


def test_record_line_is_parsed_with_types():
    line = parse_line(RECORD, 7)
    assert line.tag == "CNTQC_RECORD" and line.line_no == 7
    f = line.fields
    assert f["increment"] == 3 and isinstance(f["increment"], int)
    assert f["displacement_a"] == 0.15 and f["energy_ev"] == -10544.1402062358
    assert f["fmax_ev_per_a"] == 8.8e-05 and f["converged"] == 1


def test_other_lines_are_ignored():
    assert parse_line(ECHOED) is None
    assert parse_line("Loop time of 5.2 on 1 procs") is None


def test_malformed_field_names_the_line():
    with pytest.raises(MalformedRecord, match="line 12"):
        parse_line("CNTQC_RECORD increment=1 garbage", 12)


def test_complete_log(tmp_path):
    p = tmp_path / "log.lammps"
    p.write_text("\n".join(["LAMMPS (22 Jul 2025)", ECHOED, RECORD, RECORD.replace("=3 ", "=4 "),
                            DONE]) + "\n")
    log = parse_log(p)
    assert [r.fields["increment"] for r in log.records] == [3, 4]
    assert [r.line_no for r in log.records] == [3, 4]
    assert log.done.fields["reason"] == "released"


def test_error_in_log_names_file_and_line(tmp_path):
    p = tmp_path / "log.lammps"
    p.write_text("\n".join(["LAMMPS (22 Jul 2025)", RECORD,
                            "ERROR: Cannot open file structure.data: No such file or directory "
                            "(src/read_data.cpp:367)",
                            "Last command: read_data structure.data"]) + "\n")
    with pytest.raises(LammpsErrorInLog) as e:
        parse_log(p, "calibration/runs/abc/log.lammps")
    msg = str(e.value)
    assert "calibration/runs/abc/log.lammps line 3" in msg
    assert "Cannot open file structure.data" in msg and "read_data structure.data" in msg


def test_truncated_log(tmp_path):
    p = tmp_path / "log.lammps"
    p.write_text("\n".join(["LAMMPS (22 Jul 2025)", RECORD]) + "\n")
    with pytest.raises(TruncatedLog, match=r"ends at line 2 without the final `CNTQC_DONE`"):
        parse_log(p)


def test_missing_log(tmp_path):
    with pytest.raises(TruncatedLog, match="does not exist"):
        parse_log(tmp_path / "log.lammps")
