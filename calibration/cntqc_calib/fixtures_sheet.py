"""Flat-sheet fixtures: the relaxed sheet, homogeneous finite strains (frozen and relaxed inner
shift) and the small-strain 2D moduli."""

from __future__ import annotations

import numpy as np

from .fixtures_common import (
    ETOL, EV_PER_A2_TO_N_PER_M, FTOL_EV_PER_A, Context, SheetReference, log, stress_2d,
)
from .fixtures_geometry import (
    SQRT3, STOCK_RCMIN_A, bond_lengths, bond_vectors_a, check_homogeneous_state, deformation_gradient,
    dump_configuration, inner_shift, sheet_supercell, write_lammps_data,
)
from .fixtures_lmp import run_deck

RELAX_DECK = "fixture_sheet_relax.lmp"
STATE_DECK = "fixture_sheet_state.lmp"

#: Bond length the relaxation starts from (deliberately not the answer).
START_BOND_A = 1.42

#: Homogeneous states of `sheet_strains_<cutoff>.json`: (label, exx, eyy, gxy).
STRAIN_STATES = (
    ("uniaxial_x_+2%", 0.02, 0.0, 0.0),
    ("uniaxial_x_+10%", 0.10, 0.0, 0.0),
    ("uniaxial_x_-5%", -0.05, 0.0, 0.0),
    ("uniaxial_y_+5%", 0.0, 0.05, 0.0),
    ("uniaxial_y_+10%", 0.0, 0.10, 0.0),
    ("uniaxial_y_-10%", 0.0, -0.10, 0.0),
    ("biaxial_+5%", 0.05, 0.05, 0.0),
    ("biaxial_+10%", 0.10, 0.10, 0.0),
    ("biaxial_-5%", -0.05, -0.05, 0.0),
    ("simple_shear_+5%", 0.0, 0.0, 0.05),
    ("simple_shear_-10%", 0.0, 0.0, -0.10),
    ("pure_shear_5%", 0.05, -0.05, 0.0),
    ("mixed_a", 0.03, -0.02, 0.04),
    ("mixed_b", 0.08, 0.05, -0.06),
    ("mixed_compressive", -0.08, -0.04, 0.03),
    ("small", 1.0e-3, -2.0e-3, 5.0e-4),
)

#: Finite-difference steps of the moduli (each also with the opposite sign), halving so that
#: Richardson extrapolation applies.
MODULI_STEPS = (1.0e-4, 5.0e-5, 2.5e-5)
#: Strain directions of the moduli: unit (exx, eyy, gxy) per mode.
MODULI_MODES = {
    "x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "biaxial": (1.0, 1.0, 0.0),
    "shear": (0.0, 0.0, 1.0),
}


def _sheet_data(ctx: Context, sheet, path, comment):
    write_lammps_data(
        path, sheet.positions, (0.0, sheet.lx, 0.0, sheet.ly, -ctx.lz_a / 2, ctx.lz_a / 2),
        comment,
    )


def relax_sheet(ctx: Context, cutoff: str) -> SheetReference:
    """Relax the periodic sheet (box isotropically in-plane, atoms) and rebuild the ideal
    lattice at the relaxed bond length: the reference configuration of every sheet fixture."""
    d = ctx.run_dir(cutoff, "sheet")
    start = sheet_supercell(START_BOND_A, ctx.nx, ctx.ny)
    _sheet_data(ctx, start, d / "start.data", f"cntqc flat sheet {ctx.nx}x{ctx.ny} a={START_BOND_A}")
    res = run_deck(
        ctx.lmp_info.executable, RELAX_DECK,
        {"data": d / "start.data", "potential": ctx.potential(cutoff).path, "dump": d / "relaxed.dump",
         "ftol": FTOL_EV_PER_A, "etol": ETOL},
        d, "relax",
    )
    v = res.values
    a_x = v["lx_a"] / (ctx.nx * SQRT3)
    a_y = v["ly_a"] / (ctx.ny * 3.0)
    if abs(a_x - a_y) > 1e-12:
        raise RuntimeError(f"box/relax couple xy lost the cell shape: {a_x} vs {a_y}")
    sheet = sheet_supercell(a_x, ctx.nx, ctx.ny)
    _sheet_data(ctx, sheet, d / "reference.data", f"cntqc relaxed flat sheet a0={a_x:.17g}")
    return SheetReference(sheet, v["energy_per_atom_ev"], d / "reference.data", ctx.lz_a, res)


