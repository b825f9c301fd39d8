"""Axial compression of an open-ended tube with held end slabs (`swcnt_compression`): the
atomistic reference of the shell solver's compression scene (PHYSICS.md sections 6 and 7).

The deck (`fixture_compression.lmp`) takes any list of coaxial walls; only the (5,5) SWCNT is
generated now. Every path is run twice: `perfect` (the tube as built, so only round-off can
break its symmetry) and `perturbed` (a 1e-3 A lateral probe in the shape of the first clamped
Euler mode added to every step's starting guess, which a stable state removes again).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .fixtures_common import ETOL, Context, log
from .fixtures_geometry import CUTOFF_A, read_dump_series
from .fixtures_lmp import LoggedDeckResult, run_logged_deck
from .fixtures_multiwall import coaxial_tube, wall_geometry

COMPRESSION_DECK = "fixture_compression.lmp"

SWCNT_WALLS = ((5, 5),)
PERIODS = 24
SLAB_A = 1.5
STRAIN_STEP = 0.0025
MAX_STRAIN = 0.12
POST_DROP_STRAIN = 0.02
HARD_MAX_STRAIN = 0.20
#: A force drop: the compressive force falls by more than this fraction from one step to the
#: next (forces below DROP_MIN_FORCE_EV_PER_A never count).
DROP_FRACTION = 0.05
DROP_MIN_FORCE_EV_PER_A = 0.1
STIFFNESS_MAX_STRAIN = 0.01
FTOL_FREE_EV_PER_A = 1.0e-10
FTOL_STEP_EV_PER_A = 1.0e-8
CG_MAX_ITER = 10000
POST_DROP_MAX_ITER = 2000
PERTURBATION_A = 1.0e-3
PATHS = {"perfect": 0.0, "perturbed": PERTURBATION_A}
#: No atom may lie within this distance (A, along z) of a slab boundary, so that the slabs
#: do not depend on round-off.
SLAB_MARGIN_A = 0.1
#: Energy changes below this (eV) between steps are not drops; paths agree below it.
ENERGY_TOL_EV = 1.0e-6
#: Pairs this close to the 2.0 A step cutoff (A) pin the minimiser on the discontinuity.
NEAR_CUTOFF_A = 0.02
#: Axial bin width of the centreline (A): about one armchair period.
CENTRELINE_BIN_A = 2.5


@dataclass
class CompressionPath:
    deck: LoggedDeckResult
    free: dict  # CNTQC_FREE fields
    slabs: dict  # CNTQC_SLABS fields
    steps: list[dict]
    done: dict


NOTES = [
    "Delayed symmetric buckling: the perfect tube stays straight on an unstable branch until "
    "round-off breaks its symmetry, so its buckling_strain is late and depends on round-off "
    "(it moved by one step when only the tube's position in the box changed). The straight "
    "tube stops being stable at perturbed.departure_strain, where the perturbed path leaves "
    "the perfect one.",
    "MTB-G2's step cutoff: once the buckled tube kinks, atoms of the collapsing wall meet near "
    "2.0 A (pairs_near_cutoff, bonds_formed), where the energy is discontinuous. Such steps "
    "may never reach ftol (converged = false) and their energies then depend on the iteration "
    "caps: beyond first_unconverged_strain the path is indicative only.",
    "strain is measured on L0, which includes the two rigid slabs; the deforming length is "
    "slabs.free_length_a.",
]


# ---- analysis (pure numpy)


def force_drops(forces, fraction: float = DROP_FRACTION,
                min_force: float = DROP_MIN_FORCE_EV_PER_A) -> list[int]:
    """Indices k > 0 with F_k < (1 - fraction) F_{k-1} and F_{k-1} > min_force."""
    f = np.asarray(forces, dtype=float)
    return [k for k in range(1, len(f)) if f[k - 1] > min_force and f[k] < (1.0 - fraction) * f[k - 1]]


def buckling_point(strains, forces, fraction: float = DROP_FRACTION) -> dict | None:
    """The step before the first force drop, or None without a drop."""
    drops = force_drops(forces, fraction)
    if not drops:
        return None
    k = drops[0] - 1
    return {"index": k, "strain": float(strains[k]), "force_ev_per_a": float(forces[k]),
            "force_after_ev_per_a": float(forces[k + 1])}


def stiffness(strains, forces, max_strain: float = STIFFNESS_MAX_STRAIN) -> tuple[float, float]:
    """Least-squares line F = k strain + c over strain <= max_strain: (k, c)."""
    s, f = np.asarray(strains, dtype=float), np.asarray(forces, dtype=float)
    sel = s <= max_strain + 1e-12
    if sel.sum() < 2:
        raise ValueError(f"need two steps at strain <= {max_strain} for the stiffness")
    k, c = np.polyfit(s[sel], f[sel], 1)
    return float(k), float(c)


def energy_drops(strains, energies, tol: float = ENERGY_TOL_EV) -> list[dict]:
    """Steps whose energy is below the previous step's by more than tol."""
    return [{"strain": float(strains[k]), "drop_ev": float(energies[k - 1] - energies[k])}
            for k in range(1, len(energies)) if energies[k] < energies[k - 1] - tol]


