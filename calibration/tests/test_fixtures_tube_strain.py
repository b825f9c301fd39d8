"""The axially strained tube fixture: its pure helpers, the committed
`tube_strain_mtb-g2.json`, and one tiny run through the real `lmp` (about 2 s)."""

from __future__ import annotations

import math

import pytest
from fixture_files import load, needs_lmp

from cntqc_calib import fixtures
from cntqc_calib.fixtures.geometry import atoms_per_period
from cntqc_calib.fixtures.tube_strain import (
    BAR_A3_TO_EV, DEFINITIONS, axial_force, central_second_difference, extrapolate_to_zero,
    secant_stiffness, stiffness_table, symmetric_steps,
)

NAME = "tube_strain_mtb-g2.json"
EV_PER_A2_TO_N_PER_M = 16.02176634

TUBE_KEYS = {
    "n", "m", "kind", "n_atoms", "n_periods", "relaxed_period_a", "length_a", "radius_a",
    "energy_per_atom_ev", "stiffness_step", "stiffness_ev_per_a", "stiffness_extrapolated_ev_per_a",
    "flat_sheet_axis", "flat_sheet_stiffness_ev_per_a", "stiffness_extrapolated_over_flat_sheet",
    "central_differences", "zero_strain", "states",
}
STATE_KEYS = {
    "strain", "length_a", "energy_per_atom_ev", "energy_per_atom_affine_ev", "radius_a",
    "radius_std_a", "axial_force_ev_per_a", "pzz_bar", "fmax_ev_per_a", "pe_atom_spread_ev",
    "minimize_iterations", "stopping_criterion", "strain_energy_ev", "secant_stiffness_ev_per_a",
    "secant_over_flat_sheet",
}
SHEET_KEYS = {
    "axis", "pull", "lateral", "area_per_atom_a2", "energy_per_atom_ev",
    "modulus_extrapolated_n_per_m", "central_differences", "states",
}


# ---- pure helpers


def test_secant_and_central_difference_of_a_cubic():
    k, c, length, h = 700.0, -3.0e4, 7.4, 2.0e-3

    def energy(eps):  # E = (k/2) L eps^2 + c L eps^3
        return length * (0.5 * k * eps**2 + c * eps**3)

    assert secant_stiffness(energy(h), h, length) == pytest.approx(k + 2 * c * h, rel=1e-13)
    # the cubic cancels in the central difference
    assert central_second_difference(energy(h), energy(-h), h, length) == pytest.approx(k, rel=1e-12)


def test_symmetric_steps_and_stiffness_table():
    assert symmetric_steps([-0.01, 0.002, -0.002, 0.0005, 0.01, 0.005]) == [0.002, 0.01]
    k, length = 500.0, 8.0
    states = [{"strain": e, "de": 0.5 * k * length * e * e, "f": k * e} for e in (-0.002, 0.001, 0.002)]
    (row,) = stiffness_table(states, "de", length, "f")
    assert row["step"] == 0.002
    assert row["stiffness"] == pytest.approx(k) and row["stiffness_from_force"] == pytest.approx(k)
    assert "stiffness_from_force" not in stiffness_table(states, "de", length)[0]


def test_extrapolation_is_exact_for_a_quadratic_in_the_step():
    steps = [5e-4, 2e-3, 5e-3, 1e-2]
    values = [243.0 + 1900.0 * h - 4.0e4 * h * h for h in steps]
    assert extrapolate_to_zero(steps, values) == pytest.approx(243.0, rel=1e-12)
    assert extrapolate_to_zero(steps[:2], values[:2]) is None


def test_axial_force_units_and_sign():
    assert BAR_A3_TO_EV == pytest.approx(6.241509e-7, rel=1e-6)
    # a tensile (negative) pzz of 1e4 bar on a 40 x 40 A cross-section: +1e4 * 1600 bar A^2
    assert axial_force(-1.0e4, 40.0, 40.0) == pytest.approx(1.0e4 * 1600 * 6.241509e-7, rel=1e-6)


