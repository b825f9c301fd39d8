"""Small homogeneous axial strains of relaxed periodic single-wall tubes: the axial stiffness
of the exact atomistic tube against the flat sheet's 2 pi R Y_s t, and how non-linear E(strain)
is up to +-1 %.

Each tube is relaxed by the `tubes` protocol (atoms and the axial box length). Each strain
scales that box and the atoms along z by (1 + strain) and relaxes the atoms at the fixed box,
so the radius is free (uniaxial stress). The flat sheet is strained the same way along the
direction that becomes the tube axis (zigzag direction x for armchair tubes, armchair direction
y for zigzag tubes), lateral box relaxed to zero stress, so every tube number has a flat-sheet
number at the same strain beside it.
"""

from __future__ import annotations

import math

import numpy as np

from .fixtures_common import EV_PER_A2_TO_N_PER_M, Context, log
from .fixtures_geometry import MIN_PERIOD_A, radius_stats, read_dump, write_lammps_data
from .fixtures_lmp import DeckResult, run_deck
from .fixtures_tubes import TUBE_DECK, kind, relax_tube

STRAIN_DECK = "fixture_tube_strain.lmp"
#: The flat-sheet comparison reuses the tension deck, one strain per run.
SHEET_DECK = "fixture_tension.lmp"

TUBES = ((5, 5), (10, 10), (20, 20), (40, 40), (10, 0))
STRAINS = (-0.01, -0.005, -0.002, -0.0005, 0.0005, 0.002, 0.005, 0.01)

#: Force tolerance of the strained states (eV/A). Energy differences at strain 5e-4 are
#: ~5e-6 eV/atom; a residual force f leaves an energy error ~f^2 / (2 k) per degree of
#: freedom, far below 1e-15 eV here even for the soft ovalisation mode of (40, 40).
STRAIN_FTOL_EV_PER_A = 1.0e-12
STRAIN_MAXITER = 100000
#: A state is rejected above this largest force component (eV/A), or above ftol if larger.
ACCEPT_FMAX_EV_PER_A = 1.0e-10
#: ... or when the atoms are no longer equivalent: per-atom energy spread (eV), radius spread (A).
HOMOGENEOUS_PE_EV = 1.0e-9
HOMOGENEOUS_RADIUS_A = 1.0e-8
#: The eps = 0 state of the strain deck must repeat the relaxed tube's energy to this (eV/atom).
ZERO_STRAIN_AGREEMENT_EV = 1.0e-12

#: 1 bar * 1 A^3 in eV.
BAR_A3_TO_EV = 1.0e5 * 1.0e-30 / 1.602176634e-19

#: Direction of the flat sheet that becomes the tube axis, by tube kind (fixtures_geometry's
#: sheet: armchair tubes have one bond per atom along the circumference, zigzag tubes one along
#: the axis), and the (pulled, lateral) box directions of each.
SHEET_AXIS = {"armchair": "x_zigzag", "zigzag": "y_armchair"}
SHEET_DIRECTIONS = {"x_zigzag": ("x", "y"), "y_armchair": ("y", "x")}
_SHEET_COLS = "step strain pe pe_max pe_min pxx pyy pxy lx ly lz xy fmax fnorm".split()

#: What the fixture's derived fields mean (written into the JSON).
DEFINITIONS = {
    "strain": "lz / length_a - 1 (the component of F - I along the axis)",
    "length_a": "L0, axial length of the periodic cell at zero strain (relaxed box)",
    "radius_a": "mean distance of the atoms from the axis (z through the xy centroid)",
    "strain_energy_ev": "E(strain) - E(0) of the periodic cell (eV): n_atoms * (energy_per_atom_ev "
    "- the tube's energy_per_atom_ev at zero strain)",
    "secant_stiffness_ev_per_a": "2 strain_energy_ev / (L0 strain^2)",
    "central_differences.stiffness_ev_per_a": "(E(+h) + E(-h) - 2 E(0)) / (L0 h^2), E of the "
    "periodic cell in eV: d^2 E / d strain^2 / L0 at step h (the mean of the two secants)",
    "stiffness_ev_per_a": "central_differences.stiffness_ev_per_a at the smallest step "
    "(stiffness_step)",
    "axial_force_ev_per_a": "F = -pzz lx ly (bar A^2 converted to eV/A), tension positive; "
    "F = dE/dL",
    "central_differences.stiffness_from_force_ev_per_a": "(F(+h) - F(-h)) / (2 h)",
    "stiffness_extrapolated_ev_per_a": "k0 of k(h) = k0 + b h + c h^2 through the central "
    "differences of the three smallest steps (the REBO-II g spline is only C2 at 120 degrees, "
    "so k(h) has a term linear in h)",
    "flat_sheet.secant_modulus_n_per_m": "2 (E(strain) - E(0)) per atom / (area_per_atom "
    "strain^2), uniaxial stress along the axis",
    "flat_sheet.modulus_extrapolated_n_per_m": "the same extrapolation as "
    "stiffness_extrapolated_ev_per_a, of the flat sheet's central differences",
    "flat_sheet_stiffness_ev_per_a": "2 pi radius_a * flat_sheet[flat_sheet_axis]"
    ".modulus_extrapolated_n_per_m: the flat-sheet formula k = 2 pi R Y_s t",
    "secant_over_flat_sheet": "secant_stiffness_ev_per_a / (2 pi radius_a * the flat sheet's "
    "secant at the same strain)",
    "central_differences.over_flat_sheet": "the same ratio of central differences at the same "
    "step",
    "stiffness_extrapolated_over_flat_sheet": "stiffness_extrapolated_ev_per_a / "
    "flat_sheet_stiffness_ev_per_a",
}


