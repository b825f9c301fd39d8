"""What the fixture tests share: the committed LAMMPS fixtures (tests/fixtures/lammps) and the
skip marker for the tests that run LAMMPS itself."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

FIXTURE_DIR = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "lammps"


def load(name: str) -> dict:
    """A committed fixture, parsed."""
    path = FIXTURE_DIR / name
    assert path.is_file(), f"missing fixture {path}; regenerate with `make fixtures`"
    return json.loads(path.read_text())


def _lmp_available() -> bool:
    try:
        from cntqc_calib.lammps import lammps_info

        lammps_info()
        return True
    except Exception:
        return False


#: Skip a test when no LAMMPS `lmp` with pair_style rebo is found.
needs_lmp = pytest.mark.skipif(not _lmp_available(), reason="LAMMPS `lmp` with pair_style rebo not found")
