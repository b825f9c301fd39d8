"""Atomistic reference of `make validate` (the paper's Fig. 4): the 6 nm (5,5)/(10,10) DWCNT
compressed in LAMMPS, non-bridged and with sp3 interstitial bridges at density rho, each run
over an ensemble of seeds.

The runner is `bench_lammps.run_case` (one LAMMPS launcher; deck
`lammps_inputs/fixture_compression.lmp`): REBO-II with the MTB-G2 cutoff within the walls and
for every bridge atom, the tapered Girifalco LJ table between the two walls only (no LJ on the
bridge atom type: its two wall pairs are covalent, and an LJ term on a 1.6 A bond would be an
arbitrary repulsion), open ends, relaxed with free ends, then the atoms within 1.5 A of either
end held rigidly and 32 steps of 0.25 % strain to 8 %.

Ensemble: the seed k sets a fresh random nudge of the free atoms at every loading step
(`nudge_a` = 0.002 A per component, the QC scene's `imperfection.amplitude_a`; seed k * 1000 +
step), and, with `vary_placement`, also the bridge placement (else placement seed 1).

Bridges (PHYSICS.md sections 3 and 4, the same definitions as the QC model):
- density rho = bridges per reference graphene cell (2 atoms) of the MASTER wall, the OUTER
  wall of the pair: N = round_half_up(rho * atoms_outer / 2) (`bridge_count`);
- each bridge is the calibration builder's sp3 site (`build.preplace_sp3`): an interstitial
  bonded to the two atoms of a circumferential inner-wall bond and of an oblique+ outer-wall
  bond whose midpoints face each other (same azimuth and z), all four bonds starting at
  1.60 A (< the 2.0 A MTB-G2 step). In the ASE tubes both walls have their rings at the same
  z, where circumferential midpoints sit on the rings and oblique ones a quarter period off:
  the bridged tube therefore shifts the inner wall by a quarter period along z and drops its
  last ring (49 rings, both ends 0.615 A inside the outer wall's; `registry` in run.json),
  and rotates it so that facing pairs exist;
- sites are drawn at random (numpy default_rng(placement_seed), random sequential choice
  among the facing pairs) at least `min_spacing_a` = 6 A apart, measured on the outer wall's
  cylinder, sqrt((R_outer dphi)^2 + dz^2), and at least `end_clearance_a` = 3 A from the held
  end slabs (1.5 A from either end of the built tube);
- after the free relaxation every bridge atom must have 4 neighbours within 2.0 A (checked on
  the first dump frame; otherwise the run is a defect and is not cached).

Cache: `$CNTQC_CACHE/validate/lammps/<hash>/` (bench_lammps' input hash; made in a partial
directory and renamed when complete).

    python -m cntqc_calib.fig4_lammps nonbridged|sp3 [--seed 1] [--rho 0.01] [--np 1] [--force]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import bench_lammps as BL
from .build import BridgeSpec, _neighbours, _orientation, preplace_sp3
from .fixtures.geometry import read_dump_series, write_lammps_data
from .fixtures.multiwall import coaxial_tube

WALLS = ((5, 5), (10, 10))
PERIODS = 25
STEPS = 32
MAX_STRAIN = 0.08
NUDGE_A = 0.002
DEFAULT_RHO = 0.01
MIN_SPACING_A = 6.0
END_CLEARANCE_A = 3.0
BOND_CUTOFF_A = 2.0
#: A facing pair: bond midpoints within this distance (A) in z and along the circumference.
FACING_TOL_A = 1e-3
#: Densities at or above this are refused: the QC sp2 weakening (1 - 3 rho) vanishes there
#: and an sp3 bridge uses four wall atoms, so rho -> 1/3 is no longer a sparse bridge density.
RHO_MAX = 1.0 / 3.0
#: Far larger than the tube: the builder's minimum-image helpers then act as plain differences.
_OPEN = 1.0e9

#: `nonbridged_shifted`: a control, the bridged case's tube (inner wall a quarter period up, one
#: ring fewer) without bridges: what the registry change alone does to the curve.
CASES = ("nonbridged", "sp3", "nonbridged_shifted")
QC_SCENES = {"nonbridged": "scenes/fig4_nonbridged.json", "sp3": "scenes/fig4_sp3_calibrated.json",
             "nonbridged_shifted": "scenes/fig4_nonbridged.json"}


class BridgeError(ValueError):
    pass


def bridge_count(rho: float, master_atoms: int) -> int:
    """Bridges at density rho (per 2-atom reference cell of the master wall) on a master wall
    of `master_atoms` atoms: round_half_up(rho * master_atoms / 2). rho = 0 gives 0; rho < 0,
    rho >= 1/3, a non-finite rho, or a positive rho that rounds to no bridge raise."""
    if not math.isfinite(rho) or rho < 0.0:
        raise BridgeError(f"bridge density rho = {rho} must be finite and >= 0")
    if rho >= RHO_MAX:
        raise BridgeError(f"bridge density rho = {rho} >= 1/3 per cell is not a bridge density "
                          "(the sp2 wall weakening 1 - 3 rho vanishes); use a smaller rho")
    if master_atoms < 2 or master_atoms % 2:
        raise BridgeError(f"master wall of {master_atoms} atoms: need a positive even count")
    cells = master_atoms // 2
    n = int(math.floor(rho * cells + 0.5))
    if rho > 0.0 and n == 0:
        raise BridgeError(f"rho = {rho} on {cells} cells gives {rho * cells:.3f} bridges, which "
                          "rounds to none: use a longer tube or a larger rho")
    return n


def surface_distance(phi1, z1, phi2, z2, radius: float):
    """Distance on the cylinder of `radius`: sqrt((radius dphi)^2 + dz^2), dphi wrapped."""
    dphi = np.mod(np.asarray(phi1) - np.asarray(phi2) + np.pi, 2 * np.pi) - np.pi
    return np.hypot(radius * dphi, np.asarray(z1) - np.asarray(z2))


def choose_sites(candidates: np.ndarray, n: int, seed: int, min_spacing_a: float,
                 radius: float) -> list[int]:
    """`n` rows of `candidates` ((k, 2): phi, z) in random order (default_rng(seed)), each kept
    if at least `min_spacing_a` from every kept one on the cylinder of `radius`."""
    rng = np.random.default_rng(seed)
    kept: list[int] = []
    for k in rng.permutation(len(candidates)):
        phi, z = candidates[k]
        if all(surface_distance(phi, z, candidates[j, 0], candidates[j, 1], radius)
               >= min_spacing_a for j in kept):
            kept.append(int(k))
            if len(kept) == n:
                return kept
    raise BridgeError(f"only {len(kept)} of {n} bridge sites fit at {min_spacing_a} A spacing "
                      f"among {len(candidates)} candidates")


def _bonds(pos: np.ndarray, orientation: str) -> tuple[list[tuple[int, int]], np.ndarray]:
    nb = _neighbours(pos, _OPEN, 1.2 * 1.42 + 0.1)
    bonds = [(i, j) for i in range(len(pos)) for j in nb[i] if i < j
             and _orientation(pos, i, j, _OPEN) == orientation]
    mids = np.array([0.5 * (pos[i] + pos[j]) for i, j in bonds])
    return bonds, mids


def _rotate_z(pos: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    out = pos.copy()
    out[:, 0], out[:, 1] = c * pos[:, 0] - s * pos[:, 1], s * pos[:, 0] + c * pos[:, 1]
    return out


@dataclass
class BridgedTube:
    """An open coaxial DWCNT with sp3 interstitials (atom type n_walls + 1, ids after the
    walls). The interface `bench_lammps.prepare` expects: positions, n_walls, extra_types,
    write_data."""

    positions: np.ndarray
    types: np.ndarray
    box: tuple
    n_walls: int
    bridges: list[dict]  # per bridge: id, bonded ids, phi, z (1-based LAMMPS ids)
    placement: dict
    registry: dict
    extra_types: int = 1
    comment: str = ""

    def write_data(self, path: Path) -> Path:
        write_lammps_data(path, self.positions, self.box, self.comment, types=self.types)
        return Path(path)


def bridged_tube(rho: float = DEFAULT_RHO, seed: int = 1, *, walls=WALLS, periods: int = PERIODS,
                 a0: float = BL.A0_A, min_spacing_a: float = MIN_SPACING_A,
                 end_clearance_a: float = END_CLEARANCE_A, slab_a: float = BL.SLAB_A,
                 spec: BridgeSpec = BridgeSpec()) -> BridgedTube:
    """The Fig. 4 tube with N = bridge_count(rho, outer atoms) sp3 bridges (module docstring)."""
    if len(walls) != 2:
        raise BridgeError(f"bridged tubes have two walls, got {walls}")
    base = coaxial_tube(walls, periods, a0, periodic=False)
    centre = np.array([0.5 * (base.box[0] + base.box[1]), 0.5 * (base.box[2] + base.box[3]), 0.0])
    pos = base.positions - centre
    inner, outer = pos[base.types == 1].copy(), pos[base.types == 2].copy()
    n = bridge_count(rho, len(outer))
    # registry: inner wall a quarter period up, its top ring dropped (symmetric ends)
    shift = 0.25 * base.period_a
    inner[:, 2] += shift
    inner = inner[inner[:, 2] < outer[:, 2].max() - 1e-6]
    ib, imid = _bonds(inner, spec.sp3_inner_bond)
    ob, omid = _bonds(outer, spec.sp3_outer_bond)
    phi_i, phi_o = np.arctan2(imid[:, 1], imid[:, 0]), np.arctan2(omid[:, 1], omid[:, 0])
    r_in = float(np.hypot(inner[:, 0], inner[:, 1]).mean())
    r_out = float(np.hypot(outer[:, 0], outer[:, 1]).mean())
    # rotate the inner wall so the outer bond nearest azimuth 0, mid-length faces an inner one
    zc = 0.5 * (outer[:, 2].min() + outer[:, 2].max())
    k0 = int(np.argmin(np.abs(phi_o) + 1e-3 * np.abs(omid[:, 2] - zc)))
    same_z = np.abs(imid[:, 2] - omid[k0, 2]) < FACING_TOL_A
    if not same_z.any():
        raise BridgeError("no inner-wall bond midpoint at the z of an outer one after the shift")
    dphi = np.mod(phi_o[k0] - phi_i + np.pi, 2 * np.pi) - np.pi
    j0 = np.flatnonzero(same_z)[np.argmin(np.abs(dphi[same_z]))]
    rot = float(dphi[j0])
    inner = _rotate_z(inner, rot)
    imid = _rotate_z(imid, rot)
    phi_i = np.arctan2(imid[:, 1], imid[:, 0])
    # facing pairs, away from the held slabs
    z_lo = min(inner[:, 2].min(), outer[:, 2].min()) + slab_a + end_clearance_a
    z_hi = max(inner[:, 2].max(), outer[:, 2].max()) - slab_a - end_clearance_a
    pairs = []
    for k in range(len(ob)):
        if not z_lo <= omid[k, 2] <= z_hi:
            continue
        d = surface_distance(phi_o[k], omid[k, 2], phi_i, imid[:, 2], r_out)
        j = int(np.argmin(d))
        if d[j] < FACING_TOL_A:
            pairs.append((k, j))
    cand = np.array([[phi_o[k], omid[k, 2]] for k, _ in pairs])
    chosen = sorted(choose_sites(cand, n, seed, min_spacing_a, r_out)) if n else []
    r_mid = 0.5 * (r_in + r_out)
    sites = []
    for c in chosen:
        k, j = pairs[c]
        phi, z = cand[c]
        site = np.array([r_mid * math.cos(phi), r_mid * math.sin(phi), z])
        preplace_sp3(inner, outer, ib[j], ob[k], site, spec.sp3_bond_a)
        sites.append((site, ib[j], ob[k], float(phi), float(z)))
    n_in = len(inner)
    all_pos = np.vstack([inner, outer] + [s[0][None, :] for s in sites]) + centre
    types = np.array([1] * n_in + [2] * len(outer) + [3] * len(sites))
    bridges = []
    for b, (site, (i1, i2), (o1, o2), phi, z) in enumerate(sites):
        bid = n_in + len(outer) + b + 1
        bonded = [int(q) for q in (i1 + 1, i2 + 1, n_in + o1 + 1, n_in + o2 + 1)]
        for q in bonded:
            r = float(np.linalg.norm(all_pos[q - 1] - all_pos[bid - 1]))
            if not r < BOND_CUTOFF_A:
                raise BridgeError(f"bridge {bid}: bond to {q} starts at {r:.3f} A, not below "
                                  f"the {BOND_CUTOFF_A} A MTB-G2 cutoff")
        bridges.append({"id": bid, "bonded_ids": bonded, "phi_rad": phi, "z_a": z})
    placement = {"rho": rho, "bridges": n, "master_wall": "outer", "master_atoms": len(outer),
                 "master_cells": len(outer) // 2, "count_rule": "round_half_up(rho * cells)",
                 "placement_seed": seed, "rng": "numpy default_rng(seed).permutation, random "
                 "sequential choice", "min_spacing_a": min_spacing_a,
                 "spacing_metric": "sqrt((R_outer dphi)^2 + dz^2) on the outer wall's cylinder",
                 "end_clearance_a": end_clearance_a, "site_z_range_a": [z_lo, z_hi],
                 "candidate_sites": len(pairs), "bond_start_a": spec.sp3_bond_a,
                 "inner_bond": spec.sp3_inner_bond, "outer_bond": spec.sp3_outer_bond}
    registry = {"inner_shift_a": shift, "inner_rotation_rad": rot, "inner_rings_dropped": 1,
                "inner_atoms": n_in, "note": "inner wall shifted a quarter period along z and "
                "its top ring dropped, so circumferential inner bonds face oblique outer ones "
                "(the calibration builder's sp3 site); both inner ends lie 0.615 A inside the "
                "outer wall's"}
    comment = (f"cntqc fig4 open tube walls {list(walls)}, {periods} periods, bond {a0:.17g}, "
               f"{n} sp3 bridges (rho {rho}, seed {seed}); atom type 1 inner, 2 outer, 3 bridge")
    return BridgedTube(all_pos, types, base.box, 2, bridges, placement, registry,
                       1 if bridges else 0, comment)


def bridge_coordination(xyz: np.ndarray, bridges: list[dict],
                        cutoff: float = BOND_CUTOFF_A) -> list[dict]:
    """Per bridge atom: the ids within `cutoff` (1-based) and whether they are its 4 bonds."""
    out = []
    for b in bridges:
        d = np.linalg.norm(xyz - xyz[b["id"] - 1], axis=1)
        d[b["id"] - 1] = np.inf
        ids = sorted(int(i) + 1 for i in np.flatnonzero(d < cutoff))
        out.append({"id": b["id"], "neighbours": ids, "count": len(ids),
                    "intended": ids == sorted(b["bonded_ids"]),
                    "max_bond_a": float(max(d[q - 1] for q in b["bonded_ids"]))})
    return out


def check_bridges_after_relaxation(work: Path, bridges: list[dict]) -> dict:
    """The first dump frame (the relaxed, clamped state): every bridge atom must have exactly
    its 4 intended neighbours within 2.0 A, else BridgeError (a bridge that fell apart)."""
    frame = read_dump_series(Path(work) / "compression.dump")[0]
    xyz = np.c_[frame["x"], frame["y"], frame["z"]]
    coord = bridge_coordination(xyz, bridges)
    bad = [c for c in coord if c["count"] != 4 or not c["intended"]]
    if bad:
        raise BridgeError(f"{work}: after the free relaxation these bridges are not 4-coordinated "
                          f"to their intended atoms: {bad}")
    return {"bridge_coordination_after_relaxation": coord,
            "rule": f"every bridge atom has its 4 intended neighbours within {BOND_CUTOFF_A} A"}


@dataclass
class Fig4Options:
    case: str = "nonbridged"
    seed: int = 1
    rho: float = DEFAULT_RHO
    vary_placement: bool = False
    nudge_a: float = NUDGE_A
    periods: int = PERIODS
    steps: int = STEPS
    max_strain: float = MAX_STRAIN
    nprocs: int = 1
    extra: dict = field(default_factory=dict)

    def placement_seed(self) -> int:
        return self.seed if self.vary_placement else 1


def cache_dir() -> Path:
    return BL.cache_root() / "validate" / "lammps"


def settings(o: Fig4Options) -> BL.Settings:
    return BL.Settings(steps=o.steps, max_strain=o.max_strain, nprocs=o.nprocs,
                       nudge_a=o.nudge_a, nudge_seed=o.seed)


def run(o: Fig4Options, *, force: bool = False, root: Path | None = None,
        quiet: bool = False) -> BL.BenchRun:
    """The cached LAMMPS run of one case and seed, made now if missing."""
    if o.case not in CASES:
        raise ValueError(f"unknown case {o.case!r}; use one of {CASES}")
    if o.seed < 1:
        raise ValueError(f"seed must be >= 1 (LAMMPS seeds are positive), got {o.seed}")
    case = BL.Case(f"fig4_{o.case}", WALLS, o.periods, o.steps, o.max_strain,
                   QC_SCENES[o.case])
    extra = {"fig4": {"case": o.case, "seed": o.seed, "nudge_a": o.nudge_a,
                      "vary_placement": o.vary_placement, **o.extra}}
    structure, post = None, None
    if o.case in ("sp3", "nonbridged_shifted"):
        tube = bridged_tube(o.rho if o.case == "sp3" else 0.0, o.placement_seed(),
                            periods=o.periods)
        structure = tube
        extra["fig4"].update({"placement": tube.placement, "registry": tube.registry,
                              "bridges": tube.bridges})
        post = lambda work, _run: check_bridges_after_relaxation(work, tube.bridges)  # noqa: E731
    return BL.run_case(case, settings(o), force=force, root=root or cache_dir(), quiet=quiet,
                       structure=structure, extra=extra, post_check=post)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cntqc_calib.fig4_lammps", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case", choices=CASES)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rho", type=float, default=DEFAULT_RHO)
    ap.add_argument("--vary-placement", action="store_true",
                    help="the seed also moves the bridges (default: placement seed 1)")
    ap.add_argument("--nudge-a", type=float, default=NUDGE_A)
    ap.add_argument("--periods", type=int, default=PERIODS)
    ap.add_argument("--steps", type=int, default=STEPS)
    ap.add_argument("--max-strain", type=float, default=MAX_STRAIN)
    ap.add_argument("--np", type=int, default=1, dest="nprocs")
    ap.add_argument("--force", action="store_true")
    a = ap.parse_args(argv)
    o = Fig4Options(a.case, a.seed, a.rho, a.vary_placement, a.nudge_a, a.periods, a.steps,
                    a.max_strain, a.nprocs)
    r = run(o, force=a.force)
    print(json.dumps({"dir": str(r.dir), "cached": r.cached, "atoms": r.run["atoms"],
                      "wall_s": r.run["wall_s"], "steps_unconverged":
                      r.run["steps_unconverged"]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