# ---- pure helpers


def secant_stiffness(de: float, eps: float, scale: float) -> float:
    """2 dE / (scale eps^2): the secant of E = (k / 2) scale eps^2. For a tube dE is the energy
    (eV) of the periodic cell and scale its relaxed length L0 (k in eV/A); for a sheet dE is
    per atom and scale the area per atom (k in eV/A^2)."""
    return 2.0 * de / (scale * eps * eps)


def central_second_difference(de_plus: float, de_minus: float, h: float, scale: float) -> float:
    """(E(+h) + E(-h) - 2 E(0)) / (scale h^2), from dE(+-h) = E(+-h) - E(0): the mean of the two
    secants."""
    return (de_plus + de_minus) / (scale * h * h)


def symmetric_steps(strains) -> list[float]:
    """The steps h > 0 for which both +h and -h are among `strains`, increasing."""
    s = set(strains)
    return sorted(h for h in s if h > 0 and -h in s)


def extrapolate_to_zero(steps, values) -> float | None:
    """k0 of the fit k(h) = k0 + b h + c h^2 through the three smallest steps (the REBO-II g
    spline is only C2 at 120 degrees, so central differences keep an error linear in h), None
    when there are fewer than three."""
    if len(steps) < 3:
        return None
    h = np.asarray(steps[:3], dtype=float)
    return float(np.linalg.solve(np.vander(h, 3, increasing=True), np.asarray(values[:3]))[0])


def axial_force(pzz_bar: float, lx_a: float, ly_a: float) -> float:
    """Axial force (eV/A, tension positive) of a tube periodic along z: -pzz V / lz."""
    return -pzz_bar * lx_a * ly_a * BAR_A3_TO_EV


def stiffness_table(states: list[dict], energy_key: str, scale: float,
                    force_key: str | None = None) -> list[dict]:
    """Central second differences of every symmetric pair of `states` (dicts with `strain` and
    `energy_key` = E - E(0)), and the force difference (F(+h) - F(-h)) / 2h when given."""
    by = {s["strain"]: s for s in states}
    rows = []
    for h in symmetric_steps(by):
        p, m = by[h], by[-h]
        row = {"step": h, "stiffness": central_second_difference(p[energy_key], m[energy_key], h, scale)}
        if force_key:
            row["stiffness_from_force"] = (p[force_key] - m[force_key]) / (2.0 * h)
        rows.append(row)
    return rows


# ---- LAMMPS


def _data_from_dump(dump_path, data_path, comment: str) -> None:
    d = read_dump(dump_path)
    c = d["columns"]
    (x0, y0, z0) = d["origin"]
    write_lammps_data(data_path, np.c_[c["x"], c["y"], c["z"]],
                      (x0, x0 + d["lx"], y0, y0 + d["ly"], z0, z0 + d["lz"]), comment, xy=d["xy"])


