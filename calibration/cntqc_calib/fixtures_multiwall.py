"""Coaxial multi-wall tubes for the shell (quasi-continuum) solver's fixtures, and the relaxed
periodic (5,5)/(10,10) DWCNT with the shell solver's inter-wall law (`dwcnt_vdw`).

Intra-wall: REBO-II. Inter-wall: the tapered Lennard-Jones of `vdw_table` as a LAMMPS pair
table between atoms of different walls (one atom type per wall), none within a wall. REBO-II
acts on all atoms, but walls 3.4 A apart never come within its 2.0 A cutoff of each other; the
generator checks the closest inter-wall distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .fixtures_common import ETOL, FTOL_EV_PER_A, Context, log
from .fixtures_geometry import (
    CUTOFF_A, atoms_per_period, ideal_period, ideal_radius, radius_stats, read_dump,
    write_lammps_data,
)
from .fixtures_lmp import LoggedDeckResult, run_logged_deck
from .vdw_table import Table, TaperedLJ, pair_energy, write_table

MULTIWALL_DECK = "fixture_multiwall_relax.lmp"

DWCNT_WALLS = ((5, 5), (10, 10))
DWCNT_PERIODS = 24
#: Vacuum between the outer wall and the box faces in x and y (A): above the LJ cutoff.
VACUUM_A = 12.0
#: Relaxation cycles (box + atoms, then atoms alone), as for the single-wall tubes.
CYCLES = 4
#: The pair table: points evenly spaced in r^2 from TABLE_R_MIN_A to the cutoff.
TABLE_POINTS = 20000
TABLE_R_MIN_A = 2.0
#: The relaxed state is re-evaluated once with this many points ...
DENSE_TABLE_POINTS = 200000
#: ... and with the exact pair sum; the table must reproduce both to this relative error.
TABLE_TOLERANCE_REL = 1.0e-6
#: Walls closer than this would let REBO-II bond across the gap (A).
MIN_INTERWALL_A = CUTOFF_A + 0.5
#: 1 bar * 1 A^3 in eV.
BAR_A3_TO_EV = 1.0e5 * 1.0e-30 / 1.602176634e-19


@dataclass(frozen=True)
class CoaxialTube:
    """Coaxial walls built by `ase.build.nanotube`, axis along z through the xy box centre."""

    walls: tuple[tuple[int, int], ...]
    periods: int
    a0: float
    positions: np.ndarray  # (N, 3), A
    types: np.ndarray  # (N,), wall index 1.. (innermost first)
    period_a: float
    length_a: float  # periods * period: the axial box of a periodic tube
    box: tuple[float, float, float, float, float, float]
    periodic: bool

    @property
    def n_walls(self) -> int:
        return len(self.walls)

    def write_data(self, path: Path) -> Path:
        kind = "periodic" if self.periodic else "open-ended"
        write_lammps_data(path, self.positions, self.box,
                          f"cntqc {kind} tube walls {list(self.walls)}, {self.periods} periods, "
                          f"bond {self.a0:.17g}; atom type = wall", types=self.types)
        return Path(path)


def coaxial_tube(walls, periods: int, a0: float, *, periodic: bool,
                 vacuum_a: float = VACUUM_A) -> CoaxialTube:
    """`periods` axial periods of each (n, m) wall at bond a0. The walls must share their
    axial period (e.g. all armchair). The atoms ASE places at z = L are the periodic images of
    the ring at z = 0 and are wrapped there, so an open tube ends in whole rings (bare
    edges); `periodic` = False gives a finite box with vacuum_a beyond each end."""
    from ase.build import nanotube

    walls = tuple(tuple(int(k) for k in w) for w in walls)
    if periods < 1 or not walls:
        raise ValueError(f"need at least one wall and one period, got {walls}, {periods}")
    period = ideal_period(*walls[0], a0)
    for w in walls[1:]:
        if abs(ideal_period(*w, a0) - period) > 1e-9:
            raise ValueError(f"walls {walls[0]} and {w} have axial periods {period:.6f} and "
                             f"{ideal_period(*w, a0):.6f} A: coaxial walls must be commensurate")
    radii = [ideal_radius(*w, a0) for w in walls]
    if sorted(radii) != radii:
        raise ValueError(f"walls {walls} must be listed from the innermost out")
    length = periods * period
    parts, types = [], []
    for k, (n, m) in enumerate(walls, start=1):
        atoms = nanotube(n, m, length=periods, bond=a0)
        if len(atoms) != periods * atoms_per_period(n, m) or abs(atoms.cell[2, 2] - length) > 1e-9:
            raise RuntimeError(f"ASE ({n},{m}) tube does not match the ideal period/atom count")
        pos = atoms.get_positions()
        pos[:, :2] -= pos[:, :2].mean(axis=0)
        pos[:, 2] -= length * np.floor(pos[:, 2] / length + 1e-9)
        parts.append(pos)
        types += [k] * len(pos)
    pos = np.vstack(parts)
    width = 2.0 * (radii[-1] + vacuum_a)
    pos[:, :2] += 0.5 * width
    if periodic:
        box = (0.0, width, 0.0, width, 0.0, length)
    else:
        box = (0.0, width, 0.0, width, pos[:, 2].min() - vacuum_a, pos[:, 2].max() + vacuum_a)
    return CoaxialTube(walls, periods, a0, pos, np.array(types), period, length, box, periodic)


def wall_geometry(xyz: np.ndarray, types: np.ndarray, walls) -> list[dict]:
    """Per wall: atoms, mean distance from the wall's own axis (z through its xy centroid) and
    the population standard deviation of that distance."""
    out = []
    for k, (n, m) in enumerate(walls, start=1):
        r, sd, axis = radius_stats(xyz[types == k])
        out.append({"n": n, "m": m, "atoms": int((types == k).sum()), "radius_a": r,
                    "radius_std_a": sd, "axis_xy_a": [float(axis[0]), float(axis[1])]})
    return out


def min_interwall_distance(xyz: np.ndarray, types: np.ndarray, period_z: float | None) -> float:
    best = np.inf
    for i in range(1, int(types.max()) + 1):
        for j in range(i + 1, int(types.max()) + 1):
            d = xyz[types == i][:, None, :] - xyz[types == j][None, :, :]
            if period_z is not None:
                d[..., 2] -= period_z * np.round(d[..., 2] / period_z)
            best = min(best, float(np.sqrt((d * d).sum(-1)).min()))
    return best


@dataclass
class RelaxedState:
    deck: LoggedDeckResult
    result: dict  # the CNTQC_RESULT fields
    xyz: np.ndarray
    types: np.ndarray
    pe_atom: np.ndarray
    data_out: Path


def relax_multiwall(ctx: Context, cutoff: str, run_dir: Path, tag: str, data: Path,
                    n_walls: int, table: Table | None, *, relax: bool = True,
                    ftol: float = FTOL_EV_PER_A, cycles: int = CYCLES) -> RelaxedState:
    """Run the multi-wall deck (vdW on when `table` is given) and read its final state."""
    variables = {
        "data": data, "potential": ctx.potential(cutoff).path, "n_walls": n_walls,
        "vdw": int(table is not None), "relax": int(relax), "ftol": ftol, "etol": ETOL,
        "cycles": cycles, "dump": run_dir / f"{tag}.dump",
        "data_out": run_dir / f"{tag}.relaxed.data",
    }
    if table is not None:
        variables.update({"table_file": table.path, "table_keyword": table.keyword,
                          "table_points": table.points, "vdw_cut": repr(table.r_max_a)})
    res = run_logged_deck(ctx.lmp_info.executable, MULTIWALL_DECK, variables, run_dir, tag)
    d = read_dump(run_dir / f"{tag}.dump")
    c = d["columns"]
    return RelaxedState(res, res.one("CNTQC_RESULT"), np.c_[c["x"], c["y"], c["z"]],
                        c["type"].astype(int), c["c_pe_atom"], run_dir / f"{tag}.relaxed.data")


def _walls_block(state: RelaxedState, walls, law: TaperedLJ | None) -> tuple[list[dict], dict]:
    """Per-wall records with REBO-II energies, and the checks of the energy split.

    A wall's REBO-II energy is the sum of its atoms' pe/atom minus its share of the pair
    table's energy: LAMMPS gives each atom of a pair half of the pair's energy, and table pairs
    always join two walls, so the share is half of the LJ energy of every wall pair it is in
    (computed here by the exact pair sum, which the table matches to 1e-6 or better)."""
    lz = state.result["lz_a"]
    recs = wall_geometry(state.xyz, state.types, walls)
    share = np.zeros(len(walls))
    pair_sums = {}
    if law is not None:
        for i in range(len(walls)):
            for j in range(i + 1, len(walls)):
                e = pair_energy(state.xyz[state.types == i + 1], state.xyz[state.types == j + 1],
                                law, lz)
                pair_sums[f"{i + 1}-{j + 1}"] = e
                share[i] += 0.5 * e
                share[j] += 0.5 * e
    for k, rec in enumerate(recs):
        pe = float(state.pe_atom[state.types == k + 1].sum())
        rec["rebo_energy_ev"] = pe - float(share[k])
        rec["rebo_energy_ev_per_atom"] = rec["rebo_energy_ev"] / rec["atoms"]
    checks = {
        "rebo_split_residual_ev": sum(r["rebo_energy_ev"] for r in recs)
        - state.result["rebo_energy_ev"],
        "vdw_exact_pair_sum_ev": sum(pair_sums.values()),
        "vdw_exact_pair_sums_ev": pair_sums,
    }
    return recs, checks


def _spacings(recs: list[dict]) -> list[float]:
    return [b["radius_a"] - a["radius_a"] for a, b in zip(recs, recs[1:])]


def _residual(state: RelaxedState) -> dict:
    r = state.result
    return {"fmax_ev_per_a": r["fmax_ev_per_a"], "pzz_bar": r["pzz_bar"],
            "axial_force_ev_per_a": -r["pzz_bar"] * r["lx_a"] * r["ly_a"] * BAR_A3_TO_EV}


def _check_tube(state: RelaxedState, tube: CoaxialTube, what: str) -> float:
    from .fixtures_tubes import _tube_bonds

    lz = state.result["lz_a"]
    for k in range(1, tube.n_walls + 1):
        xyz = state.xyz[state.types == k]
        bonds = _tube_bonds(xyz, lz)
        if len(bonds) != 3 * len(xyz) // 2:
            raise RuntimeError(f"{what}: wall {k} has {len(bonds)} bonds below 1.9 A, expected "
                               f"{3 * len(xyz) // 2}")
    dmin = min_interwall_distance(state.xyz, state.types, lz) if tube.n_walls > 1 else np.inf
    if dmin < MIN_INTERWALL_A:
        raise RuntimeError(f"{what}: walls {dmin:.3f} A apart, within REBO-II reach "
                           f"({MIN_INTERWALL_A} A): inter-wall REBO bonds could form")
    return dmin


def dwcnt_vdw_fixture(ctx: Context, cutoff: str, *, walls=DWCNT_WALLS,
                      periods: int = DWCNT_PERIODS, ftol: float = FTOL_EV_PER_A,
                      cycles: int = CYCLES, table_points: int = TABLE_POINTS,
                      dense_points: int = DENSE_TABLE_POINTS) -> dict:
    ref = ctx.sheet_reference(cutoff)
    a0 = ref.sheet.a0
    d = ctx.run_dir(cutoff, "dwcnt_vdw")
    tube = coaxial_tube(walls, periods, a0, periodic=True)
    data = tube.write_data(d / "dwcnt.data")
    law = TaperedLJ()
    table = write_table(d / "vdw.table", law, table_points, TABLE_R_MIN_A)
    results = [ref.relax]

    coupled = relax_multiwall(ctx, cutoff, d, "coupled", data, tube.n_walls, table,
                              ftol=ftol, cycles=cycles)
    results.append(coupled.deck)
    dmin = _check_tube(coupled, tube, "DWCNT with LJ")
    recs, checks = _walls_block(coupled, walls, law)
    e_vdw = coupled.result["vdw_energy_ev"]

    dense = write_table(d / "vdw_dense.table", law, dense_points, TABLE_R_MIN_A)
    again = relax_multiwall(ctx, cutoff, d, "dense_table", coupled.data_out, tube.n_walls, dense,
                            relax=False)
    results.append(again.deck)
    e_dense = again.result["vdw_energy_ev"]
    err = {"dense_table": abs(e_vdw - e_dense) / abs(e_dense),
           "exact_pair_sum": abs(e_vdw - checks["vdw_exact_pair_sum_ev"]) / abs(e_dense)}
    if max(err.values()) > TABLE_TOLERANCE_REL:
        raise RuntimeError(f"pair table ({table_points} points) misses the LJ energy by "
                           f"{err} (relative); the limit is {TABLE_TOLERANCE_REL}")

    isolated = relax_multiwall(ctx, cutoff, d, "isolated", data, tube.n_walls, None,
                               ftol=ftol, cycles=cycles)
    results.append(isolated.deck)
    _check_tube(isolated, tube, "DWCNT without LJ")
    iso_recs, iso_checks = _walls_block(isolated, walls, None)

    own = []
    for k, w in enumerate(walls, start=1):
        single = coaxial_tube([w], periods, a0, periodic=True)
        sdata = single.write_data(d / f"wall{k}.data")
        st = relax_multiwall(ctx, cutoff, d, f"wall{k}_alone", sdata, 1, None, ftol=ftol,
                             cycles=cycles)
        results.append(st.deck)
        _check_tube(st, single, f"wall {w} alone")
        (rec,), _ = _walls_block(st, [w], None)
        rec["length_a"] = st.result["lz_a"]
        rec["residual"] = _residual(st)
        own.append(rec)

    length = coupled.result["lz_a"]
    out_spacing = _spacings(recs)
    radii = ", ".join(f"{r['radius_a']:.6f}" for r in recs)
    log(f"  LJ: R {radii} A, spacing "
        f"{out_spacing[0]:.6f} A, L {length:.6f} A, E_vdw {e_vdw:.6f} eV; "
        f"isolated spacing {_spacings(iso_recs)[0]:.6f} A, L {isolated.result['lz_a']:.6f} A; "
        f"table error {max(err.values()):.1e}")
    fmax = max(s.result["fmax_ev_per_a"] for s in (coupled, isolated))
    fmax = max([fmax] + [r["residual"]["fmax_ev_per_a"] for r in own])
    return {
        "schema": "cntqc.fixture.dwcnt_vdw.v1",
        "description": "Relaxed periodic coaxial DWCNT: REBO-II within each wall, the shell "
        "solver's tapered Lennard-Jones between the walls (LAMMPS pair_style hybrid/overlay rebo "
        "table, the table only between the two atom types). Atoms and the axial box length "
        "relaxed (fix box/relax z 0 couple none, alternated with atoms-only CG). Built by "
        "ase.build.nanotube(n, m, length=periods, bond=a0) per wall, axis along z. `isolated`: "
        "the same protocol without the LJ (both walls in one box, so one common axial length); "
        "`isolated_own_box`: each wall alone in its own periodic box.",
        "cutoff": cutoff,
        "reference": {"bond_length_a": a0, "energy_per_atom_ev": ref.energy_per_atom_ev},
        "lj": {
            **law.params(),
            "form": "V(r) = S(t) (C12 / r^12 - C6 / r^6), S = 1 - 10 t^3 + 15 t^4 - 6 t^5, "
            "t = (r - r_on) / (r_cut - r_on) on [r_on, r_cut]; S = 1 below r_on, V = 0 above "
            "r_cut; between atoms of different walls only",
            "table": {"points": table_points, "r_min_a": TABLE_R_MIN_A, "r_max_a": table.r_max_a,
                      "spacing": "even in r^2 (RSQ)", "force": "F = -dV/dr analytic",
                      "pair_style": f"table spline {table_points}"},
        },
        "periods": periods,
        "ideal_period_a": tube.period_a,
        "atoms": len(tube.positions),
        "walls": recs,
        "spacing_a": out_spacing[0] if len(out_spacing) == 1 else out_spacing,
        "length_a": length,
        "period_a": length / periods,
        "vdw_energy_ev": e_vdw,
        "rebo_energy_ev": coupled.result["rebo_energy_ev"],
        "total_energy_ev": coupled.result["energy_ev"],
        "residual": _residual(coupled),
        "isolated": {
            "walls": iso_recs,
            "spacing_a": _spacings(iso_recs)[0] if len(walls) == 2 else _spacings(iso_recs),
            "length_a": isolated.result["lz_a"],
            "total_energy_ev": isolated.result["energy_ev"],
            "residual": _residual(isolated),
        },
        "isolated_own_box": {
            "walls": own,
            "spacing_a": _spacings(own)[0] if len(walls) == 2 else _spacings(own),
        },
        "definitions": {
            "radius_a": "mean distance of the wall's atoms from its axis (z through the xy "
            "centroid of that wall's atoms)",
            "radius_std_a": "population standard deviation of those distances",
            "spacing_a": "outer radius_a - inner radius_a",
            "length_a": "relaxed axial box length (periods * period_a)",
            "rebo_energy_ev": "REBO-II energy of the wall: sum of its atoms' pe/atom minus half "
            "the LJ energy of each wall pair it belongs to",
            "vdw_energy_ev": "total LJ (pair table) energy between the walls, compute pair table",
            "total_energy_ev": "total potential energy (REBO-II + LJ)",
            "axial_force_ev_per_a": "-pzz * lx * ly: residual axial force of the periodic cell",
        },
        "checks": {
            **checks,
            "vdw_dense_table_ev": e_dense,
            "dense_table_points": dense_points,
            "table_relative_error": err,
            "min_interwall_distance_a": dmin,
            "isolated_rebo_split_residual_ev": iso_checks["rebo_split_residual_ev"],
            "table_warnings": [w for w in coupled.deck.warnings if "table" in w.lower()],
        },
        "provenance": ctx.provenance(
            cutoff, [MULTIWALL_DECK], results, fmax,
            pair_style="hybrid/overlay rebo table (coupled); rebo (isolated)"),
    }
