"""The run cache, with a stand-in `lmp` that records each invocation.

The stand-in writes the log the decks would end with; the real LAMMPS path is covered in
test_lammps_runs.py.
"""

from __future__ import annotations

import json
import re
import stat
import sys

import pytest

from cntqc_calib.cache import DONE_FILE
from cntqc_calib.lammps import LammpsInfo
from cntqc_calib.lammps_log import LammpsErrorInLog, TruncatedLog
from cntqc_calib.potential import PotentialFile
from cntqc_calib.runner import Executor, Job, JobFailed

FAKE = """#!{python}
import sys, pathlib
args = sys.argv[1:]
log = pathlib.Path(args[args.index("-log") + 1])
calls = pathlib.Path({calls!r})
calls.write_text(calls.read_text() + " ".join(args) + "\\n" if calls.exists() else " ".join(args) + "\\n")
mode = pathlib.Path({mode!r}).read_text().strip()
lines = ["LAMMPS (fake)", "CNTQC_STAGE stage=2 energy_ev=-1.0"]
if mode == "error":
    lines.append("ERROR: Illegal variable command (src/variable.cpp:1)")
elif mode == "ok":
    lines.append("CNTQC_DONE deck=relax energy_ev=-1.0")
log.write_text("\\n".join(lines) + "\\n")
"""


@pytest.fixture
def fake(tmp_path):
    calls, mode = tmp_path / "calls.txt", tmp_path / "mode.txt"
    mode.write_text("ok")
    exe = tmp_path / "lmp"
    exe.write_text(FAKE.format(python=sys.executable, calls=str(calls), mode=str(mode)))
    exe.chmod(exe.stat().st_mode | stat.S_IEXEC)
    info = LammpsInfo(executable=exe, version="fake 1", potentials_dir=tmp_path)
    pot_path = tmp_path / "CH.test.rebo"
    pot_path.write_text("potential\n")
    pot = PotentialFile(pot_path, "mtb-g2", "a" * 64, pot_path, "b" * 64)
    data = tmp_path / "structure.data"
    data.write_text("structure v1\n")

    def count():
        return len(calls.read_text().splitlines()) if calls.exists() else 0

    return info, pot, data, mode, count


def _job(data, pot, **variables):
    return Job("sp3", "relax", {"structure.data": data}, {"data_file": "structure.data",
                                                           **variables}, {"potential": pot})


def test_second_run_is_a_hit_and_changes_are_misses(fake, tmp_path):
    info, pot, data, _, count = fake
    ex = Executor(info, tmp_path / "runs")
    first = ex.run(_job(data, pot))
    assert not first.cached and count() == 1
    assert (first.run_dir / DONE_FILE).is_file() and (first.run_dir / "relax.lmp").is_file()
    again = ex.run(_job(data, pot))
    assert again.cached and count() == 1 and again.run_dir == first.run_dir

    changed_var = ex.run(_job(data, pot, ftol="5e-5"))
    assert not changed_var.cached and count() == 2 and changed_var.run_dir != first.run_dir

    data.write_text("structure v2\n")
    changed_input = ex.run(_job(data, pot))
    assert not changed_input.cached and count() == 3

    other_pot = PotentialFile(pot.path, pot.cutoff, "c" * 64, pot.source, pot.source_sha256)
    assert not ex.run(_job(data, other_pot)).cached and count() == 4

    other_version = Executor(LammpsInfo(info.executable, "fake 2", info.potentials_dir),
                             tmp_path / "runs")
    assert not other_version.run(_job(data, pot)).cached and count() == 5

    forced = Executor(info, tmp_path / "runs", force=True).run(_job(data, pot))
    assert not forced.cached and count() == 6


def test_hash_ignores_where_the_potential_lives(fake, tmp_path):
    info, pot, data, _, _ = fake
    moved = PotentialFile(tmp_path / "elsewhere.rebo", pot.cutoff, pot.sha256, pot.source,
                          pot.source_sha256)
    assert _job(data, pot).input_hash("v") == _job(data, moved).input_hash("v")


@pytest.mark.parametrize("mode, error", [("error", LammpsErrorInLog), ("truncated", TruncatedLog)])
def test_failed_runs_are_not_cached(fake, tmp_path, mode, error):
    info, pot, data, mode_file, count = fake
    mode_file.write_text(mode)
    ex = Executor(info, tmp_path / "runs")
    with pytest.raises(JobFailed) as e:
        ex.run(_job(data, pot))
    assert isinstance(e.value.cause, error)
    run_dirs = list((tmp_path / "runs").iterdir())
    assert len(run_dirs) == 1 and not (run_dirs[0] / DONE_FILE).exists()
    assert "log.lammps" in str(e.value)
    mode_file.write_text("ok")
    res = ex.run(_job(data, pot))  # the failed run is repeated, not taken from the cache
    assert not res.cached and count() == 2


def test_done_marker_records_the_hash(fake, tmp_path):
    info, pot, data, _, _ = fake
    res = Executor(info, tmp_path / "runs").run(_job(data, pot))
    done = json.loads((res.run_dir / DONE_FILE).read_text())
    assert done["input_hash"] == res.input_hash == res.run_dir.name
    assert done["lammps_version"] == "fake 1" and "date" in done
    # the one git_revision, also the fixtures': HEAD, `-dirty` on a modified tree
    assert re.fullmatch(r"[0-9a-f]{40}(-dirty)?|unknown", done["git_revision"])