def sheet_fixture(ctx: Context, cutoff: str) -> dict:
    ref = ctx.sheet_reference(cutoff)
    v = ref.relax.values
    bonds = bond_lengths(*dump_configuration(ref.relax.log.parent / "relaxed.dump"), 1.8)
    a0 = ref.sheet.a0
    if len(bonds) != 3 * ref.sheet.n_atoms // 2:
        raise RuntimeError(f"relaxed sheet has {len(bonds)} bonds, expected {3 * ref.sheet.n_atoms // 2}")
    log(f"  a0 = {a0:.12f} A, E = {ref.energy_per_atom_ev:.12f} eV/atom")
    return {
        "schema": "cntqc.fixture.sheet_relaxed.v1",
        "description": "Relaxed flat periodic graphene sheet (box relaxed isotropically in-plane "
        "with fix box/relax x 0 y 0 couple xy, then atoms), REBO-II.",
        "cutoff": cutoff,
        "bond_length_a": a0,
        "energy_per_atom_ev": ref.energy_per_atom_ev,
        "lattice_constant_a": SQRT3 * a0,
        "area_per_atom_a2": ref.sheet.area_per_atom,
        "supercell": _supercell(ctx, ref),
        "checks": {
            "bond_length_min_a": float(bonds.min()),
            "bond_length_max_a": float(bonds.max()),
            "bond_length_from_ly_a": v["ly_a"] / (3.0 * ctx.ny),
            "pe_atom_spread_ev": v["pe_atom_max_ev"] - v["pe_atom_min_ev"],
            "stress_residual_n_per_m": _stress(v, "", ref.lz_a),
            "fmax_ev_per_a": v["fmax_ev_per_a"],
        },
        "provenance": ctx.provenance(cutoff, [RELAX_DECK], [ref.relax], v["fmax_ev_per_a"]),
    }


def _supercell(ctx: Context, ref: SheetReference) -> dict:
    return {
        "cell": "orthogonal 4-atom cell lx = sqrt(3) a0, ly = 3 a0; atoms (0,0), "
        "(sqrt3/2 a0, a0/2), (sqrt3/2 a0, 3 a0/2), (0, 2 a0); x zigzag, y armchair",
        "nx": ctx.nx, "ny": ctx.ny, "n_atoms": ref.sheet.n_atoms,
        "lx_a": ref.sheet.lx, "ly_a": ref.sheet.ly, "lz_a": ref.lz_a,
        "boundary": "p p p (sheet at z = 0, lz of vacuum)",
    }


def _stress(v: dict, prefix: str, lz: float) -> dict:
    return {c: stress_2d(v[f"{prefix}p{c}_bar"], lz) for c in ("xx", "yy", "xy")}


def pk2_from_cauchy(sigma: dict, F: np.ndarray) -> dict:
    """Second Piola-Kirchhoff 2D stress S = J F^-1 sigma F^-T (per reference length)."""
    s = np.array([[sigma["xx"], sigma["xy"]], [sigma["xy"], sigma["yy"]]])
    Fi = np.linalg.inv(F)
    S = np.linalg.det(F) * Fi @ s @ Fi.T
    return {"xx": float(S[0, 0]), "yy": float(S[1, 1]), "xy": float(0.5 * (S[0, 1] + S[1, 0]))}


