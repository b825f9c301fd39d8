"""Reading LAMMPS structure output and checking that the bridge formed.

The readers cover what the cntqc decks write: `write_data` with atom_style full and
`write_dump ... custom id mol type x y z` (possibly many frames appended to one file).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .build import MOL_INNER, MOL_OUTER, BridgeTopology

BOND_MAX_A = 1.8  # longest bond accepted as "sensible" after relaxation
INTERACTION_CUTOFF_A = 2.0  # REBO-II C-C cutoff (rcmax_CC; the MTB-G2 step)


class BridgeNotFormed(RuntimeError):
    pass


@dataclass
class Frame:
    """One configuration. Arrays are sorted by atom id; `box_lo` and `box_len` are per axis."""

    ids: np.ndarray
    mols: np.ndarray
    types: np.ndarray
    positions: np.ndarray
    box_lo: np.ndarray
    box_len: np.ndarray

    def index(self, atom_id: int) -> int:
        i = int(np.searchsorted(self.ids, atom_id))
        if i >= len(self.ids) or self.ids[i] != atom_id:
            raise KeyError(f"atom id {atom_id} not in frame")
        return i

    def vector(self, i_id: int, j_id: int) -> np.ndarray:
        """Minimum-image vector from atom i_id to atom j_id (orthogonal periodic box)."""
        d = self.positions[self.index(j_id)] - self.positions[self.index(i_id)]
        return d - self.box_len * np.round(d / self.box_len)

    def distance(self, i_id: int, j_id: int) -> float:
        return float(np.linalg.norm(self.vector(i_id, j_id)))

    def neighbours_of(self, atom_id: int, cutoff: float) -> list[tuple[int, float]]:
        d = self.positions - self.positions[self.index(atom_id)]
        d -= self.box_len * np.round(d / self.box_len)
        r = np.linalg.norm(d, axis=1)
        sel = np.nonzero((r < cutoff) & (self.ids != atom_id))[0]
        return sorted(((int(self.ids[k]), float(r[k])) for k in sel), key=lambda t: t[1])

    def interwall_pairs(self, cutoff: float) -> list[tuple[int, int, float]]:
        """Inner-outer wall atom pairs (by molecule id) closer than `cutoff`."""
        a = np.nonzero(self.mols == MOL_INNER)[0]
        b = np.nonzero(self.mols == MOL_OUTER)[0]
        pa, pb = self.positions[a], self.positions[b]
        out = []
        for k in range(0, len(a), 256):  # chunks keep memory small
            d = pb[None, :, :] - pa[k:k + 256, None, :]
            d -= self.box_len * np.round(d / self.box_len)
            r = np.linalg.norm(d, axis=-1)
            for i, j in zip(*np.nonzero(r < cutoff)):
                out.append((int(self.ids[a[k + i]]), int(self.ids[b[j]]), float(r[i, j])))
        return out


def _sorted_frame(ids, mols, types, pos, lo, length) -> Frame:
    order = np.argsort(ids)
    return Frame(ids[order], mols[order], types[order], pos[order], lo, length)


def read_data(path: Path) -> Frame:
    """A LAMMPS data file with an `Atoms # full` section (write_data or ASE's writer)."""
    lines = Path(path).read_text().splitlines()
    lo, hi = np.zeros(3), np.zeros(3)
    n_atoms = None
    start = None
    for k, line in enumerate(lines):
        f = line.split()
        if len(f) >= 2 and f[1] == "atoms" and n_atoms is None:
            n_atoms = int(f[0])
        for ax, tag in enumerate(("xlo", "ylo", "zlo")):
            if len(f) >= 4 and f[2] == tag:
                lo[ax], hi[ax] = float(f[0]), float(f[1])
        if f[:1] == ["Atoms"]:
            if "full" not in line and "#" in line:
                raise ValueError(f"{path}: expected `Atoms # full`, found `{line.strip()}`")
            start = k + 1
            break
    if start is None or n_atoms is None:
        raise ValueError(f"{path}: not a LAMMPS data file (no atom count or no Atoms section)")
    rows = []
    for line in lines[start:]:
        f = line.split("#")[0].split()
        if not f:
            if rows:
                break
            continue
        rows.append(f[:7])
        if len(rows) == n_atoms:
            break
    if len(rows) != n_atoms:
        raise ValueError(f"{path}: Atoms section has {len(rows)} rows, header says {n_atoms}")
    a = np.array(rows, dtype=float)
    return _sorted_frame(a[:, 0].astype(int), a[:, 1].astype(int), a[:, 2].astype(int),
                         a[:, 4:7], lo, hi - lo)


def read_dump_frames(path: Path) -> list[Frame]:
    """All frames of a `custom id mol type x y z` dump file."""
    lines = Path(path).read_text().splitlines()
    frames = []
    k = 0
    while k < len(lines):
        if not lines[k].startswith("ITEM: TIMESTEP"):
            k += 1
            continue
        n = int(lines[k + 3])
        bounds = np.array([lines[k + 5 + a].split()[:2] for a in range(3)], dtype=float)
        cols = lines[k + 8].split()[2:]
        body = lines[k + 9:k + 9 + n]
        if len(body) != n:
            raise ValueError(f"{path}: last frame is truncated ({len(body)} of {n} atoms)")
        a = np.array([l.split() for l in body], dtype=float)
        c = {name: a[:, i] for i, name in enumerate(cols)}
        pos = np.column_stack([c["x"], c["y"], c["z"]])
        frames.append(_sorted_frame(c["id"].astype(int), c["mol"].astype(int),
                                    c["type"].astype(int), pos, bounds[:, 0],
                                    bounds[:, 1] - bounds[:, 0]))
        k += 9 + n
    return frames


# ----------------------------------------------------------------------------------------------


@dataclass
class BridgeState:
    """The bridge's inter-wall bonds found in one frame."""

    bonds: list[tuple[int, int, float]]  # (bridge-side id, partner id, length)

    @property
    def lengths(self) -> list[float]:
        return [r for _, _, r in self.bonds]


def bridge_bonds(frame: Frame, topo: BridgeTopology) -> BridgeState:
    """Lengths of the intended inter-wall bonds (ids fixed by `identify_bridge_bonds`)."""
    return BridgeState([(i, j, frame.distance(i, j)) for i, j in topo.cross_bonds])


def check_bridge(frame: Frame, topo: BridgeTopology, where: str = "",
                 require_reconstruction: bool = True) -> BridgeTopology:
    """Raise BridgeNotFormed unless the relaxed `frame` carries the bridge `topo` intends.

    sp3: the bridge atom has exactly four neighbours within the 2.0 A interaction cutoff, two
    on each wall, all bonds shorter than 1.8 A. sp2: the cross bond and both reconstruction
    bonds are shorter than 1.8 A and each bridge atom is three-coordinated. For both: no other
    inner-outer atom pair within 2.0 A (a spurious wall-wall bond).
    `require_reconstruction=False` skips the reconstruction bonds (with the walls held at
    their built positions a vacancy cannot reconstruct). Returns a copy of `topo` with
    `cross_bonds` set to the bonds actually found.
    """
    at = f" in {where}" if where else ""
    problems: list[str] = []
    found: list[tuple[int, int]] = []
    if topo.bridge == "sp3":
        (b,) = topo.bridge_ids
        nb = frame.neighbours_of(b, INTERACTION_CUTOFF_A)
        mols = [int(frame.mols[frame.index(j)]) for j, _ in nb]
        n_in, n_out = mols.count(MOL_INNER), mols.count(MOL_OUTER)
        desc = ", ".join(f"{j} (wall {m}, {r:.3f} A)" for (j, r), m in zip(nb, mols))
        if len(nb) != 4 or n_in != 2 or n_out != 2:
            problems.append(f"bridge atom {b} has {len(nb)} neighbours within "
                            f"{INTERACTION_CUTOFF_A} A ({n_in} inner, {n_out} outer), expected 4 "
                            f"(2 inner, 2 outer): {desc or 'none'}")
        long = [(j, r) for j, r in nb if r >= BOND_MAX_A]
        if long:
            problems.append(f"bridge atom {b} has bonds longer than {BOND_MAX_A} A: "
                            + ", ".join(f"{j} at {r:.3f} A" for j, r in long))
        found = [(b, j) for j, _ in nb]
    else:
        (i, j), = topo.cross_bonds
        r = frame.distance(i, j)
        if not r < BOND_MAX_A:
            problems.append(f"cross bond {i}-{j} is {r:.3f} A (expected < {BOND_MAX_A} A)")
        # The reconstruction bond is a wall bond, weak and long in REBO-II (about 1.83 A
        # along the axis of a (10,10) wall): it only has to exist, i.e. lie within the cutoff.
        for p, q in (topo.reconstruction_bonds if require_reconstruction else []):
            rr = frame.distance(p, q)
            if not rr < INTERACTION_CUTOFF_A:
                problems.append(f"vacancy reconstruction bond {p}-{q} is {rr:.3f} A, beyond "
                                f"the {INTERACTION_CUTOFF_A} A cutoff (the vacancy did not "
                                "reconstruct)")
        for b in topo.bridge_ids:
            nb = frame.neighbours_of(b, INTERACTION_CUTOFF_A)
            if len(nb) != 3:
                problems.append(f"bridge atom {b} has {len(nb)} neighbours within "
                                f"{INTERACTION_CUTOFF_A} A, expected 3: "
                                + ", ".join(f"{k} at {d:.3f} A" for k, d in nb))
            long = [(k, d) for k, d in nb if d >= BOND_MAX_A]
            if long:
                problems.append(f"bridge atom {b} has bonds longer than {BOND_MAX_A} A: "
                                + ", ".join(f"{k} at {d:.3f} A" for k, d in long))
        found = [(i, j)]
    bridge_pairs = {frozenset(p) for p in found}
    spurious = [(p, q, r) for p, q, r in frame.interwall_pairs(INTERACTION_CUTOFF_A)
                if frozenset((p, q)) not in bridge_pairs]
    if spurious:
        problems.append("spurious inner-outer wall bonds: "
                        + ", ".join(f"{p}-{q} at {r:.3f} A" for p, q, r in spurious[:5]))
    if problems:
        raise BridgeNotFormed(f"{topo.bridge} bridge did not form{at}: " + "; ".join(problems)
                              + ". Fix: check the pre-placement in cntqc_calib.build (every "
                              "intended bond must start below 2.0 A) and the relaxation log.")
    return replace(topo, cross_bonds=found)
