"""From a loading run (log records + one dump frame per increment) to the calibration records.

Definitions (also in calibration/RECORDS.md):
- the bridge's inter-wall bonds are those found at increment 0 by `check_bridge` (sp3: the
  interstitial's four bonds; sp2: the cross bond); their lengths give `bridge_bond_max_a` and
  `bridge_bond_min_a` at every increment;
- the bridge is *broken* once it no longer connects the walls: no bond shorter than the
  2.0 A interaction cutoff joins a bridge atom of one wall to an atom of the other, and no
  interstitial is bonded to both walls (direct inner-outer pairs do not count: they are
  excluded from the potential while loading);
- a *force drop* is an increment whose force is below half the previous increment's, the
  previous one being above `DROP_MIN_FORCE_EV_PER_A` (smaller forces are minimiser noise);
- the *elastic limit* is the first increment at which the bonding around the bridge (every
  pair closer than 2.0 A that involves a bridge atom or one of its increment-0 neighbours)
  differs from increment 0: a bond broke, or a new one formed (in shear the sp3
  interstitial bonds to the next wall bond before anything breaks). Fits of k_r and k_theta
  belong before it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .build import MOL_INNER, MOL_INTERSTITIAL, MOL_OUTER, TYPE_INNER, TYPE_OUTER, BridgeTopology
from .lammps_log import LogResult, MalformedRecord
from .topology import INTERACTION_CUTOFF_A, Frame, check_bridge

DROP_FRACTION = 0.5
DROP_MIN_FORCE_EV_PER_A = 0.2


@dataclass
class IncrementRow:
    increment: int
    displacement_a: float
    energy_ev: float
    force_ev_per_a: float
    bridge_bond_max_a: float
    bridge_bond_min_a: float
    iterations: int
    converged: bool
    broken: bool


@dataclass
class LoadAnalysis:
    rows: list[IncrementRow]
    bridge_bonds: list[tuple[int, int]]
    break_increment: int | None
    force_drops_a: list[float]
    elastic_limit_increment: int | None
    non_converged: list[tuple[int, int]] = field(default_factory=list)  # (increment, log line)

    @property
    def peak_force_ev_per_a(self) -> float:
        return max(r.force_ev_per_a for r in self.rows)


def bridge_region(frame: Frame, bridge_ids: list[int],
                  cutoff: float = INTERACTION_CUTOFF_A) -> list[int]:
    """The bridge atoms and their neighbours."""
    near = {j for b in bridge_ids for j, _ in frame.neighbours_of(b, cutoff)}
    return sorted(set(bridge_ids) | near)


def bonding(frame: Frame, atoms: list[int], cutoff: float = INTERACTION_CUTOFF_A) -> frozenset:
    """Interacting pairs (closer than `cutoff`) that involve one of `atoms`.

    Inner-outer pairs of wall atom types 1 and 2 are left out: the loading decks exclude
    them from the potential, so they are not bonds whatever their distance.
    """
    typ = dict(zip(frame.ids.tolist(), frame.types.tolist()))
    out = set()
    for i in atoms:
        for j, _ in frame.neighbours_of(i, cutoff):
            if {typ[i], typ[j]} != {TYPE_INNER, TYPE_OUTER}:
                out.add((min(i, j), max(i, j)))
    return frozenset(out)


def walls_connected(frame: Frame, bridge_ids: list[int],
                    cutoff: float = INTERACTION_CUTOFF_A) -> bool:
    """True while some bridge bond still joins the two walls (see the module docstring)."""
    other = {MOL_INNER: MOL_OUTER, MOL_OUTER: MOL_INNER}
    for b in bridge_ids:
        own = int(frame.mols[frame.index(b)])
        partners = {int(frame.mols[frame.index(j)]) for j, _ in frame.neighbours_of(b, cutoff)}
        if own == MOL_INTERSTITIAL and {MOL_INNER, MOL_OUTER} <= partners:
            return True
        if own in other and other[own] in partners:
            return True
    return False


def force_drops(force: list[float], fraction: float = DROP_FRACTION,
                min_force: float = DROP_MIN_FORCE_EV_PER_A) -> list[int]:
    """Indices k with force[k] < (1 - fraction) force[k-1] and force[k-1] > min_force."""
    return [k for k in range(1, len(force))
            if force[k - 1] > min_force and force[k] < (1.0 - fraction) * force[k - 1]]


def analyse_load(log: LogResult, frames: list[Frame], topo: BridgeTopology,
                 where: str = "") -> LoadAnalysis:
    recs = log.records
    if not recs:
        raise MalformedRecord(f"{where or log.path}: no CNTQC_RECORD lines")
    if len(frames) != len(recs):
        raise MalformedRecord(f"{where or log.path}: {len(recs)} increments in the log but "
                              f"{len(frames)} frames in the dump; the run is incomplete. Fix: "
                              "run again with --force.")
    need = ("increment", "displacement_a", "energy_ev", "force_ev_per_a", "iterations",
            "converged")
    for r in recs:
        missing = [k for k in need if k not in r.fields]
        if missing:
            raise MalformedRecord(f"{where or log.path} line {r.line_no}: CNTQC_RECORD lacks "
                                  f"{', '.join(missing)}")
    for k, r in enumerate(recs):
        if r.fields["increment"] != k:
            raise MalformedRecord(f"{where or log.path} line {r.line_no}: increment "
                                  f"{r.fields['increment']} where {k} was expected")
    bonds = check_bridge(frames[0], topo, where=f"{where} increment 0").cross_bonds
    region = bridge_region(frames[0], topo.bridge_ids)
    bonding0 = bonding(frames[0], region)
    broken_from = None
    elastic_limit = None
    for k, f in enumerate(frames):
        if broken_from is None and not walls_connected(f, topo.bridge_ids):
            broken_from = k
        if elastic_limit is None and bonding(f, region) != bonding0:
            elastic_limit = k
    rows = []
    for k, (r, f) in enumerate(zip(recs, frames)):
        lengths = [f.distance(i, j) for i, j in bonds]
        rows.append(IncrementRow(
            increment=k,
            displacement_a=float(r.fields["displacement_a"]),
            energy_ev=float(r.fields["energy_ev"]),
            force_ev_per_a=float(r.fields["force_ev_per_a"]),
            bridge_bond_max_a=float(np.max(lengths)),
            bridge_bond_min_a=float(np.min(lengths)),
            iterations=int(r.fields["iterations"]),
            converged=bool(int(r.fields["converged"])),
            broken=broken_from is not None and k >= broken_from,
        ))
    drops = force_drops([row.force_ev_per_a for row in rows])
    return LoadAnalysis(
        rows=rows,
        bridge_bonds=list(bonds),
        break_increment=broken_from,
        force_drops_a=[rows[k].displacement_a for k in drops],
        elastic_limit_increment=elastic_limit,
        non_converged=[(row.increment, rec.line_no) for row, rec in zip(rows, recs)
                       if not row.converged],
    )