def test_cli_registers_tube_strain_for_mtb_g2_only():
    assert "tube_strain" in fixtures.FIXTURES
    assert fixtures.parse_args(["--out", "x"]).only == list(fixtures.FIXTURES)
    assert fixtures.parse_args(["--out", "x", "--only", "tube_strain"]).only == ["tube_strain"]
    assert fixtures.ONLY_CUTOFFS["tube_strain"] == ("mtb-g2",)


# ---- the committed fixture


def test_schema_and_provenance():
    d = load(NAME)
    assert d["schema"] == "cntqc.fixture.tube_strain.v1" and d["cutoff"] == "mtb-g2"
    prov = d["provenance"]
    assert prov["cutoff"] == "mtb-g2" and len(prov["potential_sha256"]) == 64
    assert set(prov["decks"]) == {"fixture_tube_relax.lmp", "fixture_tube_strain.lmp",
                                  "fixture_tension.lmp"}
    assert prov["minimiser"]["strained_states_ftol_ev_per_a"] <= 1e-12
    assert prov["minimiser"]["fmax_reached_ev_per_a"] < 1e-11
    assert d["definitions"] == DEFINITIONS
    assert {(t["n"], t["m"]) for t in d["tubes"]} == {(5, 5), (10, 10), (20, 20), (40, 40), (10, 0)}
    assert set(d["flat_sheet"]) == {"x_zigzag", "y_armchair"}
    for f in d["flat_sheet"].values():
        assert set(f) == SHEET_KEYS
    for t in d["tubes"]:
        assert set(t) == TUBE_KEYS
        assert [s["strain"] for s in t["states"]] == d["strains"]
        for s in t["states"]:
            assert set(s) == STATE_KEYS


def test_tubes_start_from_the_tubes_protocol():
    tubes = {(t["n"], t["m"]): t for t in load("tubes_mtb-g2.json")["tubes"]}
    for t in load(NAME)["tubes"]:
        assert t["n_atoms"] == t["n_periods"] * atoms_per_period(t["n"], t["m"])
        assert t["zero_strain"]["fmax_ev_per_a"] < 1e-11
        assert abs(t["zero_strain"]["axial_force_ev_per_a"]) < 1e-6
        if (t["n"], t["m"]) in tubes:
            ref = tubes[t["n"], t["m"]]
            assert t["radius_a"] == pytest.approx(ref["radius_a"], abs=1e-9)
            assert t["relaxed_period_a"] == pytest.approx(ref["relaxed_period_a"], abs=1e-9)
            assert t["energy_per_atom_ev"] == pytest.approx(ref["energy_per_atom_ev"], abs=1e-12)


def test_states_converged_homogeneous_and_consistent():
    for t in load(NAME)["tubes"]:
        length, n = t["length_a"], t["n_atoms"]
        for s in t["states"]:
            assert s["fmax_ev_per_a"] < 1e-11
            assert s["radius_std_a"] < 1e-8 and s["pe_atom_spread_ev"] < 1e-9
            assert s["length_a"] == pytest.approx(length * (1 + s["strain"]), rel=1e-13)
            de = n * (s["energy_per_atom_ev"] - t["energy_per_atom_ev"])
            assert s["strain_energy_ev"] == pytest.approx(de, rel=1e-12)
            assert s["secant_stiffness_ev_per_a"] == pytest.approx(
                2 * de / (length * s["strain"] ** 2), rel=1e-12)
            # Poisson contraction: the radius shrinks in tension
            assert (s["radius_a"] - t["radius_a"]) * s["strain"] < 0
        # energy against the virial force, E(b) - E(a) = L0 * integral of F d strain, by the
        # trapezoidal rule (F is curved most in compression: 0.6 % error there)
        by = {s["strain"]: s for s in t["states"]}
        for a, b in ((0.0005, 0.002), (-0.002, -0.0005), (0.002, 0.005), (-0.005, -0.002)):
            mean_force = 0.5 * (by[a]["axial_force_ev_per_a"] + by[b]["axial_force_ev_per_a"])
            de = by[b]["strain_energy_ev"] - by[a]["strain_energy_ev"]
            assert length * mean_force * (b - a) == pytest.approx(de, rel=1e-2)
        first = t["central_differences"][0]
        assert first["step"] == t["stiffness_step"] == 0.0005
        p, m = by[0.0005], by[-0.0005]
        assert t["stiffness_ev_per_a"] == pytest.approx(
            (p["strain_energy_ev"] + m["strain_energy_ev"]) / (length * 0.0005**2), rel=1e-12)


