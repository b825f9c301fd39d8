"""Checks of the LAMMPS fixture generator's conventions and of the committed fixtures.

Cheap: pure geometry and JSON, plus one LAMMPS sheet relaxation (0.3 s) when `lmp` is there.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from fixture_files import FIXTURE_DIR, load, needs_lmp

from cntqc_calib import fixtures
from cntqc_calib.fixtures.common import stress_2d, write_json_atomic
from cntqc_calib.fixtures.geometry import (
    SQRT3, affine_map, atoms_per_period, bond_lengths, bond_vectors_a, check_homogeneous_state,
    deformation_gradient, ideal_period, ideal_radius, inner_shift, neighbour_distances,
    read_dump, sheet_cell, sheet_supercell,
)
from cntqc_calib.fixtures.sheet import pk2_from_cauchy

CUTOFFS = ("mtb-g2", "stock")
A0 = 1.4203901072790264
PROVENANCE_KEYS = {
    "lammps_version", "potential_sha256", "potential_source_sha256", "cutoff", "date",
    "generator_command", "decks", "minimiser",
}


def periodic_box(sheet, F=np.eye(2)):
    return np.array([[sheet.lx, 0.0], [0.0, sheet.ly]]) @ F.T


# ---- cell builder and kinematics


def test_cell_has_four_atoms_three_bonds_each_one_along_y():
    basis, lx, ly = sheet_cell(A0)
    assert basis.shape == (4, 2)
    assert lx == pytest.approx(SQRT3 * A0) and ly == pytest.approx(3 * A0)
    box = np.diag([lx, ly])
    for i, p in enumerate(basis):
        d = basis - p
        d = d - np.round(d / [lx, ly]) * [lx, ly]
        # every periodic image within 2 A
        near = []
        for j in range(4):
            for sx in (-1, 0, 1):
                for sy in (-1, 0, 1):
                    v = basis[j] - p + np.array([sx, sy]) @ box
                    r = np.linalg.norm(v)
                    if 1e-9 < r < 2.0:
                        near.append(v)
        assert len(near) == 3, f"atom {i} has {len(near)} neighbours"
        assert np.allclose(np.linalg.norm(near, axis=1), A0)
        assert sum(abs(v[0]) < 1e-12 for v in near) == 1, "one bond parallel to y"


def test_supercell_size_area_and_bonds():
    s = sheet_supercell(A0, 6, 4)
    assert s.n_atoms == 96
    assert s.area_per_atom == pytest.approx(3 * SQRT3 / 4 * A0**2, rel=1e-14)
    r = bond_lengths(s.positions, periodic_box(s), 2.0)
    assert len(r) == 144 and np.allclose(r, A0, atol=1e-12)


def test_sublattice_a_bond_vectors():
    s = sheet_supercell(A0, 6, 4)
    box = periodic_box(s)
    a_atoms = s.positions[s.sublattice == 0][:, :2]
    b_atoms = s.positions[s.sublattice == 1][:, :2]
    for p in a_atoms[:4]:
        d = b_atoms - p
        frac = d @ np.linalg.inv(box.T).T
        d = (frac - np.round(frac)) @ box
        near = d[np.linalg.norm(d, axis=1) < 1.5]
        got = sorted(map(tuple, np.round(near, 9)))
        want = sorted(map(tuple, np.round(bond_vectors_a(A0), 9)))
        assert got == want


def test_affine_map_convention():
    F = deformation_gradient(0.03, -0.02, 0.05)
    assert F.tolist() == [[1.03, 0.05], [0.0, 0.98]]
    x = affine_map(np.array([[2.0, 3.0, 0.5]]), F)[0]
    assert x == pytest.approx([1.03 * 2 + 0.05 * 3, 0.98 * 3, 0.5])
    s = sheet_supercell(A0)
    pos = affine_map(s.positions, F)
    first, _ = neighbour_distances(A0, F)
    r = bond_lengths(pos, periodic_box(s, F), 1.8)
    assert np.allclose(r, np.sort(np.repeat(first, 48)), atol=1e-12)


def test_inner_shift_recovers_a_known_shift():
    s = sheet_supercell(A0)
    F = deformation_gradient(0.05, 0.01, -0.03)
    eta = np.array([0.012, -0.031])
    X = s.positions.copy()
    X[s.sublattice == 1, :2] += eta
    x = affine_map(X, F)
    x[:, :2] += [0.3, -0.2]  # a rigid translation is not a shift
    box = periodic_box(s, F)
    x[:, :2] -= np.floor((x[:, :2] @ np.linalg.inv(box.T).T)) @ box  # wrap into the cell
    got, spread = inner_shift(s.positions, x, s.sublattice, F, box)
    assert got == pytest.approx(eta, abs=1e-12)
    assert spread < 1e-12


def test_state_checks_refuse_invalid_states():
    s = sheet_supercell(A0)
    check_homogeneous_state(s, deformation_gradient(-0.10, -0.05, 0.03))
    with pytest.raises(ValueError, match="second neighbours"):
        check_homogeneous_state(s, deformation_gradient(-0.2, 0.0, 0.0))
    with pytest.raises(ValueError, match="switching zone"):
        check_homogeneous_state(s, deformation_gradient(0.0, 0.25, 0.0))
    with pytest.raises(ValueError, match="own images"):
        check_homogeneous_state(sheet_supercell(A0, 2, 1), np.eye(2))


def test_tube_helpers():
    assert ideal_radius(5, 5, 1.42) == pytest.approx(3.39, abs=0.005)
    assert ideal_radius(10, 10, 1.42) == pytest.approx(6.78, abs=0.005)
    assert ideal_period(5, 5, A0) == pytest.approx(SQRT3 * A0)
    assert ideal_period(8, 0, A0) == pytest.approx(3 * A0)
    assert atoms_per_period(5, 5) == 20 and atoms_per_period(8, 0) == 32
    assert atoms_per_period(6, 4) == 152


def test_stress_conversion_and_pk2():
    # 1 bar over a 1 A high box is 1e-5 N/m; positive pressure is compression
    assert stress_2d(1.0, 1.0) == pytest.approx(-1e-5)
    assert stress_2d(-2.0e4, 20.0) == pytest.approx(4.0)
    sig = {"xx": 3.0, "yy": 1.0, "xy": 0.5}
    assert pk2_from_cauchy(sig, np.eye(2)) == pytest.approx(sig)
    F = deformation_gradient(0.1, 0.0, 0.0)
    assert pk2_from_cauchy(sig, F)["xx"] == pytest.approx(3.0 / 1.1)


def test_read_dump_triclinic_box(tmp_path):
    # LAMMPS writes the bounding box of a tilted cell: xlo_bound = xlo + min(0, xy, ...)
    text = (
        "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\n"
        "ITEM: BOX BOUNDS xy xz yz pp pp pp\n-1.5 10.0 -1.5\n0.0 8.0 0.0\n-10 10 0.0\n"
        "ITEM: ATOMS id x y z c_pe_atom\n2 1.0 2.0 0.0 -7.0\n1 0.5 0.5 0.0 -7.1\n"
    )
    (tmp_path / "d").write_text(text)
    d = read_dump(tmp_path / "d")
    assert d["xy"] == -1.5 and d["lx"] == pytest.approx(10.0) and d["ly"] == pytest.approx(8.0)
    assert d["origin"][0] == pytest.approx(0.0)
    assert d["columns"]["id"].tolist() == [1.0, 2.0]


def test_cli_rejects_unknown_names():
    with pytest.raises(SystemExit):
        fixtures.parse_args(["--out", "x", "--only", "sheet,bogus"])
    args = fixtures.parse_args(["--out", "x", "--only", "tubes", "--cutoff", "stock"])
    assert args.only == ["tubes"] and args.cutoff == ["stock"]


def test_write_json_atomic_leaves_no_temporary(tmp_path):
    write_json_atomic(tmp_path / "a.json", {"x": 1})
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]
    with pytest.raises(ValueError):
        write_json_atomic(tmp_path / "a.json", {"x": math.nan})
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1}


# ---- the committed fixtures


@pytest.mark.parametrize("cutoff", CUTOFFS)
@pytest.mark.parametrize("stem", ["sheet_relaxed", "sheet_strains", "moduli", "tubes", "tension"])
def test_provenance(stem, cutoff):
    d = load(f"{stem}_{cutoff}.json")
    prov = d["provenance"]
    assert PROVENANCE_KEYS <= prov.keys()
    assert prov["cutoff"] == cutoff == d["cutoff"]
    assert d["schema"].startswith("cntqc.fixture.")
    assert len(prov["potential_sha256"]) == 64 and len(prov["potential_source_sha256"]) == 64
    assert (prov["potential_sha256"] == prov["potential_source_sha256"]) == (cutoff == "stock")
    assert prov["minimiser"]["ftol_ev_per_a"] <= 1e-10 and prov["minimiser"]["etol"] == 0
    assert prov["minimiser"]["fmax_reached_ev_per_a"] < 1e-8
    assert "cntqc_calib.fixtures" in prov["generator_command"]
    assert all(k.startswith("fixture_") and k.endswith(".lmp") for k in prov["decks"])


@pytest.mark.parametrize("cutoff", CUTOFFS)
def test_sheet_relaxed_in_known_range(cutoff):
    d = load(f"sheet_relaxed_{cutoff}.json")
    assert d["bond_length_a"] == pytest.approx(1.42, abs=0.002)
    assert d["energy_per_atom_ev"] == pytest.approx(-7.395, abs=0.01)
    c = d["checks"]
    assert c["bond_length_max_a"] - c["bond_length_min_a"] < 1e-10
    assert c["bond_length_from_ly_a"] == pytest.approx(d["bond_length_a"], abs=1e-12)
    assert max(abs(v) for v in c["stress_residual_n_per_m"].values()) < 1e-8
    assert c["fmax_ev_per_a"] < 1e-10


@pytest.mark.parametrize("cutoff", CUTOFFS)
def test_strain_states(cutoff):
    d = load(f"sheet_strains_{cutoff}.json")
    states = d["states"]
    assert len(states) >= 8
    assert any(s["exx"] < 0 for s in states) and any(s["gxy"] != 0 for s in states)
    assert max(max(abs(s["exx"]), abs(s["eyy"]), abs(s["gxy"])) for s in states) == pytest.approx(0.10)
    for s in states:
        for kind in ("frozen", "relaxed"):
            assert set(s[f"stress_{kind}_n_per_m"]) == {"xx", "yy", "xy"}
        # relaxing the inner shift can only lower the energy
        assert s["energy_per_atom_relaxed_ev"] <= s["energy_per_atom_frozen_ev"] + 1e-12
        assert s["fmax_relaxed_ev_per_a"] < 1e-10
        assert s["second_neighbour_min_frozen_a"] > 2.0
        if s["exx"] == s["eyy"] and s["gxy"] == 0:  # biaxial: no inner relaxation by symmetry
            assert s["energy_per_atom_relaxed_ev"] == pytest.approx(s["energy_per_atom_frozen_ev"], abs=1e-12)


@pytest.mark.parametrize("cutoff", CUTOFFS)
def test_moduli_match_physics_reference(cutoff):
    d = load(f"moduli_{cutoff}.json")
    r, f = d["relaxed"], d["frozen"]
    assert r["young_2d_n_per_m"] == pytest.approx(243.0, abs=1.0)
    assert r["poisson"] == pytest.approx(0.397, abs=0.002)
    assert f["young_2d_n_per_m"] == pytest.approx(347.0, abs=2.0)
    assert f["poisson"] == pytest.approx(0.14, abs=0.005)
    for b in (r, f):
        assert b["young_2d_n_per_m"] == pytest.approx(
            (b["c11_n_per_m"] ** 2 - b["c12_n_per_m"] ** 2) / b["c11_n_per_m"])
        assert b["c22_n_per_m"] == pytest.approx(b["c11_n_per_m"], rel=1e-6)
        assert b["c66_n_per_m"] == pytest.approx(0.5 * (b["c11_n_per_m"] - b["c12_n_per_m"]), rel=1e-5)
        for k in ("c11", "c12", "c66"):
            assert b["richardson"]["energy"][k]["second_order"] == pytest.approx(
                b["richardson"]["stress"][k]["second_order"], rel=1e-5)
        assert max(row["step"] for row in b["finite_differences"]) <= 1e-4


def test_moduli_steps_drift_linearly():
    """The C2 knot of g at 120 degrees leaves a first-order step error: halving h halves it."""
    fd = load("moduli_mtb-g2.json")["relaxed"]["finite_differences"]
    c = [row["stress"]["c11"] for row in fd]
    assert (c[0] - c[1]) / (c[1] - c[2]) == pytest.approx(2.0, rel=0.02)


@pytest.mark.parametrize("cutoff", CUTOFFS)
def test_tubes(cutoff):
    d = load(f"tubes_{cutoff}.json")
    tubes = d["tubes"]
    kinds = {t["kind"] for t in tubes}
    assert kinds == {"armchair", "zigzag", "chiral"} and len(tubes) >= 8
    radii = [t["radius_a"] for t in tubes]
    assert min(radii) < 3.5 and max(radii) > 19.5
    a0 = d["reference"]["bond_length_a"]
    for t in tubes:
        assert t["ideal_radius_a"] == pytest.approx(ideal_radius(t["n"], t["m"], a0), rel=1e-12)
        assert t["circumferential_stretch"] == pytest.approx(t["radius_a"] / t["ideal_radius_a"], rel=1e-12)
        assert t["radius_std_a"] < 1e-8, "all atoms of a relaxed tube are equivalent"
        assert t["n_atoms"] == t["n_periods"] * atoms_per_period(t["n"], t["m"])
        assert t["residual"]["fmax_ev_per_a"] < 1e-9
        assert abs(t["residual"]["axial_force_ev_per_a"]) < 1e-6
        # bending energy ~ D Omega / (2 R^2) with D ~ 1.4 eV for REBO-II
        assert 1.6 < t["strain_energy_times_radius2_ev_a2"] < 2.0
    big = max(tubes, key=lambda t: t["radius_a"])
    assert big["circumferential_stretch"] == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("cutoff", CUTOFFS)
@pytest.mark.parametrize("direction", ["x_zigzag", "y_armchair"])
def test_tension_path(cutoff, direction):
    d = load(f"tension_{cutoff}.json")
    omega = d["reference"]["area_per_atom_a2"]
    t = d[direction]
    steps = t["steps"]
    strains = [s["strain"] for s in steps]
    assert strains == sorted(strains) and len(set(strains)) == len(strains)
    good = [s for s in steps if s["homogeneous"] and s["intact"]]
    assert steps[: len(good)] == good, "the path is cut after the first failed step"
    assert len(steps) - len(good) <= 1
    assert max(abs(s["lateral_stress_n_per_m"]) for s in good) < 1e-6
    assert t["peak"]["stress_n_per_m"] == pytest.approx(max(s["stress_n_per_m"] for s in good), rel=1e-3)
    assert t["peak"]["stress_detail"]["uncertainty_rel"] < 1e-3
    # the stress conversion against the energy: nominal stress = dE/de / area per atom
    for a, b in zip(good, good[1:]):
        if b["strain"] - a["strain"] > 0.0045 or b["strain"] < 0.01:
            continue
        de = (b["energy_per_atom_ev"] - a["energy_per_atom_ev"]) / (b["strain"] - a["strain"])
        mid = 0.5 * (a["nominal_stress_n_per_m"] + b["nominal_stress_n_per_m"])
        assert de / omega * 16.02176634 == pytest.approx(mid, rel=2e-4, abs=1e-3)


def test_stock_cutoff_stiffens_spuriously():
    mtb, stock = load("tension_mtb-g2.json"), load("tension_stock.json")
    for direction in ("x_zigzag", "y_armchair"):
        m, s = mtb[direction]["peak"], stock[direction]["peak"]
        assert s["stress_n_per_m"] > 1.5 * m["stress_n_per_m"] if direction == "x_zigzag" \
            else s["stress_n_per_m"] > 1.2 * m["stress_n_per_m"]
        # identical below the 1.7 A switching onset
        ms = {x["strain"]: x for x in mtb[direction]["steps"]}
        for x in stock[direction]["steps"]:
            if x["bond_length_max_a"] < 1.69 and x["strain"] in ms:
                assert x["energy_per_atom_ev"] == pytest.approx(ms[x["strain"]]["energy_per_atom_ev"], abs=1e-10)
    assert mtb["x_zigzag"]["peak"]["stress_detail"]["kind"] == "smooth"
    assert mtb["y_armchair"]["peak"]["stress_detail"]["kind"] == "smooth"


def test_readme_states_the_conventions():
    text = (FIXTURE_DIR / "README.md").read_text()
    for needle in ("zigzag", "xy = gxy * ly", "-p_ij [bar] * lz [A] * 1e-5", "eta = F^-1",
                   "mean distance of the atoms from the axis", "Richardson"):
        assert needle in text


# ---- reproducibility against LAMMPS (skipped without it)


@needs_lmp
def test_sheet_relaxation_reproduces_fixture(tmp_path):
    from cntqc_calib.fixtures.common import Context
    from cntqc_calib.fixtures.sheet import sheet_fixture
    from cntqc_calib.lammps import lammps_info

    ctx = Context(lammps_info(), tmp_path, "pytest", "test")
    got = sheet_fixture(ctx, "mtb-g2")
    want = load("sheet_relaxed_mtb-g2.json")
    assert got["bond_length_a"] == pytest.approx(want["bond_length_a"], abs=1e-12)
    assert got["energy_per_atom_ev"] == pytest.approx(want["energy_per_atom_ev"], abs=1e-12)
    assert got["provenance"]["potential_sha256"] == want["provenance"]["potential_sha256"]