def _strain_state(ctx: Context, cutoff: str, d, data, tag: str, eps: float, n_atoms: int,
                  ftol: float) -> tuple[dict, DeckResult]:
    res = run_deck(
        ctx.lmp_info.executable, STRAIN_DECK,
        {"data": data, "potential": ctx.potential(cutoff).path, "strain": repr(eps),
         "dump": d / f"{tag}.dump", "ftol": ftol, "etol": 0.0, "maxiter": STRAIN_MAXITER},
        d, tag,
    )
    v = res.values
    dump = read_dump(d / f"{tag}.dump")
    xyz = np.c_[dump["columns"]["x"], dump["columns"]["y"], dump["columns"]["z"]]
    if len(xyz) != n_atoms:
        raise RuntimeError(f"{tag}: {len(xyz)} atoms in the dump, expected {n_atoms}")
    r, r_sd, _ = radius_stats(xyz)
    state = {
        "strain": eps,
        "length_a": v["lz_a"],
        "energy_per_atom_ev": v["energy_per_atom_ev"],
        "energy_per_atom_affine_ev": v["affine.energy_per_atom_ev"],
        "radius_a": r,
        "radius_std_a": r_sd,
        "axial_force_ev_per_a": axial_force(v["pzz_bar"], v["lx_a"], v["ly_a"]),
        "pzz_bar": v["pzz_bar"],
        "fmax_ev_per_a": v["fmax_ev_per_a"],
        "pe_atom_spread_ev": v["pe_atom_max_ev"] - v["pe_atom_min_ev"],
        "minimize_iterations": sum(m["iterations"] for m in res.minimisations),
        "stopping_criterion": res.minimisations[-1]["stopping_criterion"],
    }
    if abs(v["lz_a"] - (1.0 + eps) * v["reference_lz_a"]) > 1e-12 * v["reference_lz_a"]:
        raise RuntimeError(f"{tag}: box length {v['lz_a']} is not (1 + {eps}) * {v['reference_lz_a']}")
    _accept(tag, state, ftol)
    return state, res


def _accept(tag: str, state: dict, ftol: float) -> None:
    """Refuse a state the fixture must not contain: unconverged or no longer homogeneous."""
    limit = max(ACCEPT_FMAX_EV_PER_A, ftol)
    if not state["fmax_ev_per_a"] < limit:
        raise RuntimeError(f"{tag}: largest force {state['fmax_ev_per_a']:.2e} eV/A above "
                           f"{limit:.0e}; raise maxiter or the number of minimize cycles")
    if not state["pe_atom_spread_ev"] < HOMOGENEOUS_PE_EV:
        raise RuntimeError(f"{tag}: per-atom energies spread by {state['pe_atom_spread_ev']:.2e} eV; "
                           "the strained state is not homogeneous (buckled?)")
    if state.get("radius_std_a", 0.0) >= HOMOGENEOUS_RADIUS_A:
        raise RuntimeError(f"{tag}: radii spread by {state['radius_std_a']:.2e} A; "
                           "the strained tube is not homogeneous (buckled?)")