def test_flat_sheet_matches_the_moduli_fixture():
    young = load("moduli_mtb-g2.json")["relaxed"]["young_2d_n_per_m"]
    d = load(NAME)
    for f in d["flat_sheet"].values():
        # the uniaxial-stress modulus is Y_2d along both directions (isotropic at small strain)
        assert f["modulus_extrapolated_n_per_m"] == pytest.approx(young, abs=0.05)
        assert max(abs(s["lateral_pressure_bar"]) for s in f["states"]) < 1e-3
    for t in d["tubes"]:
        flat = d["flat_sheet"][t["flat_sheet_axis"]]
        assert t["flat_sheet_stiffness_ev_per_a"] == pytest.approx(
            2 * math.pi * t["radius_a"] * flat["modulus_extrapolated_n_per_m"] / EV_PER_A2_TO_N_PER_M,
            rel=1e-12)


def test_stiffness_approaches_the_flat_sheet_for_large_radii():
    tubes = {(t["n"], t["m"]): t for t in load(NAME)["tubes"]}
    ratio = {nm: t["stiffness_extrapolated_over_flat_sheet"] for nm, t in tubes.items()}
    # curvature stiffens the wall: monotone in R for the armchair tubes, 1 + O(1/R^2)
    assert ratio[5, 5] > ratio[10, 10] > ratio[20, 20] > ratio[40, 40] > 1.0
    assert ratio[40, 40] == pytest.approx(1.0, abs=5e-3)
    # the compression non-linearity of a large tube is the flat sheet's own
    for s in tubes[40, 40]["states"]:
        assert s["secant_over_flat_sheet"] == pytest.approx(1.0, abs=6e-3)


# ---- a tiny run through LAMMPS (skipped without it)


@needs_lmp
def test_tiny_run_has_the_fixture_schema(tmp_path):
    from cntqc_calib.fixtures.common import Context, write_json_atomic
    from cntqc_calib.fixtures.tube_strain import tube_strain_fixture
    from cntqc_calib.lammps import lammps_info

    ctx = Context(lammps_info(), tmp_path / "work", "pytest", "test")
    got = tube_strain_fixture(ctx, "mtb-g2", tubes=((5, 5),), strains=(-0.002, 0.002), ftol=1e-8)
    write_json_atomic(tmp_path / "tiny.json", got)  # finite, serialisable
    want = load(NAME)
    assert set(got) == set(want) and got["schema"] == want["schema"]
    assert set(got["flat_sheet"]) == {"x_zigzag"}
    (t,) = got["tubes"]
    assert set(t) == TUBE_KEYS and [set(s) for s in t["states"]] == [STATE_KEYS] * 2
    assert t["stiffness_step"] == 0.002 and t["stiffness_extrapolated_ev_per_a"] is None
    ref = next(x for x in want["tubes"] if (x["n"], x["m"]) == (5, 5))
    ref_states = {s["strain"]: s for s in ref["states"]}
    for s in t["states"]:
        assert s["secant_stiffness_ev_per_a"] == pytest.approx(
            ref_states[s["strain"]]["secant_stiffness_ev_per_a"], rel=1e-4)
    assert t["central_differences"][0]["stiffness_ev_per_a"] == pytest.approx(
        next(c for c in ref["central_differences"] if c["step"] == 0.002)["stiffness_ev_per_a"],
        rel=1e-4)


@needs_lmp
def test_stock_cutoff_writes_no_tube_strain_file(tmp_path):
    assert fixtures.main(["--out", str(tmp_path / "out"), "--only", "tube_strain",
                          "--cutoff", "stock"]) == 0
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
