"""Shared fixtures. The LAMMPS tests use the `lmp` that the runner would use ($CNTQC_LMP, next
to this Python, or on PATH) and small tubes (12 axial periods) so the suite stays fast."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cntqc_calib.build import TubeSpec  # noqa: E402

# 12 periods: with 8 the sp2_parallel walls close up along the bridge direction and zip
# together (no vdW holds them apart; the tethers of relax.lmp act normal to the bridge only)
SHORT_TUBE = TubeSpec(periods=12)


@pytest.fixture(scope="session")
def lmp_info():
    from cntqc_calib.lammps import lammps_info

    return lammps_info()


@pytest.fixture(scope="session")
def mtb_potential(tmp_path_factory):
    from cntqc_calib.potential import potential_file

    return potential_file("mtb-g2", tmp_path_factory.mktemp("potentials"))


@pytest.fixture(scope="session")
def stock_potential(tmp_path_factory):
    from cntqc_calib.potential import potential_file

    return potential_file("stock", tmp_path_factory.mktemp("potentials"))