def strain_tube(ctx: Context, cutoff: str, n: int, m: int, strains, ftol: float,
                flat: dict | None) -> tuple[dict, list[DeckResult]]:
    """The `tubes` protocol, then every strain from the relaxed tube. `flat`: the flat-sheet
    record along this tube's axis (from `strain_sheet`, same strains), or None."""
    ref = ctx.sheet_reference(cutoff)
    relaxed, relax_res, relaxed_dump = relax_tube(
        ctx, cutoff, n, m, ref.sheet.a0, ref.energy_per_atom_ev, subdir="tube_strain")
    d = ctx.run_dir(cutoff, "tube_strain", f"tube_{n}_{m}")
    data = d / "relaxed.data"
    _data_from_dump(relaxed_dump, data, f"cntqc relaxed ({n},{m}) tube, tubes protocol")
    n_atoms = relaxed["n_atoms"]
    results = [relax_res]

    zero, res = _strain_state(ctx, cutoff, d, data, "strain_0", 0.0, n_atoms, ftol)
    results.append(res)
    if abs(zero["energy_per_atom_ev"] - relaxed["energy_per_atom_ev"]) > ZERO_STRAIN_AGREEMENT_EV:
        raise RuntimeError(f"({n},{m}): the zero-strain state gives {zero['energy_per_atom_ev']!r} "
                           f"eV/atom, the relaxed tube {relaxed['energy_per_atom_ev']!r}")
    length0, radius0, e0 = zero["length_a"], zero["radius_a"], zero["energy_per_atom_ev"]
    if min(strains) <= MIN_PERIOD_A / length0 - 1.0:
        raise ValueError(f"({n},{m}): at strain {min(strains)} the {length0:.3f} A cell is "
                         f"shorter than {MIN_PERIOD_A} A; use more periods")
    # a flat-sheet modulus (N/m) times this is the flat formula's tube stiffness (eV/A)
    to_tube = 2.0 * math.pi * radius0 / EV_PER_A2_TO_N_PER_M
    flat_by_strain = {s["strain"]: s for s in flat["states"]} if flat else {}

    states = []
    for k, eps in enumerate(strains):
        s, res = _strain_state(ctx, cutoff, d, data, f"strain_{k + 1}", eps, n_atoms, ftol)
        results.append(res)
        s["strain_energy_ev"] = n_atoms * (s["energy_per_atom_ev"] - e0)
        s["secant_stiffness_ev_per_a"] = secant_stiffness(s["strain_energy_ev"], eps, length0)
        if eps in flat_by_strain:
            s["secant_over_flat_sheet"] = s["secant_stiffness_ev_per_a"] / (
                to_tube * flat_by_strain[eps]["secant_modulus_n_per_m"])
        states.append(s)

    pairs = stiffness_table(states, "strain_energy_ev", length0, "axial_force_ev_per_a")
    flat_pairs = {p["step"]: p["modulus_n_per_m"] for p in flat["central_differences"]} if flat else {}
    differences = []
    for p in pairs:
        row = {"step": p["step"], "stiffness_ev_per_a": p["stiffness"],
               "stiffness_from_force_ev_per_a": p["stiffness_from_force"]}
        if p["step"] in flat_pairs:
            row["over_flat_sheet"] = p["stiffness"] / (to_tube * flat_pairs[p["step"]])
        differences.append(row)
    k0 = extrapolate_to_zero([p["step"] for p in pairs], [p["stiffness"] for p in pairs])
    flat0 = flat["modulus_extrapolated_n_per_m"] if flat else None
    flat_k0 = to_tube * flat0 if flat0 is not None else None
    rec = {
        "n": n, "m": m, "kind": kind(n, m),
        "n_atoms": n_atoms, "n_periods": relaxed["n_periods"],
        "relaxed_period_a": length0 / relaxed["n_periods"],
        "length_a": length0,
        "radius_a": radius0,
        "energy_per_atom_ev": e0,
        "stiffness_step": pairs[0]["step"] if pairs else None,
        "stiffness_ev_per_a": pairs[0]["stiffness"] if pairs else None,
        "stiffness_extrapolated_ev_per_a": k0,
        "flat_sheet_axis": flat["axis"] if flat else None,
        "flat_sheet_stiffness_ev_per_a": flat_k0,
        "stiffness_extrapolated_over_flat_sheet":
            k0 / flat_k0 if k0 is not None and flat_k0 is not None else None,
        "central_differences": differences,
        "zero_strain": {
            "fmax_ev_per_a": zero["fmax_ev_per_a"],
            "axial_force_ev_per_a": zero["axial_force_ev_per_a"],
            "radius_std_a": zero["radius_std_a"],
            "pe_atom_spread_ev": zero["pe_atom_spread_ev"],
        },
        "states": states,
    }
    return rec, results


def strain_sheet(ctx: Context, cutoff: str, axis: str, strains, ftol: float,
                 ) -> tuple[dict, list[DeckResult]]:
    """Uniaxial stress of the flat reference sheet along `axis` (lateral box relaxed to zero
    stress), one run of the tension deck per strain, each from the reference sheet."""
    pull, lateral = SHEET_DIRECTIONS[axis]
    ref = ctx.sheet_reference(cutoff)
    d = ctx.run_dir(cutoff, "tube_strain", f"sheet_{pull}")
    len0 = {"x": ref.sheet.lx, "y": ref.sheet.ly}
    omega = ref.sheet.area_per_atom
    states, results = [], []
    for k, eps in enumerate((0.0, *strains)):
        tag = f"strain_{k}"
        (d / f"{tag}.strains").write_text(f"{eps!r}\n")
        res = run_deck(
            ctx.lmp_info.executable, SHEET_DECK,
            {"data": ref.data_file, "potential": ctx.potential(cutoff).path, "pull": pull,
             "lateral": lateral, "ref_length": repr(len0[pull]), "strains": d / f"{tag}.strains",
             "dump": d / f"{tag}.dump", "ftol": ftol, "etol": 0.0, "maxiter": STRAIN_MAXITER,
             "maxeval": 10 * STRAIN_MAXITER, "cycles": 3},
            d, tag,
        )
        results.append(res)
        row = dict(zip(_SHEET_COLS, res.table()[0]))
        s = {
            "strain": eps,
            "energy_per_atom_ev": row["pe"],
            "lateral_strain": row[f"l{lateral}"] / len0[lateral] - 1.0,
            "lateral_pressure_bar": row[f"p{lateral}{lateral}"],
            "fmax_ev_per_a": row["fmax"],
            "pe_atom_spread_ev": row["pe_max"] - row["pe_min"],
        }
        _accept(f"sheet {pull} {tag}", s, ftol)
        states.append(s)
    e0 = states[0]["energy_per_atom_ev"]
    if abs(e0 - ref.energy_per_atom_ev) > ZERO_STRAIN_AGREEMENT_EV:
        raise RuntimeError(f"sheet {pull}: zero-strain energy {e0!r} differs from the reference "
                           f"{ref.energy_per_atom_ev!r}")
    strained = states[1:]
    for s in strained:
        s["strain_energy_per_atom_ev"] = s["energy_per_atom_ev"] - e0
        s["secant_modulus_n_per_m"] = EV_PER_A2_TO_N_PER_M * secant_stiffness(
            s["strain_energy_per_atom_ev"], s["strain"], omega)
    pairs = stiffness_table(strained, "strain_energy_per_atom_ev", omega)
    pairs = [{"step": p["step"], "modulus_n_per_m": EV_PER_A2_TO_N_PER_M * p["stiffness"]}
             for p in pairs]
    out = {
        "axis": axis, "pull": pull, "lateral": lateral,
        "area_per_atom_a2": omega,
        "energy_per_atom_ev": e0,
        "modulus_extrapolated_n_per_m": extrapolate_to_zero(
            [p["step"] for p in pairs], [p["modulus_n_per_m"] for p in pairs]),
        "central_differences": pairs,
        "states": strained,
    }
    return out, results


