"""Relaxed periodic single-wall (n, m) tubes: axial period and radius after relaxing the atoms
and the axial box length, against the ideal rolled sheet of bond length a0."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .fixtures_common import ETOL, FTOL_EV_PER_A, Context, log
from .fixtures_geometry import (
    MIN_PERIOD_A, atoms_per_period, ideal_period, ideal_radius, radius_stats,
    read_dump, write_lammps_data,
)
from .fixtures_lmp import run_deck

TUBE_DECK = "fixture_tube_relax.lmp"

#: (n, m): armchair, zigzag and chiral, radii 3.1 to 20.7 A, at most 560 atoms.
TUBES = (
    (5, 5), (8, 0), (6, 4), (10, 5), (10, 10), (12, 6), (17, 0), (15, 15), (26, 0), (20, 10),
    (30, 30), (40, 20),
)
#: Vacuum between the tube and its periodic images in x and y (A).
VACUUM_A = 10.0
#: Shortest axial box: a margin above MIN_PERIOD_A.
MIN_LENGTH_A = MIN_PERIOD_A + 1.0


def kind(n: int, m: int) -> str:
    return "armchair" if n == m else "zigzag" if m == 0 else "chiral"


def build_tube(n: int, m: int, a0: float) -> tuple[np.ndarray, int, float]:
    """ASE's (n, m) tube of bond a0 with enough periods that the axial box exceeds
    MIN_LENGTH_A: (positions, n_periods, box length)."""
    from ase.build import nanotube

    period = ideal_period(n, m, a0)
    n_periods = max(1, math.ceil(MIN_LENGTH_A / period))
    atoms = nanotube(n, m, length=n_periods, bond=a0)
    length = float(atoms.cell[2, 2])
    if abs(length - n_periods * period) > 1e-9 or len(atoms) != n_periods * atoms_per_period(n, m):
        raise RuntimeError(f"ASE ({n},{m}) tube does not match the ideal period/atom count")
    return atoms.get_positions(), n_periods, length


def relax_tube(
    ctx: Context, cutoff: str, n: int, m: int, a0: float, e_sheet: float, subdir: str = "tubes",
) -> tuple[dict, object, Path]:
    """The `tubes` protocol for one (n, m) tube in `<workdir>/<cutoff>/<subdir>`: (record,
    deck result, dump of the relaxed configuration)."""
    d = ctx.run_dir(cutoff, subdir)
    pos, n_periods, length = build_tube(n, m, a0)
    r_ideal = ideal_radius(n, m, a0)
    r_built, sd_built, _ = radius_stats(pos)
    if abs(r_built - r_ideal) > 1e-9:
        raise RuntimeError(f"ASE ({n},{m}) radius {r_built} differs from |C_h|/2pi = {r_ideal}")
    width = 2 * r_ideal + 2 * VACUUM_A
    pos = pos + [width / 2, width / 2, 0.0]
    tag = f"tube_{n}_{m}"
    write_lammps_data(d / f"{tag}.data", pos, (0.0, width, 0.0, width, 0.0, length),
                      f"cntqc ({n},{m}) tube, {n_periods} periods, bond {a0:.17g}")
    res = run_deck(
        ctx.lmp_info.executable, TUBE_DECK,
        {"data": d / f"{tag}.data", "potential": ctx.potential(cutoff).path,
         "dump": d / f"{tag}.dump", "ftol": FTOL_EV_PER_A, "etol": ETOL},
        d, tag,
    )
    v = res.values
    dump = read_dump(d / f"{tag}.dump")
    xyz = np.c_[dump["columns"]["x"], dump["columns"]["y"], dump["columns"]["z"]]
    r, r_sd, _ = radius_stats(xyz)
    lz = v["lz_a"]
    bonds = _tube_bonds(xyz, lz)
    if len(bonds) != 3 * len(xyz) // 2:
        raise RuntimeError(f"relaxed ({n},{m}) tube has {len(bonds)} bonds, expected {3 * len(xyz) // 2}")
    # axial force equivalent of the residual pressure: -pzz * (box cross-section), eV/A
    bar_a3_to_ev = 1.0e5 * 1.0e-30 / 1.602176634e-19  # 1 bar * 1 A^3 in eV
    rec = {
        "n": n, "m": m, "kind": kind(n, m),
        "n_atoms": len(xyz), "n_periods": n_periods, "atoms_per_period": atoms_per_period(n, m),
        "ideal_period_a": length / n_periods,
        "relaxed_period_a": lz / n_periods,
        "axial_stretch": lz / length,
        "ideal_radius_a": r_ideal,
        "radius_a": r,
        "radius_std_a": r_sd,
        "circumferential_stretch": r / r_ideal,
        "energy_per_atom_ev": v["energy_per_atom_ev"],
        "energy_per_atom_unrelaxed_ev": v["initial.energy_per_atom_ev"],
        "strain_energy_per_atom_ev": v["energy_per_atom_ev"] - e_sheet,
        "strain_energy_times_radius2_ev_a2": (v["energy_per_atom_ev"] - e_sheet) * r * r,
        "bond_length_min_a": float(bonds.min()),
        "bond_length_max_a": float(bonds.max()),
        "residual": {
            "fmax_ev_per_a": v["fmax_ev_per_a"],
            "pzz_bar": v["pzz_bar"],
            "axial_force_ev_per_a": -v["pzz_bar"] * v["lx_a"] * v["ly_a"] * bar_a3_to_ev,
            "pe_atom_spread_ev": v["pe_atom_max_ev"] - v["pe_atom_min_ev"],
        },
    }
    return rec, res, d / f"{tag}.dump"


def _tube_bonds(xyz: np.ndarray, lz: float, rmax: float = 1.9) -> np.ndarray:
    """Pair distances below rmax, nearest image along the periodic axis z only."""
    d = xyz[None, :, :] - xyz[:, None, :]
    d[..., 2] -= lz * np.round(d[..., 2] / lz)
    r = np.sqrt((d**2).sum(-1))[np.triu_indices(len(xyz), 1)]
    return np.sort(r[r < rmax])


def tubes_fixture(ctx: Context, cutoff: str) -> dict:
    ref = ctx.sheet_reference(cutoff)
    a0, e_sheet = ref.sheet.a0, ref.energy_per_atom_ev
    tubes, results = [], [ref.relax]
    for n, m in TUBES:
        rec, res, _ = relax_tube(ctx, cutoff, n, m, a0, e_sheet)
        tubes.append(rec)
        results.append(res)
        log(f"  ({n},{m}) {rec['n_atoms']} atoms: R {rec['radius_a']:.6f} A "
            f"(x{rec['circumferential_stretch']:.6f}), period x{rec['axial_stretch']:.6f}, "
            f"E {rec['energy_per_atom_ev']:.9f} eV/atom, fmax {rec['residual']['fmax_ev_per_a']:.1e}")
    return {
        "schema": "cntqc.fixture.tubes.v1",
        "description": "Relaxed periodic single-wall tubes (atoms and axial box length, fix "
        "box/relax z 0, alternated with atoms-only minimisation), built by "
        "ase.build.nanotube(n, m, length=n_periods, bond=a0), axis along z.",
        "cutoff": cutoff,
        "reference": {"bond_length_a": a0, "energy_per_atom_ev": e_sheet},
        "definitions": {
            "ideal_radius_a": "|C_h| / (2 pi), |C_h| = sqrt(3) a0 sqrt(n^2 + n m + m^2)",
            "radius_a": "mean distance of the atoms from the axis (z through the xy centroid)",
            "radius_std_a": "population standard deviation of those distances",
            "circumferential_stretch": "radius_a / ideal_radius_a",
            "ideal_period_a": "translational period sqrt(3) |C_h| / gcd(2n+m, 2m+n) at bond a0",
            "axial_stretch": "relaxed period / ideal period",
            "strain_energy_per_atom_ev": "energy_per_atom_ev minus the relaxed flat sheet's",
        },
        "tubes": tubes,
        "provenance": ctx.provenance(cutoff, [TUBE_DECK], results,
                                     max(t["residual"]["fmax_ev_per_a"] for t in tubes)),
    }
