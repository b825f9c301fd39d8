"""The shell solver's LAMMPS fixtures: coaxial tube building, the compression analysis, the
decks, short real runs of both generators on tiny tubes, and the committed JSON files. The
inter-wall law and its table: test_vdw_table.py."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from fixture_files import load, needs_lmp

from cntqc_calib import fixtures
from cntqc_calib.fixtures.compression import (
    buckling_point, centreline_deflection, energy_drops, force_drops, stiffness,
)
from cntqc_calib.fixtures.geometry import read_dump_series
from cntqc_calib.fixtures.multiwall import coaxial_tube
from cntqc_calib.lammps_log import TruncatedLog

A0 = 1.4203901072790264


# ---- building


def test_coaxial_tube_wraps_the_ring_at_the_period():
    t = coaxial_tube([(5, 5), (10, 10)], 4, A0, periodic=False)
    assert t.types.tolist().count(1) == 80 and t.types.tolist().count(2) == 160
    z = np.round(t.positions[:, 2], 6)
    levels, counts = np.unique(z[t.types == 1], return_counts=True)
    assert len(levels) == 8 and set(counts) == {10}, "whole rings only: bare armchair edges"
    assert z.min() == 0.0 and t.box[4] < 0 < 9.0 < t.box[5]
    with pytest.raises(ValueError, match="commensurate"):
        coaxial_tube([(5, 5), (10, 0)], 4, A0, periodic=True)


# ---- compression analysis


def test_force_drop_and_buckling_rule():
    strains = [0.0, 0.0025, 0.005, 0.0075, 0.01, 0.0125]
    forces = [0.0, 1.0, 2.0, 1.95, 1.0, 1.5]  # 1.95 is a 2.5 % dip, 1.0 a 49 % drop
    assert force_drops(forces) == [4]
    b = buckling_point(strains, forces)
    assert b["strain"] == 0.0075 and b["force_ev_per_a"] == 1.95 and b["force_after_ev_per_a"] == 1.0
    assert buckling_point(strains[:4], forces[:4]) is None
    assert energy_drops(strains, [0, 1, 3, 2.5, 2.5 + 1e-7, 4]) == [{"strain": 0.0075, "drop_ev": 0.5}]


def test_stiffness_is_the_least_squares_slope_up_to_one_percent():
    s = np.arange(0, 0.03, 0.0025)
    f = 400.0 * s + 3000.0 * np.where(s > 0.01, s - 0.01, 0.0) ** 2
    k, c = stiffness(s, f)
    assert k == pytest.approx(400.0) and c == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="two steps"):
        stiffness([0.02, 0.03], [1.0, 2.0])


def test_centreline_deflection_of_a_bent_tube():
    t = coaxial_tube([(5, 5)], 10, A0, periodic=False)
    xyz = t.positions.copy()
    z = xyz[:, 2]
    bottom, top = z < z.min() + 1.5, z > z.max() - 1.5
    assert centreline_deflection(xyz, bottom, top) < 1e-9
    s = (z - z.min()) / (z.max() - z.min())
    xyz[:, 0] += 0.5 * (1 - np.cos(2 * np.pi * s))
    # 2.5 A bins average the bow over their height
    assert centreline_deflection(xyz, bottom, top) == pytest.approx(1.0, abs=0.03)


def test_cli_knows_the_shell_fixtures():
    args = fixtures.parse_args(["--out", "x", "--only", "dwcnt_vdw,swcnt_compression"])
    assert args.only == ["dwcnt_vdw", "swcnt_compression"]
    assert {"dwcnt_vdw", "swcnt_compression"} <= set(fixtures.parse_args(["--out", "x"]).only)
    assert fixtures.ONLY_CUTOFFS["dwcnt_vdw"] == ("mtb-g2",)


def test_makefile_generates_the_default_set():
    text = (Path(__file__).resolve().parents[2] / "Makefile").read_text()
    target = text.split("\nfixtures:", 1)[1].split("\n\n", 1)[0]
    assert "cntqc_calib.fixtures --out tests/fixtures/lammps" in target and "--only" not in target


# ---- short real LAMMPS runs (skipped without LAMMPS)


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    from cntqc_calib.fixtures.common import Context
    from cntqc_calib.lammps import lammps_info

    return Context(lammps_info(), tmp_path_factory.mktemp("shell_fixtures"), "pytest", "test")


@pytest.fixture(scope="module")
def tiny_dwcnt(ctx):
    from cntqc_calib.fixtures.multiwall import dwcnt_vdw_fixture

    # 4 periods (9.9 A, shorter than the LJ cutoff: images count), a loose tolerance
    return dwcnt_vdw_fixture(ctx, "mtb-g2", periods=4, ftol=1e-2, cycles=1, dense_points=40000)


@pytest.fixture(scope="module")
def tiny_compression(ctx):
    from cntqc_calib.fixtures.compression import swcnt_compression_fixture

    return swcnt_compression_fixture(ctx, "mtb-g2", periods=4, max_strain=0.0025)


WALL_KEYS = {"n", "m", "atoms", "radius_a", "radius_std_a", "rebo_energy_ev",
             "rebo_energy_ev_per_atom"}


def _check_dwcnt(d: dict) -> None:
    assert d["schema"] == "cntqc.fixture.dwcnt_vdw.v1" and d["cutoff"] == "mtb-g2"
    assert [(w["n"], w["m"]) for w in d["walls"]] == [(5, 5), (10, 10)]
    assert d["lj"]["c6_ev_a6"] == 15.2 and d["lj"]["c12_ev_a12"] == 24.1e3
    assert (d["lj"]["r_on_a"], d["lj"]["r_cut_a"]) == (8.0, 10.0)
    for block in (d, d["isolated"]):
        assert all(WALL_KEYS <= w.keys() for w in block["walls"])
        inner, outer = block["walls"]
        assert block["spacing_a"] == pytest.approx(outer["radius_a"] - inner["radius_a"], rel=1e-12)
        assert 3.2 < block["spacing_a"] < 3.5
        assert block["length_a"] == pytest.approx(d["periods"] * d["ideal_period_a"], rel=0.01)
    assert d["atoms"] == sum(w["atoms"] for w in d["walls"]) == 60 * d["periods"]
    assert d["vdw_energy_ev"] < 0
    assert d["total_energy_ev"] == pytest.approx(d["rebo_energy_ev"] + d["vdw_energy_ev"], abs=1e-8)
    assert sum(w["rebo_energy_ev"] for w in d["walls"]) == pytest.approx(d["rebo_energy_ev"], abs=1e-8)
    assert max(d["checks"]["table_relative_error"].values()) < 1e-6
    assert d["checks"]["min_interwall_distance_a"] > 3.0
    own = d["isolated_own_box"]["walls"]
    assert all("length_a" in w for w in own)
    assert {"lammps_version", "potential_sha256", "decks", "minimiser"} <= d["provenance"].keys()
    assert d["provenance"]["decks"].keys() == {"fixture_multiwall_relax.lmp"}


@needs_lmp
def test_tiny_dwcnt_run(tiny_dwcnt):
    _check_dwcnt(tiny_dwcnt)


STEP_KEYS = {"strain", "energy_ev", "force_top_ev_per_a", "force_bottom_ev_per_a",
             "top_displacement_a", "converged", "fmax_ev_per_a", "iterations", "bonds",
             "bonds_formed", "bonds_broken", "pairs_near_cutoff", "centreline_deflection_a"}


def _check_compression(d: dict) -> None:
    assert d["schema"] == "cntqc.fixture.swcnt_compression.v1" and d["cutoff"] == "mtb-g2"
    assert {"buckling_strain", "stiffness_ev_per_a", "relaxed_length_a", "radius_a", "atoms",
            "slab_a", "energy_drops", "steps", "perturbed", "definitions"} <= d.keys()
    assert d["slab_a"] == 1.5 and d["atoms"] == 20 * d["periods"]
    assert d["slabs"]["bottom_atoms"] == d["slabs"]["top_atoms"] == 20
    for steps in (d["steps"], d["perturbed"]["steps"]):
        assert all(s.keys() == STEP_KEYS for s in steps)
        assert steps[0]["strain"] == 0 and steps[0]["energy_ev"] == pytest.approx(0.0, abs=1e-9)
        strains = [s["strain"] for s in steps]
        assert strains == pytest.approx([0.0025 * k for k in range(len(steps))], abs=1e-12)
        for s in steps:
            assert s["top_displacement_a"] == pytest.approx(s["strain"] * d["relaxed_length_a"], abs=1e-8)
            if s["converged"]:
                assert s["force_bottom_ev_per_a"] == pytest.approx(-s["force_top_ev_per_a"], abs=1e-5)
    assert d["relaxed_length_a"] == pytest.approx(d["slabs"]["z_max_a"] - d["slabs"]["z_min_a"])


@needs_lmp
def test_tiny_compression_run(tiny_compression):
    d = tiny_compression
    _check_compression(d)
    assert len(d["steps"]) == 2 and d["buckling_strain"] is None
    assert d["steps"][1]["force_top_ev_per_a"] > 0 and d["steps"][1]["energy_ev"] > 0
    assert d["steps"][1]["bonds_formed"] == 0 and d["steps"][0]["bonds"] == 110


@needs_lmp
def test_truncated_log_names_the_file(ctx, tiny_compression, tmp_path):
    from cntqc_calib.fixtures.lmp import read_logged_deck

    log = ctx.workdir / "mtb-g2" / "compression" / "perfect.log"
    lines = log.read_text().splitlines()
    cut = tmp_path / "perfect.log"
    cut.write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    with pytest.raises(TruncatedLog, match=r"perfect\.log ends at line \d+ without the final "
                       r"`CNTQC_DONE`.*make fixtures"):
        read_logged_deck(cut)
    dump = ctx.workdir / "mtb-g2" / "compression" / "perfect.dump"
    text = dump.read_text()
    shutil.copy(dump, tmp_path / "d")
    (tmp_path / "d").write_text(text[: int(0.9 * len(text))])
    with pytest.raises(ValueError, match="frame 1 is truncated"):
        read_dump_series(tmp_path / "d")


# ---- the committed fixtures


def test_committed_dwcnt_vdw():
    d = load("dwcnt_vdw_mtb-g2.json")
    _check_dwcnt(d)
    assert d["periods"] == 24 and d["atoms"] == 1440
    assert d["residual"]["fmax_ev_per_a"] < 1e-9
    assert abs(d["residual"]["axial_force_ev_per_a"]) < 1e-6
    # the (5,5) and (10,10) walls are near their ideal radii, 3.39 A apart
    inner, outer = d["walls"]
    assert inner["radius_a"] == pytest.approx(3.43, abs=0.01)
    assert outer["radius_a"] == pytest.approx(6.80, abs=0.01)
    # the gap is below the LJ equilibrium: the LJ pushes the walls apart
    assert d["spacing_a"] > d["isolated"]["spacing_a"]
    assert inner["radius_a"] < d["isolated"]["walls"][0]["radius_a"]
    assert outer["radius_a"] > d["isolated"]["walls"][1]["radius_a"]
    # isolated walls are perfect cylinders; LJ corrugation leaves a small spread
    assert max(w["radius_std_a"] for w in d["isolated"]["walls"]) < 1e-8
    # binding per outer-wall atom of order the graphite interlayer energy (tens of meV)
    assert -0.04 < d["vdw_energy_ev"] / outer["atoms"] < -0.01


def test_committed_swcnt_compression():
    d = load("swcnt_compression_mtb-g2.json")
    _check_compression(d)
    assert d["atoms"] == 480 and d["periods"] == 24
    assert 57.0 < d["relaxed_length_a"] < 59.5
    steps = d["steps"]
    strains = [s["strain"] for s in steps]
    assert strains[-1] >= 0.12 - 1e-12
    b = d["buckling_strain"]
    assert b is not None and strains[-1] >= b + 0.02
    k = strains.index(b)
    assert steps[k + 1]["force_top_ev_per_a"] < 0.95 * steps[k]["force_top_ev_per_a"]
    pre = steps[: k + 1]
    assert all(s["converged"] and s["bonds_formed"] == 0 for s in pre)
    forces = [s["force_top_ev_per_a"] for s in pre]
    assert forces == sorted(forces), "the force rises up to buckling"
    # the force is dE/dDelta: trapezoid rule against the energy, before buckling
    assert d["energy_force_mismatch_rel"] < 5e-3
    # compression stiffness of the order of 2 pi R Y_s t (327 eV/A for R = 3.43 A)
    assert 300 < d["stiffness_ev_per_a"] < 500
    assert any(e["strain"] == strains[k + 1] for e in d["energy_drops"])
    p = d["perturbed"]
    assert p["departure_strain"] is not None and p["departure_strain"] <= b
    assert p["buckling_strain"] <= b
    # identical paths while the straight tube is stable
    for s, q in zip(steps, p["steps"]):
        if s["strain"] >= p["departure_strain"]:
            break
        assert q["energy_ev"] == pytest.approx(s["energy_ev"], abs=1e-6)


# ---- the decks


@pytest.mark.parametrize("deck", ["fixture_multiwall_relax.lmp", "fixture_compression.lmp"])
def test_fixture_decks(deck):
    from cntqc_calib.decks import DECK_DIR, index_variables, undefined_variables

    text = (DECK_DIR / deck).read_text()
    assert text.startswith("# cntqc fixture deck: ")
    assert undefined_variables(text) == set()
    v = index_variables(text)
    assert {"data", "potential", "n_walls", "vdw", "table_file", "ftol", "etol"} <= v.keys()
    assert float(v["etol"]) == 0.0
    assert "min_modify      norm max line quadratic" in text
    # min_style resets min_modify: every min_style is followed by one
    lines = [l.strip().strip('"& ') for l in text.splitlines()
             if "min_style" in l and not l.lstrip().startswith("#")]
    for l in lines:
        assert "min_modify" in text[text.index(l):].splitlines()[1], f"`{l}` without min_modify"
    assert text.rstrip().splitlines()[-1].startswith('print           "CNTQC_DONE')