def pair_set(xyz: np.ndarray, cutoff: float) -> set[tuple[int, int]]:
    """Index pairs (i < j) closer than cutoff (no periodic images)."""
    d = np.sqrt(((xyz[:, None, :] - xyz[None, :, :]) ** 2).sum(-1))
    i, j = np.nonzero(np.triu(d < cutoff, 1))
    return set(zip(i.tolist(), j.tolist()))


def near_cutoff_pairs(xyz: np.ndarray, cutoff: float = CUTOFF_A, width: float = NEAR_CUTOFF_A) -> int:
    d = np.sqrt(((xyz[:, None, :] - xyz[None, :, :]) ** 2).sum(-1))
    return int(np.triu(np.abs(d - cutoff) < width, 1).sum())


def centreline_deflection(xyz: np.ndarray, held_bottom: np.ndarray, held_top: np.ndarray,
                          bin_a: float = CENTRELINE_BIN_A) -> float:
    """Largest xy distance of the centroid of an axial bin of atoms from the line through the
    centroids of the two held slabs (which never move sideways)."""
    a, b = xyz[held_bottom].mean(axis=0), xyz[held_top].mean(axis=0)
    z = xyz[:, 2]
    n = max(1, int(round((z.max() - z.min()) / bin_a)))
    edges = np.linspace(z.min(), z.max() + 1e-9, n + 1)
    worst = 0.0
    for lo, hi in zip(edges, edges[1:]):
        sel = (z >= lo) & (z < hi)
        if not sel.any():
            continue
        c = xyz[sel].mean(axis=0)
        t = (c[2] - a[2]) / (b[2] - a[2])
        worst = max(worst, float(np.hypot(*(c[:2] - (a[:2] + t * (b[:2] - a[:2]))))))
    return worst


# ---- runs


def run_path(ctx: Context, cutoff: str, run_dir: Path, tag: str, data: Path, n_walls: int, *,
             perturbation_a: float, slab_a: float = SLAB_A, strain_step: float = STRAIN_STEP,
             max_strain: float = MAX_STRAIN, post_drop_strain: float = POST_DROP_STRAIN,
             hard_max_strain: float = HARD_MAX_STRAIN, ftol: float = FTOL_STEP_EV_PER_A,
             ftol_free: float = FTOL_FREE_EV_PER_A) -> CompressionPath:
    dump = run_dir / f"{tag}.dump"
    dump.unlink(missing_ok=True)  # the deck appends
    res = run_logged_deck(ctx.lmp_info.executable, COMPRESSION_DECK, {
        "data": data, "potential": ctx.potential(cutoff).path, "n_walls": n_walls, "vdw": 0,
        "slab_a": slab_a, "strain_step": strain_step, "max_strain": max_strain,
        "post_drop_strain": post_drop_strain, "hard_max_strain": hard_max_strain,
        "drop_fraction": DROP_FRACTION, "drop_min_force": DROP_MIN_FORCE_EV_PER_A,
        "perturbation_a": perturbation_a, "etol": ETOL, "ftol": ftol, "ftol_free": ftol_free,
        "cg_max_iter": CG_MAX_ITER, "fire_max_iter": CG_MAX_ITER,
        "post_drop_max_iter": POST_DROP_MAX_ITER, "dump": dump,
    }, run_dir, tag)
    free, slabs = res.one("CNTQC_FREE"), res.one("CNTQC_SLABS")
    records = res.all("CNTQC_RECORD")
    frames = read_dump_series(dump)
    if len(frames) != len(records) or not records:
        raise RuntimeError(f"{dump}: {len(frames)} frames for {len(records)} CNTQC_RECORD lines")
    _check_slabs(free, slabs, slab_a, res.log)
    xyz0 = np.c_[frames[0]["x"], frames[0]["y"], frames[0]["z"]]
    bottom = xyz0[:, 2] < free["z_min_a"] + slab_a
    top = xyz0[:, 2] > free["z_max_a"] - slab_a
    bonds0 = pair_set(xyz0, CUTOFF_A)
    steps = []
    for rec, fr in zip(records, frames):
        xyz = np.c_[fr["x"], fr["y"], fr["z"]]
        bonds = pair_set(xyz, CUTOFF_A)
        expected = rec["strain"] * free["length_a"]
        if abs(rec["top_displacement_a"] - expected) > 1e-8:
            raise RuntimeError(f"{res.log}: step {rec['step']} moved the top slab by "
                               f"{rec['top_displacement_a']} A, not strain * L0 = {expected} A")
        steps.append({
            "strain": rec["strain"],
            "energy_ev": rec["energy_ev"],
            "force_top_ev_per_a": rec["force_top_ev_per_a"],
            "force_bottom_ev_per_a": rec["force_bottom_ev_per_a"],
            "top_displacement_a": rec["top_displacement_a"],
            "converged": bool(rec["converged"]),
            "fmax_ev_per_a": rec["fmax_ev_per_a"],
            "iterations": rec["iterations"],
            "bonds": len(bonds),
            "bonds_formed": len(bonds - bonds0),
            "bonds_broken": len(bonds0 - bonds),
            "pairs_near_cutoff": near_cutoff_pairs(xyz),
            "centreline_deflection_a": centreline_deflection(xyz, bottom, top),
        })
    return CompressionPath(res, free, slabs, steps, res.parsed.done.fields)