def tube_strain_fixture(ctx: Context, cutoff: str, tubes=TUBES, strains=STRAINS,
                        ftol: float = STRAIN_FTOL_EV_PER_A) -> dict:
    strains = tuple(float(s) for s in strains)
    if 0.0 in strains or len(set(strains)) != len(strains):
        raise ValueError(f"strains {strains}: zero is the reference; give each strain once")
    ref = ctx.sheet_reference(cutoff)
    results = [ref.relax]
    sheet = {}
    for axis in sorted({SHEET_AXIS[kind(n, m)] for n, m in tubes if kind(n, m) in SHEET_AXIS}):
        sheet[axis], res = strain_sheet(ctx, cutoff, axis, strains, ftol)
        results += res
        log(f"  flat sheet along {axis}: modulus {sheet[axis]['modulus_extrapolated_n_per_m']} N/m "
            "(extrapolated)")
    tube_records = []
    for n, m in tubes:
        rec, res = strain_tube(ctx, cutoff, n, m, strains, ftol, sheet.get(SHEET_AXIS.get(kind(n, m))))
        tube_records.append(rec)
        results += res
        log(f"  ({n},{m}) {rec['n_atoms']} atoms, R {rec['radius_a']:.4f} A: "
            f"k(h={rec['stiffness_step']}) {rec['stiffness_ev_per_a']:.4f} eV/A, "
            f"extrapolated {rec['stiffness_extrapolated_ev_per_a']} eV/A")
    fmax = max([t["zero_strain"]["fmax_ev_per_a"] for t in tube_records]
               + [s["fmax_ev_per_a"] for t in tube_records for s in t["states"]]
               + [s["fmax_ev_per_a"] for v in sheet.values() for s in v["states"]])
    prov = ctx.provenance(cutoff, [TUBE_DECK, STRAIN_DECK, SHEET_DECK], results, fmax)
    prov["minimiser"]["strained_states_ftol_ev_per_a"] = ftol
    prov["minimiser"]["note"] = (
        "ftol_ev_per_a is the tubes-protocol relaxation and the reference sheet; the strained "
        "states (and their zero-strain repeat) use strained_states_ftol_ev_per_a")
    return {
        "schema": "cntqc.fixture.tube_strain.v1",
        "description": (
            "Homogeneous axial strains of relaxed periodic single-wall tubes: relaxed by the "
            "tubes protocol (fixture_tube_relax.lmp), then box and atoms scaled along z by "
            "(1 + strain) about zlo (change_box z ... remap) and the atoms relaxed at that fixed "
            "box, radius free. The flat sheet is strained along the direction that becomes the "
            "tube axis with the lateral box relaxed to zero stress (fixture_tension.lmp, one "
            "strain per run from the reference sheet)."),
        "cutoff": cutoff,
        "reference": {"bond_length_a": ref.sheet.a0, "energy_per_atom_ev": ref.energy_per_atom_ev},
        "strains": list(strains),
        "definitions": DEFINITIONS,
        "flat_sheet": sheet,
        "tubes": tube_records,
        "provenance": prov,
    }