def evaluate_state(ctx: Context, cutoff: str, exx: float, eyy: float, gxy: float, tag: str) -> dict:
    """Frozen and relaxed inner shift at the homogeneous deformation (exx, eyy, gxy)."""
    ref = ctx.sheet_reference(cutoff)
    F = deformation_gradient(exx, eyy, gxy)
    geometry = check_homogeneous_state(ref.sheet, F)
    d = ctx.run_dir(cutoff, "states")
    res = run_deck(
        ctx.lmp_info.executable, STATE_DECK,
        {"data": ref.data_file, "potential": ctx.potential(cutoff).path,
         "exx": repr(exx), "eyy": repr(eyy), "gxy": repr(gxy),
         "dump": d / f"{tag}.dump", "ftol": FTOL_EV_PER_A, "etol": ETOL},
        d, tag,
    )
    v = res.values
    out = {"exx": exx, "eyy": eyy, "gxy": gxy, "deformation_gradient": F.tolist()}
    for kind in ("frozen", "relaxed"):
        sigma = _stress(v, f"{kind}.", v["lz_a"])
        out[f"energy_per_atom_{kind}_ev"] = v[f"{kind}.energy_per_atom_ev"]
        out[f"stress_{kind}_n_per_m"] = sigma
        out[f"stress_pk2_{kind}_n_per_m"] = pk2_from_cauchy(sigma, F)
        out[f"pressure_{kind}_bar"] = {c: v[f"{kind}.p{c}_bar"] for c in ("xx", "yy", "xy")}
        out[f"pe_atom_spread_{kind}_ev"] = v[f"{kind}.pe_atom_max_ev"] - v[f"{kind}.pe_atom_min_ev"]
    out["fmax_relaxed_ev_per_a"] = v["relaxed.fmax_ev_per_a"]
    pos, box = dump_configuration(d / f"{tag}.dump.relaxed")
    eta, spread = inner_shift(ref.sheet.positions, pos, ref.sheet.sublattice, F, box)
    predicted = np.linalg.norm((bond_vectors_a(ref.sheet.a0) + eta) @ F.T, axis=1)
    # every bond family holds n_atoms / 2 bonds
    expected = np.sort(np.repeat(predicted, ref.sheet.n_atoms // 2))
    measured = bond_lengths(pos, box, 1.9)
    if len(measured) != len(expected) or np.abs(measured - expected).max() > 1e-8:
        raise RuntimeError(f"state {tag}: the relaxed bonds are not F (A_m + eta)")
    if predicted.max() >= STOCK_RCMIN_A:
        raise RuntimeError(f"state {tag}: a relaxed bond reaches the stock switching zone")
    out["inner_shift_relaxed_a"] = eta.tolist()
    out["inner_shift_spread_a"] = spread
    out["bond_lengths_frozen_a"] = geometry["bond_lengths_a"]
    out["bond_lengths_relaxed_a"] = predicted.tolist()
    out["second_neighbour_min_frozen_a"] = geometry["second_neighbour_min_a"]
    out["shortest_period_a"] = geometry["shortest_period_a"]
    out["_result"] = res
    return out


def _strip(state: dict) -> dict:
    return {k: v for k, v in state.items() if not k.startswith("_")}


def strains_fixture(ctx: Context, cutoff: str) -> dict:
    ref = ctx.sheet_reference(cutoff)
    states, results = [], [ref.relax]
    for label, exx, eyy, gxy in STRAIN_STATES:
        s = evaluate_state(ctx, cutoff, exx, eyy, gxy, f"strain_{len(states):02d}")
        results.append(s["_result"])
        states.append({"label": label, **_strip(s)})
        log(f"  {label:>18}: frozen {s['energy_per_atom_frozen_ev']:.9f}, relaxed "
            f"{s['energy_per_atom_relaxed_ev']:.9f} eV/atom, fmax {s['fmax_relaxed_ev_per_a']:.1e}")
    return {
        "schema": "cntqc.fixture.sheet_strains.v1",
        "description": "Homogeneous in-plane deformations F = [[1+exx, gxy], [0, 1+eyy]] of the "
        "relaxed periodic sheet: frozen (affine atoms, run 0) and relaxed (atoms minimised at "
        "fixed box) energies and 2D stresses.",
        "cutoff": cutoff,
        "reference": {
            "bond_length_a": ref.sheet.a0, "energy_per_atom_ev": ref.energy_per_atom_ev,
            "area_per_atom_a2": ref.sheet.area_per_atom, "supercell": _supercell(ctx, ref),
        },
        "conventions": CONVENTIONS,
        "states": states,
        "provenance": ctx.provenance(cutoff, [RELAX_DECK, STATE_DECK], results,
                                     max(s["fmax_relaxed_ev_per_a"] for s in states)),
    }


CONVENTIONS = {
    "deformation": "x' = (1+exx) x + gxy y, y' = (1+eyy) y on reference coordinates; box lx' = "
    "(1+exx) lx, ly' = (1+eyy) ly, tilt xy = gxy ly",
    "stress": "Cauchy 2D stress (force per current length), sigma_ij = -p_ij * lz * 1e-5 N/m "
    "with p in bar (LAMMPS metal) and lz the box height in A; tension positive",
    "stress_pk2": "S = J F^-1 sigma F^-T (per reference length), N/m",
    "inner_shift": "eta = F^-1 (<u_B> - <u_A>), u = x - F X, in reference coordinates (A): the "
    "relaxed bond vectors of an A atom are F (A_m + eta), A_m = (+-sqrt3/2 a0, a0/2), (0, -a0)",
    "energy": "pe/atom averaged over all atoms (eV/atom)",
}


def _richardson(values: list[float]) -> dict:
    """Central differences at halving steps h, h/2, h/4: error C0 + b h + c h^2 (the g spline
    is only C2 at 120 degrees, so a first-order term survives central differencing)."""
    c1, c2, c4 = values
    r1a, r1b = 2 * c2 - c1, 2 * c4 - c2
    r2 = (4 * r1b - r1a) / 3
    return {"first_order": r1b, "second_order": r2, "estimate_error": abs(r2 - r1b)}


def moduli_fixture(ctx: Context, cutoff: str) -> dict:
    ref = ctx.sheet_reference(cutoff)
    omega = ref.sheet.area_per_atom
    e0 = ref.energy_per_atom_ev
    states, results = [], [ref.relax]
    table = {}
    for mode, (ux, uy, ug) in MODULI_MODES.items():
        for h in MODULI_STEPS:
            for sign in (1.0, -1.0):
                s = evaluate_state(
                    ctx, cutoff, sign * h * ux, sign * h * uy, sign * h * ug,
                    f"mod_{mode}_{h:.1e}_{'p' if sign > 0 else 'm'}",
                )
                results.append(s["_result"])
                table[(mode, h, sign)] = s
                states.append({"mode": mode, "step": sign * h, **_strip(s)})
    log(f"  {len(states)} small-strain states evaluated")
    out = {}
    for kind in ("relaxed", "frozen"):
        def dsig(mode, comp, h):
            p, m = table[(mode, h, 1.0)], table[(mode, h, -1.0)]
            return (p[f"stress_{kind}_n_per_m"][comp] - m[f"stress_{kind}_n_per_m"][comp]) / (2 * h)

        def d2w(mode, h):
            p, m = table[(mode, h, 1.0)], table[(mode, h, -1.0)]
            e = p[f"energy_per_atom_{kind}_ev"] + m[f"energy_per_atom_{kind}_ev"] - 2 * e0
            return e / (h * h * omega) * EV_PER_A2_TO_N_PER_M

        fd = []
        for h in MODULI_STEPS:
            wb = d2w("biaxial", h)
            c11e, c22e = d2w("x", h), d2w("y", h)
            fd.append({
                "step": h,
                "stress": {
                    "c11": dsig("x", "xx", h), "c12": dsig("x", "yy", h),
                    "c21": dsig("y", "xx", h), "c22": dsig("y", "yy", h),
                    "c66": dsig("shear", "xy", h),
                },
                "energy": {"c11": c11e, "c22": c22e, "c12": (wb - c11e - c22e) / 2,
                           "c66": d2w("shear", h)},
            })
        extrap = {
            src: {k: _richardson([row[src][k] for row in fd]) for k in fd[0][src]}
            for src in ("stress", "energy")
        }
        c11 = extrap["stress"]["c11"]["second_order"]
        c12 = extrap["stress"]["c12"]["second_order"]
        block = {
            "c11_n_per_m": c11,
            "c12_n_per_m": c12,
            "c22_n_per_m": extrap["stress"]["c22"]["second_order"],
            "c66_n_per_m": extrap["stress"]["c66"]["second_order"],
            "young_2d_n_per_m": (c11 * c11 - c12 * c12) / c11,
            "poisson": c12 / c11,
            "isotropy_check_c66_minus_half_c11_minus_c12_n_per_m":
                extrap["stress"]["c66"]["second_order"] - 0.5 * (c11 - c12),
            "finite_differences": fd,
            "richardson": extrap,
        }
        r = fd[0]["stress"]
        block["at_step_1e-4"] = {
            "c11_n_per_m": r["c11"], "c12_n_per_m": r["c12"],
            "young_2d_n_per_m": (r["c11"] ** 2 - r["c12"] ** 2) / r["c11"],
            "poisson": r["c12"] / r["c11"],
        }
        out[kind] = block
        log(f"  {kind}: C11 {c11:.4f}, C12 {c12:.4f} N/m, Y {block['young_2d_n_per_m']:.4f} N/m, "
            f"nu {block['poisson']:.5f}")
    return {
        "schema": "cntqc.fixture.moduli.v1",
        "description": "Small-strain 2D moduli of the relaxed sheet, with inner relaxation "
        "('relaxed') and with the affine inner shift ('frozen'), from central finite differences "
        "of the Cauchy 2D stress at steps 1e-4, 5e-5, 2.5e-5 and Richardson extrapolation to "
        "zero step (second order, error model C0 + b h + c h^2); energy second differences "
        "(per reference area) as a check.",
        "cutoff": cutoff,
        "definitions": {
            "c11": "d sigma_xx / d exx (uniaxial F = diag(1+e, 1))",
            "c12": "d sigma_yy / d exx (c21 = d sigma_xx / d eyy, the same by symmetry)",
            "c22": "d sigma_yy / d eyy",
            "c66": "d sigma_xy / d gxy (simple shear)",
            "energy": "c11 = d2W/dexx2, c22 = d2W/deyy2, c12 = (d2W/de2 (biaxial exx = eyy = e) "
            "- c11 - c22) / 2, c66 = d2W/dgxy2, W = E_atom / area_per_atom",
            "young_2d_n_per_m": "(c11^2 - c12^2) / c11",
            "poisson": "c12 / c11",
            "values": "Richardson extrapolation (second order) of the stress-based differences",
        },
        "reference": {"bond_length_a": ref.sheet.a0, "energy_per_atom_ev": e0,
                      "area_per_atom_a2": omega},
        "relaxed": out["relaxed"],
        "frozen": out["frozen"],
        "states": states,
        "provenance": ctx.provenance(cutoff, [RELAX_DECK, STATE_DECK], results,
                                     max(s["fmax_relaxed_ev_per_a"] for s in states)),
    }