def _check_slabs(free: dict, slabs: dict, slab_a: float, where) -> None:
    lo, hi = free["z_min_a"] + slab_a, free["z_max_a"] - slab_a
    gaps = {"bottom slab's top atom": lo - slabs["bottom_face_a"],
            "lowest free atom": slabs["bottom_next_a"] - lo,
            "top slab's lowest atom": slabs["top_face_a"] - hi,
            "highest free atom": hi - slabs["top_next_a"]}
    for what, gap in gaps.items():
        if gap < SLAB_MARGIN_A:
            raise RuntimeError(f"{where}: the {what} lies {gap:.3f} A from the {slab_a} A slab "
                               f"boundary (< {SLAB_MARGIN_A} A): choose another slab_a")


def summarise(steps: list[dict]) -> dict:
    strains = [s["strain"] for s in steps]
    forces = [s["force_top_ev_per_a"] for s in steps]
    k, c = stiffness(strains, forces)
    b = buckling_point(strains, forces)
    return {
        "buckling_strain": b["strain"] if b else None,
        "buckling_force_ev_per_a": b["force_ev_per_a"] if b else None,
        "force_after_drop_ev_per_a": b["force_after_ev_per_a"] if b else None,
        "force_drop_strains": [strains[i] for i in force_drops(forces)],
        "stiffness_ev_per_a": k,
        "stiffness_intercept_ev_per_a": c,
        "energy_drops": energy_drops(strains, [s["energy_ev"] for s in steps]),
        "first_unconverged_strain": next((s["strain"] for s in steps if not s["converged"]), None),
        "first_new_bond_strain": next((s["strain"] for s in steps if s["bonds_formed"]), None),
    }


def energy_force_mismatch(steps: list[dict], length_a: float, min_energy_ev: float = 1.0) -> float:
    """The force is the derivative of the recorded energy: the trapezoid integral of
    force_top dDelta over the leading run of converged steps against energy_ev, the largest
    relative deviation over the steps with energy_ev above min_energy_ev (0 if none)."""
    worst, work = 0.0, 0.0
    for a, b in zip(steps, steps[1:]):
        if not (a["converged"] and b["converged"]):
            break
        work += 0.5 * (a["force_top_ev_per_a"] + b["force_top_ev_per_a"]) \
            * (b["strain"] - a["strain"]) * length_a
        if b["energy_ev"] > min_energy_ev:
            worst = max(worst, abs(work - b["energy_ev"]) / b["energy_ev"])
    return worst


