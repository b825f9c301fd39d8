"""The twisted tube fixture: the twist geometry and its periodicity on ideal tubes (no
LAMMPS), the pure helpers, the committed `tube_twist_mtb-g2.json`, the deck, and one tiny run
through the real `lmp` (a few seconds)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fixture_files import load, needs_lmp

from cntqc_calib import fixtures
from cntqc_calib.fixtures.geometry import atoms_per_period, ideal_period, radius_stats
from cntqc_calib.fixtures.tube_twist import (
    DEFINITIONS, FLAT_SHEAR_N_PER_M, PERIODS, TURNS, flat_formula, periodicity_error,
    ring_window, rotate_about_axis, torsional_rigidity, tube_shear_gradient, twist_positions,
    twist_rate, upper_triangular_equivalent, wrap_z,
)
from cntqc_calib.fixtures.tubes import build_tube

NAME = "tube_twist_mtb-g2.json"
A0 = 1.4203901072790264
EV_PER_A2_TO_N_PER_M = 16.02176634

TUBE_KEYS = {
    "n", "m", "periods", "atoms", "box_length_a", "axial_period_a", "box_lx_a", "box_ly_a",
    "axis_xy_a", "box_origin_a", "window_z_cut_a", "shortest_period_a", "untwisted", "states",
    "torsional_rigidity_second_difference_ev_a", "flat_formula_ev_a",
    "torsional_rigidity_over_flat_formula", "flat_sheet_same_shear_ev_a",
    "torsional_rigidity_over_flat_sheet_same_shear", "flat_sheet",
}
STATE_KEYS = {
    "turns_k", "twist_rad_per_a", "shear_strain_r_tau", "energy_per_atom_ev",
    "energy_per_atom_twisted_unrelaxed_ev", "mean_radius_a", "radius_std_a", "fnorm_ev_per_a",
    "fmax_ev_per_a", "axial_force_ev_per_a", "pzz_bar", "pe_atom_spread_ev",
    "periodicity_error_a", "minimize_iterations", "stopping_criterion",
    "twist_energy_per_atom_ev", "secant_rigidity_ev_a", "secant_over_flat_sheet",
    "stability_probe",
}
PROBE_KEYS = {
    "displacement_std_a", "seed", "max_iterations", "iterations", "energy_per_atom_perturbed_ev",
    "energy_change_per_atom_ev", "pe_atom_spread_ev", "radius_std_a", "fmax_ev_per_a", "stable",
}


# ---- the twist geometry (no LAMMPS)


@pytest.fixture(scope="module")
def ideal_tube():
    """ASE's ideal (5,5) tube, 12 periods, axis x = y = 0; some atoms of the ring at z = 0 sit
    at z = L - 1e-15 (the case `ring_window` exists for)."""
    pos, periods, length = build_tube(5, 5, A0, 12)
    return pos, length


def test_twist_rate_and_shear_of_the_fixture_tubes():
    for n in (5, 10, 20):
        length = PERIODS * ideal_period(n, n, A0)
        radius = 3 * A0 * n / (2 * math.pi)
        assert twist_rate(n, 1, length) * length == pytest.approx(2 * math.pi / n, rel=1e-15)
        # R tau = 3 a0 k / L = sqrt(3) k / 173 whatever n
        assert radius * twist_rate(n, 1, length) == pytest.approx(math.sqrt(3) / PERIODS, rel=1e-13)
    assert math.sqrt(3) / PERIODS == pytest.approx(0.0100, abs=2e-5)


def test_rotation_about_an_offset_axis():
    p = np.array([[3.0, 2.0, 5.0], [1.0, 4.0, -1.0]])
    q = rotate_about_axis(p, (1.0, 2.0), math.pi / 2)
    assert q == pytest.approx(np.array([[1.0, 4.0, 5.0], [-1.0, 2.0, -1.0]]), abs=1e-15)
    # one angle per point
    q = rotate_about_axis(p, (1.0, 2.0), np.array([0.0, math.pi]))
    assert q == pytest.approx(np.array([[3.0, 2.0, 5.0], [1.0, 0.0, -1.0]]), abs=1e-15)
    # the twist keeps every radius and z
    t = twist_positions(p, (1.0, 2.0), -1.0, 0.3)
    assert np.linalg.norm(t[:, :2] - [1, 2], axis=1) == pytest.approx(
        np.linalg.norm(p[:, :2] - [1, 2], axis=1), abs=1e-14)
    assert (t[:, 2] == p[:, 2]).all()


def test_ring_window_keeps_whole_rings(ideal_tube):
    pos, length = ideal_tube
    assert (pos[:, 2] > length - 1e-9).sum() > 0  # a ring split over the box faces
    w, z_cut = ring_window(pos, 0.0, length)
    spacing = math.sqrt(3) / 2 * A0
    assert z_cut == pytest.approx(-spacing / 2, abs=1e-12)
    assert w[:, 2].min() >= z_cut and w[:, 2].max() < z_cut + length
    # the same atoms, moved by whole box lengths only
    shift = (w[:, 2] - pos[:, 2]) / length
    assert np.abs(shift - np.round(shift)).max() < 1e-12
    assert (w[:, :2] == pos[:, :2]).all()
    # a bottom below the ring plane gives the gap below it
    _, z2 = ring_window(pos, 0.3, length)
    assert z2 == pytest.approx(-spacing / 2, abs=1e-12)


@pytest.mark.parametrize("turns", TURNS)
def test_twisted_ideal_tube_is_periodic(ideal_tube, turns):
    pos, length = ideal_tube
    w, _ = ring_window(pos, 0.0, length)
    check = periodicity_error(w, (0.0, 0.0), 0.0, length, 5, turns)
    assert check["identity_a"] < 1e-12 and check["set_a"] < 1e-12 and check["one_to_one"]


def test_periodicity_check_catches_bad_twists(ideal_tube):
    pos, length = ideal_tube
    w, _ = ring_window(pos, 0.0, length)
    # not a multiple of 2 pi / n over the box
    for n_wrong in (4, 6, 10):
        assert periodicity_error(w, (0.0, 0.0), 0.0, length, n_wrong, 1)["set_a"] > 0.1
    # the wrong axis
    assert periodicity_error(w, (0.05, 0.0), 0.0, length, 5, 1)["set_a"] > 1e-3
    # a ring split by the box face
    naive = wrap_z(pos, 0.0, length)
    check = periodicity_error(naive, (0.0, 0.0), 0.0, length, 5, 1)
    assert check["set_a"] > 0.1 and not check["one_to_one"]


def test_twist_is_a_simple_shear_of_the_surface(ideal_tube):
    """Bond chords of the twisted ideal tube against the flat-sheet shear F = [[1, 0], [g, 1]]
    (x along the axis): the same to O(bond / R)^2."""
    pos, length = ideal_tube
    w, _ = ring_window(pos, 0.0, length)
    r, _, _ = radius_stats(w)
    tau = twist_rate(5, 1, length)
    t = twist_positions(w, (0.0, 0.0), 0.0, tau)
    i, j = 0, int(np.argsort(np.linalg.norm(w - w[0], axis=1))[1])  # a bonded pair
    d0, d1 = w[j] - w[i], t[j] - t[i]
    ax, circ = d0[2], r * (math.atan2(w[j, 1], w[j, 0]) - math.atan2(w[i, 1], w[i, 0]))
    sheared = tube_shear_gradient(r * tau) @ [ax, circ]
    assert np.linalg.norm(d1) - np.linalg.norm(d0) == pytest.approx(
        np.linalg.norm(sheared) - math.hypot(ax, circ), rel=0.05)


def test_upper_triangular_equivalent_is_the_same_strain():
    for g in (0.01, -0.02, 0.3):
        exx, eyy, gxy = upper_triangular_equivalent(g)
        fu = np.array([[1 + exx, gxy], [0.0, 1 + eyy]])
        f = tube_shear_gradient(g)
        assert fu.T @ fu == pytest.approx(f.T @ f, abs=1e-15)
        q = f @ np.linalg.inv(fu)  # F = Q F'
        assert q @ q.T == pytest.approx(np.eye(2), abs=1e-15) and np.linalg.det(q) == pytest.approx(1.0)


def test_rigidity_of_a_quadratic_and_the_flat_formula():
    gj, atoms, length, tau = 2000.0, 3460, 428.0, 2.9e-3
    per_atom = 0.5 * gj * tau**2 * length / atoms  # E / L = GJ tau^2 / 2
    assert torsional_rigidity(-7.0 + per_atom, -7.0 + per_atom, -7.0, atoms, length, tau) == (
        pytest.approx(gj, rel=1e-9))
    assert flat_formula(3.0) == pytest.approx(
        2 * math.pi * FLAT_SHEAR_N_PER_M / EV_PER_A2_TO_N_PER_M * 27.0, rel=1e-15)
    assert FLAT_SHEAR_N_PER_M == 86.97


def test_cli_registers_tube_twist_for_mtb_g2_only():
    assert "tube_twist" in fixtures.FIXTURES
    assert fixtures.parse_args(["--out", "x", "--only", "tube_twist"]).only == ["tube_twist"]
    assert fixtures.ONLY_CUTOFFS["tube_twist"] == ("mtb-g2",)


# ---- the deck


def test_fixture_deck():
    from cntqc_calib.decks import DECK_DIR, index_variables, undefined_variables

    text = (DECK_DIR / "fixture_tube_twist.lmp").read_text()
    assert text.startswith("# cntqc fixture deck: ")
    assert undefined_variables(text) == set()
    v = index_variables(text)
    assert {"data", "potential", "ftol", "etol", "maxiter", "maxeval", "cycles", "out", "dump"} == v.keys()
    assert float(v["etol"]) == 0.0 and float(v["ftol"]) == 1e-10
    lines = [l.strip() for l in text.splitlines() if l.strip() and not l.lstrip().startswith("#")]
    styles = [k for k, l in enumerate(lines) if l.startswith("min_style")]
    assert styles and all(lines[k + 1] == "min_modify      norm max line quadratic" for k in styles)
    assert not any(l.startswith(("change_box", "fix")) for l in lines)  # the box stays fixed


# ---- the committed fixture


def test_schema_and_provenance():
    d = load(NAME)
    assert d["schema"] == "cntqc.fixture.tube_twist.v1" and d["cutoff"] == "mtb-g2"
    prov = d["provenance"]
    assert prov["cutoff"] == "mtb-g2" and len(prov["potential_sha256"]) == 64
    assert set(prov["decks"]) == {"fixture_sheet_relax.lmp", "fixture_tube_relax.lmp",
                                  "fixture_tube_twist.lmp", "fixture_sheet_state.lmp"}
    assert prov["minimiser"]["twisted_states_ftol_ev_per_a"] <= 1e-10
    assert prov["minimiser"]["fmax_reached_ev_per_a"] < 1e-10
    assert prov["tolerances"]["periodicity_a"] == 1e-9
    assert set(prov["timings_seconds"]) == {"(5,5)", "(10,10)", "(20,20)"}
    assert "generation_seconds" in prov and "git_revision" in prov and "date" in prov
    assert d["definitions"] == DEFINITIONS and d["turns"] == list(TURNS)
    assert d["flat_formula_shear_n_per_m"] == 86.97 and d["units"]["torsional_rigidity"] == "eV A"
    assert [(t["n"], t["m"]) for t in d["tubes"]] == [(5, 5), (10, 10), (20, 20)]
    for t in d["tubes"]:
        assert set(t) == TUBE_KEYS
        assert [s["turns_k"] for s in t["states"]] == d["turns"]
        for s in t["states"]:
            assert set(s) == STATE_KEYS
            assert (s["stability_probe"] is None) == (s["turns_k"] == 0)
            if s["stability_probe"]:
                assert set(s["stability_probe"]) == PROBE_KEYS


def test_stability_probes():
    """k = +-1 (shear 0.01) is a minimum for every tube, which the GJ second difference needs;
    at k = 2 (shear 0.02) the 426 A long (20,20) tube buckles in torsion: its homogeneous state
    is a saddle."""
    for t in load(NAME)["tubes"]:
        for s in t["states"]:
            p = s["stability_probe"]
            if p is None:
                continue
            assert p["displacement_std_a"] == 1e-3 and p["max_iterations"] == 1000
            assert p["energy_per_atom_perturbed_ev"] > s["energy_per_atom_ev"]
            expect_stable = not (t["n"] == 20 and s["turns_k"] == 2)
            assert p["stable"] == expect_stable, (t["n"], s["turns_k"], p)
            if p["stable"]:
                assert abs(p["energy_change_per_atom_ev"]) < 1e-11 and p["pe_atom_spread_ev"] < 1e-5
            else:
                assert p["energy_change_per_atom_ev"] < -1e-6 and p["pe_atom_spread_ev"] > 1e-3


def test_tubes_start_from_the_tube_strain_tubes():
    """173 periods relaxed by the tubes protocol are the 3-period tubes of tube_strain."""
    ref = {(t["n"], t["m"]): t for t in load("tube_strain_mtb-g2.json")["tubes"]}
    for t in load(NAME)["tubes"]:
        r = ref[t["n"], t["m"]]
        assert t["periods"] == PERIODS and t["atoms"] == PERIODS * atoms_per_period(t["n"], t["m"])
        assert t["box_length_a"] == pytest.approx(PERIODS * t["axial_period_a"], rel=1e-15)
        assert t["axial_period_a"] == pytest.approx(r["relaxed_period_a"], abs=1e-10)
        zero = t["states"][0]
        assert zero["turns_k"] == 0 and zero["twist_rad_per_a"] == 0.0
        assert zero["mean_radius_a"] == pytest.approx(r["radius_a"], abs=1e-10)
        assert zero["energy_per_atom_ev"] == pytest.approx(r["energy_per_atom_ev"], abs=1e-11)
        assert zero["energy_per_atom_ev"] == pytest.approx(t["untwisted"]["energy_per_atom_ev"], abs=1e-12)
        assert abs(t["untwisted"]["axial_force_ev_per_a"]) < 1e-6
        assert t["shortest_period_a"] > 6.0 and t["box_length_a"] > 420.0
        # the rotation axis is the box centre
        assert t["axis_xy_a"] == pytest.approx([t["box_lx_a"] / 2, t["box_ly_a"] / 2], abs=1e-9)


def test_states_converged_homogeneous_and_consistent():
    for t in load(NAME)["tubes"]:
        n, length, atoms = t["n"], t["box_length_a"], t["atoms"]
        by = {s["turns_k"]: s for s in t["states"]}
        r0, e0 = by[0]["mean_radius_a"], by[0]["energy_per_atom_ev"]
        for s in t["states"]:
            k = s["turns_k"]
            assert s["fmax_ev_per_a"] < 1e-10 and s["stopping_criterion"] == "force tolerance"
            assert s["pe_atom_spread_ev"] < 1e-9 and s["radius_std_a"] < 1e-8
            assert s["periodicity_error_a"] < 1e-9
            assert s["twist_rad_per_a"] == pytest.approx(2 * math.pi * k / (n * length), rel=1e-15)
            assert s["shear_strain_r_tau"] == pytest.approx(r0 * s["twist_rad_per_a"], rel=1e-15)
            assert s["twist_energy_per_atom_ev"] == pytest.approx(s["energy_per_atom_ev"] - e0, abs=1e-15)
            if k:
                assert abs(s["shear_strain_r_tau"]) == pytest.approx(0.01 * abs(k), rel=0.01)
                # relaxation lowers the rigidly rotated state; the radius grows; tension
                assert s["energy_per_atom_ev"] < s["energy_per_atom_twisted_unrelaxed_ev"]
                assert s["mean_radius_a"] > r0 and s["axial_force_ev_per_a"] > 0
                assert s["secant_rigidity_ev_a"] == pytest.approx(
                    2 * atoms * s["twist_energy_per_atom_ev"] / (length * s["twist_rad_per_a"] ** 2),
                    rel=1e-12)
        # mirror symmetry of the armchair tube: E(k) = E(-k)
        assert by[1]["energy_per_atom_ev"] == pytest.approx(by[-1]["energy_per_atom_ev"], abs=1e-13)
        assert by[1]["mean_radius_a"] == pytest.approx(by[-1]["mean_radius_a"], abs=1e-11)
        tau1 = by[1]["twist_rad_per_a"]
        gj = (by[1]["energy_per_atom_ev"] + by[-1]["energy_per_atom_ev"] - 2 * e0) * atoms / length / tau1**2
        assert t["torsional_rigidity_second_difference_ev_a"] == pytest.approx(gj, rel=1e-12)
        flat = 2 * math.pi * 86.97 / EV_PER_A2_TO_N_PER_M * r0**3
        assert t["flat_formula_ev_a"] == pytest.approx(flat, rel=1e-14)
        assert t["torsional_rigidity_over_flat_formula"] == pytest.approx(gj / flat, rel=1e-14)


def test_flat_sheet_at_the_same_shear():
    moduli = load("moduli_mtb-g2.json")["relaxed"]
    for t in load(NAME)["tubes"]:
        f = t["flat_sheet"]
        by = {s["turns_k"]: s for s in f["states"]}
        strains = {s["turns_k"]: s["shear_strain_r_tau"] for s in t["states"] if s["turns_k"]}
        assert {k: s["shear_strain"] for k, s in by.items()} == strains
        for s in f["states"]:
            assert s["fmax_relaxed_ev_per_a"] < 1e-10 and s["pe_atom_spread_relaxed_ev"] < 1e-9
            g = s["shear_strain"]
            assert s["deformation_gradient"] == [[1.0, 0.0], [g, 1.0]]
            assert s["secant_modulus_n_per_m"] == pytest.approx(
                2 * s["shear_energy_per_atom_ev"] / (f["area_per_atom_a2"] * g * g) * EV_PER_A2_TO_N_PER_M,
                rel=1e-12)
        # +-g alike; the secant exceeds c66 by a term linear in the strain (g spline C2 at 120)
        assert by[1]["energy_per_atom_relaxed_ev"] == pytest.approx(by[-1]["energy_per_atom_relaxed_ev"], abs=1e-14)
        c66 = moduli["c66_n_per_m"]
        assert 1.05 * c66 < f["second_difference_modulus_n_per_m"] < 1.10 * c66
        assert by[2]["secant_modulus_n_per_m"] > by[1]["secant_modulus_n_per_m"]
        r0 = t["states"][0]["mean_radius_a"]
        same = 2 * math.pi * r0**3 * f["second_difference_modulus_n_per_m"] / EV_PER_A2_TO_N_PER_M
        assert t["flat_sheet_same_shear_ev_a"] == pytest.approx(same, rel=1e-14)


def test_rigidity_approaches_the_flat_sheet_for_large_radii():
    tubes = {t["n"]: t for t in load(NAME)["tubes"]}
    same = {n: t["torsional_rigidity_over_flat_sheet_same_shear"] for n, t in tubes.items()}
    formula = {n: t["torsional_rigidity_over_flat_formula"] for n, t in tubes.items()}
    # curvature stiffens the twisted wall: monotone in R, towards 1 like 1/R^2 at large R
    assert same[5] > same[10] > same[20] > 1.0
    assert same[20] == pytest.approx(1.0, abs=0.06)
    assert (same[10] - 1) / (same[20] - 1) > 3.0
    # the flat formula at c66 also carries the sheet's 8 % at strain 0.01
    for n in tubes:
        assert formula[n] > same[n]


# ---- a tiny run through LAMMPS (skipped without it)


@needs_lmp
def test_tiny_run_has_the_fixture_schema(tmp_path):
    from cntqc_calib.fixtures.common import Context, write_json_atomic
    from cntqc_calib.fixtures.tube_twist import tube_twist_fixture
    from cntqc_calib.lammps import lammps_info

    ctx = Context(lammps_info(), tmp_path / "work", "pytest", "test")
    # 40 periods: R tau = 0.043 k
    got = tube_twist_fixture(ctx, "mtb-g2", tubes=((5, 5),), periods=40, turns=(0, 1, -1), ftol=1e-8)
    write_json_atomic(tmp_path / "tiny.json", got)  # finite, serialisable
    want = load(NAME)
    assert set(got) == set(want) and got["schema"] == want["schema"]
    (t,) = got["tubes"]
    assert set(t) == TUBE_KEYS and [set(s) for s in t["states"]] == [STATE_KEYS] * 3
    assert t["atoms"] == 800 and t["periods"] == 40
    by = {s["turns_k"]: s for s in t["states"]}
    assert by[1]["energy_per_atom_ev"] == pytest.approx(by[-1]["energy_per_atom_ev"], abs=1e-9)
    ref = want["tubes"][0]
    assert by[0]["energy_per_atom_ev"] == pytest.approx(ref["states"][0]["energy_per_atom_ev"], abs=1e-9)
    # at 4.3x the shear the same to a few per cent (the (5,5) secant falls slowly with the
    # shear: 0.974 times the committed k = +-1 value here, 0.994 at k = 2 there)
    ratio = t["torsional_rigidity_second_difference_ev_a"] / ref["torsional_rigidity_second_difference_ev_a"]
    assert ratio == pytest.approx(1.0, abs=0.05)


@needs_lmp
def test_stock_cutoff_writes_no_tube_twist_file(tmp_path):
    assert fixtures.main(["--out", str(tmp_path / "out"), "--only", "tube_twist",
                          "--cutoff", "stock"]) == 0
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