def swcnt_compression_fixture(ctx: Context, cutoff: str, *, walls=SWCNT_WALLS,
                              periods: int = PERIODS, max_strain: float = MAX_STRAIN,
                              paths: dict = PATHS) -> dict:
    ref = ctx.sheet_reference(cutoff)
    a0 = ref.sheet.a0
    d = ctx.run_dir(cutoff, "compression")
    tube = coaxial_tube(walls, periods, a0, periodic=False)
    data = tube.write_data(d / "tube.data")
    runs = {name: run_path(ctx, cutoff, d, name, data, tube.n_walls, perturbation_a=amp,
                           max_strain=max_strain)
            for name, amp in paths.items()}
    main = runs["perfect"]
    l0 = main.free["length_a"]
    free_frame = read_dump_series(d / "perfect.dump")[0]
    xyz0 = np.c_[free_frame["x"], free_frame["y"], free_frame["z"]]
    types0 = free_frame["type"].astype(int)
    geometry = wall_geometry(xyz0, types0, walls)
    z0 = xyz0[:, 2]
    middle = np.abs(z0 - 0.5 * (z0.min() + z0.max())) < 0.25 * (z0.max() - z0.min())
    for g, mid in zip(geometry, wall_geometry(xyz0[middle], types0[middle], walls)):
        g["radius_middle_a"] = mid["radius_a"]
    blocks = {}
    for name, run in runs.items():
        if abs(run.free["energy_ev"] - main.free["energy_ev"]) > ENERGY_TOL_EV:
            raise RuntimeError(f"path {name}: free relaxation differs from the perfect path's")
        s = summarise(run.steps)
        log(f"  {name}: buckling at strain {s['buckling_strain']}, stiffness "
            f"{s['stiffness_ev_per_a']:.3f} eV/A, {len(run.steps)} steps "
            f"({sum(not x['converged'] for x in run.steps)} unconverged), stop: {run.done['reason']}")
        pre = [x for x in run.steps if s["buckling_strain"] is None
               or x["strain"] <= s["buckling_strain"]]
        blocks[name] = {**s, "stop_reason": run.done["reason"],
                        "energy_force_mismatch_rel": energy_force_mismatch(pre, l0),
                        "steps": run.steps}
    out_main = blocks.pop("perfect")
    perturbed = {}
    if "perturbed" in blocks:
        pb = blocks.pop("perturbed")
        dep = next((p["strain"] for p, q in zip(pb["steps"], out_main["steps"])
                    if abs(p["energy_ev"] - q["energy_ev"]) > ENERGY_TOL_EV), None)
        perturbed = {"perturbed": {"perturbation_a": paths["perturbed"],
                                   "departure_strain": dep, **pb}}
    results = [ref.relax] + [r.deck for r in runs.values()]
    fmax_conv = max(s["fmax_ev_per_a"] for r in runs.values() for s in r.steps if s["converged"])
    slabs = main.slabs
    return {
        "schema": "cntqc.fixture.swcnt_compression.v1",
        "description": "Axial compression of an open-ended (bare armchair edges, no hydrogen) "
        "tube, not periodic along z, REBO-II. The tube is first relaxed with free ends; then "
        "the atoms within slab_a of either end (by z) are held rigidly (fix setforce 0 0 0) and "
        "the top slab is moved down in steps of strain_step * L0 (displace_atoms; the free "
        "atoms start each step from the linearly interpolated increment), minimising at every "
        "step from the previous state. Top-level steps: the perfect tube (the protocol as "
        "specified); `perturbed`: the same with a lateral probe on every step's starting guess.",
        "cutoff": cutoff,
        "reference": {"bond_length_a": a0, "energy_per_atom_ev": ref.energy_per_atom_ev},
        "walls": geometry,
        "atoms": len(tube.positions),
        "periods": periods,
        "built_length_a": float(tube.positions[:, 2].max() - tube.positions[:, 2].min()),
        "relaxed_length_a": l0,
        "radius_a": geometry[0]["radius_a"] if len(walls) == 1 else [g["radius_a"] for g in geometry],
        "free_energy_ev": main.free["energy_ev"],
        "free_energy_per_atom_ev": main.free["energy_ev"] / len(tube.positions),
        "slab_a": SLAB_A,
        "slabs": {"bottom_atoms": slabs["bottom_atoms"], "top_atoms": slabs["top_atoms"],
                  "free_atoms": slabs["free_atoms"],
                  "bottom_boundary_a": main.free["z_min_a"] + SLAB_A,
                  "top_boundary_a": main.free["z_max_a"] - SLAB_A,
                  "z_min_a": main.free["z_min_a"], "z_max_a": main.free["z_max_a"],
                  "free_length_a": slabs["top_face_a"] - slabs["bottom_face_a"]},
        "protocol": {
            "strain_step": STRAIN_STEP, "max_strain": max_strain,
            "post_drop_strain": POST_DROP_STRAIN, "hard_max_strain": HARD_MAX_STRAIN,
            "ftol_free_ev_per_a": FTOL_FREE_EV_PER_A, "ftol_step_ev_per_a": FTOL_STEP_EV_PER_A,
            "etol": ETOL, "cg_max_iter": CG_MAX_ITER, "fire_max_iter": CG_MAX_ITER,
            "post_drop_max_iter": POST_DROP_MAX_ITER,
            "minimiser": "CG (min_modify norm max line quadratic), FIRE if CG stopped short of "
            "ftol; after the first force drop each capped at post_drop_max_iter iterations",
            "first_guess": "free atoms moved by the step times (z - bottom face) / (top face - "
            "bottom face) of the held slabs' inner faces",
            "stop": "at max_strain, extended to post_drop_strain past the first force drop, "
            "never beyond hard_max_strain",
        },
        "definitions": {
            "strain": "Delta / L0: Delta = total downward displacement of the top slab, L0 = "
            "relaxed_length_a = max z - min z of the atoms of the free-ended relaxed tube",
            "energy_ev": "total potential energy minus free_energy_ev (the relaxed free-ended "
            "tube, which is also the clamped state at strain 0)",
            "force_top_ev_per_a": "z component of the REBO-II force summed over the held top "
            "slab, before fix setforce zeroes it (f_ID[3]); positive in compression; equals "
            "dE/dDelta at a converged step",
            "force_bottom_ev_per_a": "the same for the bottom slab (-force_top at a converged "
            "step)",
            "buckling_strain": f"strain of the last step before the first force drop, a drop "
            f"being a step whose force_top_ev_per_a is below (1 - {DROP_FRACTION}) times the "
            f"previous step's (previous above {DROP_MIN_FORCE_EV_PER_A} eV/A); null without one",
            "stiffness_ev_per_a": f"least-squares slope of force_top_ev_per_a against strain "
            f"(with intercept) over the steps with strain <= {STIFFNESS_MAX_STRAIN}",
            "energy_drops": f"steps whose energy_ev is below the previous step's by more than "
            f"{ENERGY_TOL_EV} eV (drop_ev = previous - this)",
            "converged": "largest force component of the free atoms <= ftol_step_ev_per_a",
            "bonds": f"atom pairs closer than the {CUTOFF_A} A cutoff; bonds_formed / "
            "bonds_broken relative to strain 0",
            "pairs_near_cutoff": f"pairs within {NEAR_CUTOFF_A} A of the {CUTOFF_A} A step "
            "cutoff: there the MTB-G2 energy is discontinuous and the minimiser cannot converge",
            "centreline_deflection_a": f"largest xy distance of the centroid of a "
            f"{CENTRELINE_BIN_A} A axial bin of atoms from the line through the two slabs' "
            "centroids (Euler-type lateral buckling)",
            "radius_a": "mean distance of the relaxed free tube's atoms from its axis (z through "
            "their xy centroid), ends included; radius_middle_a: the same over the middle half "
            "of the length",
            "departure_strain": f"first strain at which the perturbed path's energy differs from "
            f"the perfect path's by more than {ENERGY_TOL_EV} eV",
            "energy_force_mismatch_rel": "largest relative difference between energy_ev and the "
            "trapezoid integral of force_top_ev_per_a over the top slab's displacement, over the "
            "converged steps up to buckling_strain with energy_ev > 1 eV",
            "perturbation_a": "amplitude a of the lateral probe a (1 - cos 2 pi s) / 2 along x, "
            "s = fractional height between the slab faces, added to the free atoms' starting "
            "guess at every step",
        },
        "notes": NOTES,
        **out_main,
        **perturbed,
        "provenance": ctx.provenance(
            cutoff, [COMPRESSION_DECK], results, fmax_conv,
            minimiser={"style": "cg, min_modify norm max line quadratic; fire if cg stopped short",
                       "ftol_ev_per_a": FTOL_STEP_EV_PER_A,
                       "ftol_free_ev_per_a": FTOL_FREE_EV_PER_A,
                       "fmax_reached_note": "over converged steps; unconverged steps are "
                       "flagged per step"}),
    }
