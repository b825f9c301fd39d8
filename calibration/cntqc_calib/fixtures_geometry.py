"""Geometry of the LAMMPS reference fixtures: the flat graphene cell, homogeneous in-plane
deformations, periodic (n, m) tubes, and LAMMPS data files. Pure numpy, no LAMMPS.

Conventions (the Rust tests rely on them; `tests/fixtures/lammps/README.md` states them too):
- Lengths in Angstrom (A).
- Flat sheet: x along the zigzag direction, y along the armchair direction. Orthogonal 4-atom
  cell lx = sqrt(3) a0, ly = 3 a0 with atoms (0, 0), (sqrt3/2 a0, a0/2), (sqrt3/2 a0, 3 a0/2),
  (0, 2 a0): every atom has one bond parallel to y.
- Sublattice A = cell atoms 0 and 2, whose bond vectors are (+-sqrt3/2 a0, a0/2) and (0, -a0);
  sublattice B = atoms 1 and 3 (the negated vectors).
- Homogeneous deformation F = [[1 + exx, gxy], [0, 1 + eyy]] acting on reference coordinates
  (x' = (1 + exx) x + gxy y, y' = (1 + eyy) y). The periodic box maps the same way: lx' =
  (1 + exx) lx, ly' = (1 + eyy) ly, tilt xy = gxy ly (ly of the reference box).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SQRT3 = math.sqrt(3.0)

#: Every REBO-II interaction lies in a chain k-i-j-l of at most three bonds, each shorter
#: than the 2.0 A cutoff. A periodic cell whose shortest lattice vector exceeds this never
#: lets an atom meet one of its own images within one interaction.
MIN_PERIOD_A = 3 * 2.0

#: Closed-form regime of the constitutive core: all bonds below the stock switching onset
#: (rcmin_CC = 1.7 A), all second neighbours beyond the 2.0 A cutoff.
STOCK_RCMIN_A = 1.7
CUTOFF_A = 2.0

#: Sublattice of the four atoms of the orthogonal cell (0 = A, 1 = B).
CELL_SUBLATTICE = (0, 1, 0, 1)

CARBON_MASS = 12.011


def sheet_cell(a0: float) -> tuple[np.ndarray, float, float]:
    """The orthogonal 4-atom cell: (positions (4, 2), lx, ly)."""
    basis = np.array([[0.0, 0.0], [SQRT3 / 2, 0.5], [SQRT3 / 2, 1.5], [0.0, 2.0]]) * a0
    return basis, SQRT3 * a0, 3.0 * a0


@dataclass(frozen=True)
class Sheet:
    """A periodic flat supercell in the z = 0 plane, origin at (0, 0)."""

    positions: np.ndarray  # (N, 3), reference (undeformed) coordinates
    sublattice: np.ndarray  # (N,), 0 = A, 1 = B
    lx: float
    ly: float
    nx: int
    ny: int
    a0: float

    @property
    def n_atoms(self) -> int:
        return len(self.positions)

    @property
    def area_per_atom(self) -> float:
        """Reference area per atom, (3 sqrt 3 / 4) a0^2."""
        return self.lx * self.ly / self.n_atoms


def sheet_supercell(a0: float, nx: int = 6, ny: int = 4) -> Sheet:
    basis, lx, ly = sheet_cell(a0)
    pos, sub = [], []
    for j in range(ny):
        for i in range(nx):
            for b, s in zip(basis, CELL_SUBLATTICE):
                pos.append([b[0] + i * lx, b[1] + j * ly, 0.0])
                sub.append(s)
    return Sheet(np.array(pos), np.array(sub), nx * lx, ny * ly, nx, ny, a0)


def deformation_gradient(exx: float, eyy: float, gxy: float) -> np.ndarray:
    return np.array([[1.0 + exx, gxy], [0.0, 1.0 + eyy]])


def affine_map(positions: np.ndarray, F: np.ndarray) -> np.ndarray:
    """x' = F x in the plane; z untouched."""
    out = np.array(positions, dtype=float)
    out[:, :2] = positions[:, :2] @ F.T
    return out


def bond_vectors_a(a0: float) -> np.ndarray:
    """The three reference bond vectors of an A atom (rows)."""
    return np.array([[SQRT3 / 2, 0.5], [-SQRT3 / 2, 0.5], [0.0, -1.0]]) * a0


def second_neighbour_vectors(a0: float) -> np.ndarray:
    """The six reference second-neighbour vectors A_m - A_n, m != n."""
    b = bond_vectors_a(a0)
    return np.array([b[m] - b[n] for m in range(3) for n in range(3) if m != n])


def neighbour_distances(a0: float, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(three bond lengths, six second-neighbour distances) of the affinely deformed sheet."""
    first = np.linalg.norm(bond_vectors_a(a0) @ F.T, axis=1)
    second = np.linalg.norm(second_neighbour_vectors(a0) @ F.T, axis=1)
    return first, second


def shortest_period(cell_vectors: np.ndarray) -> float:
    """Shortest non-zero lattice vector of a 2D periodic cell (rows = cell vectors)."""
    a, b = np.asarray(cell_vectors, dtype=float)
    best = math.inf
    for i in range(-3, 4):
        for j in range(-3, 4):
            if i or j:
                best = min(best, float(np.linalg.norm(i * a + j * b)))
    return best


def check_homogeneous_state(sheet: Sheet, F: np.ndarray) -> dict:
    """Geometric checks of a homogeneous state; raises when the fixture would be invalid."""
    first, second = neighbour_distances(sheet.a0, F)
    cell = np.array([[sheet.lx, 0.0], [0.0, sheet.ly]]) @ F.T
    period = shortest_period(cell)
    if second.min() <= CUTOFF_A:
        raise ValueError(
            f"second neighbours at {second.min():.4f} A are inside the {CUTOFF_A} A cutoff: "
            "the state leaves the three-neighbour regime; use a smaller compression"
        )
    if first.max() >= STOCK_RCMIN_A:
        raise ValueError(
            f"a bond of {first.max():.4f} A reaches the stock switching zone (>= {STOCK_RCMIN_A} A): "
            "the state would differ between the cutoffs; use a smaller strain"
        )
    if period <= MIN_PERIOD_A:
        raise ValueError(
            f"shortest period of the deformed supercell {period:.3f} A <= {MIN_PERIOD_A} A: "
            "atoms would meet their own images; use a larger supercell"
        )
    return {
        "bond_lengths_a": first.tolist(),
        "second_neighbour_min_a": float(second.min()),
        "shortest_period_a": period,
    }


def inner_shift(
    reference: np.ndarray, deformed: np.ndarray, sublattice: np.ndarray, F: np.ndarray,
    box_vectors: np.ndarray,
) -> tuple[np.ndarray, float]:
    """Relative shift eta of sublattice B against A, in reference coordinates, of a state
    whose affine positions are F X: eta = F^-1 (<u_B> - <u_A>), u = x - F X taken to the
    nearest periodic image. Also returns the largest deviation of any atom's u from its
    sublattice's mean (a homogeneity measure, deformed coordinates, A)."""
    u = deformed[:, :2] - reference[:, :2] @ F.T
    inv = np.linalg.inv(box_vectors.T)  # box_vectors rows = deformed periodic vectors
    frac = u @ inv.T
    u = (frac - np.round(frac)) @ box_vectors
    means = [u[sublattice == s].mean(axis=0) for s in (0, 1)]
    spread = max(
        float(np.abs(u[sublattice == s] - means[s]).max()) for s in (0, 1)
    )
    eta = np.linalg.solve(F, means[1] - means[0])
    return eta, spread


def bond_lengths(positions: np.ndarray, box_vectors: np.ndarray, rmax: float) -> np.ndarray:
    """All pair distances below rmax in a cell periodic in-plane (rows of box_vectors)."""
    xy = positions[:, :2]
    d = xy[None, :, :] - xy[:, None, :]
    inv = np.linalg.inv(box_vectors.T)
    frac = d @ inv.T
    d = (frac - np.round(frac)) @ box_vectors
    r = np.sqrt((d**2).sum(-1) + (positions[None, :, 2] - positions[:, None, 2]) ** 2)
    iu = np.triu_indices(len(positions), 1)
    r = r[iu]
    return np.sort(r[r < rmax])


# ---------------------------------------------------------------------------------------
# Tubes


def chiral_length(n: int, m: int, a0: float) -> float:
    """|C_h| = sqrt(3) a0 sqrt(n^2 + n m + m^2)."""
    return SQRT3 * a0 * math.sqrt(n * n + n * m + m * m)


def ideal_radius(n: int, m: int, a0: float) -> float:
    return chiral_length(n, m, a0) / (2.0 * math.pi)


def ideal_period(n: int, m: int, a0: float) -> float:
    """Translational period T = sqrt(3) |C_h| / d_R, d_R = gcd(2n + m, 2m + n)."""
    return SQRT3 * chiral_length(n, m, a0) / math.gcd(2 * n + m, 2 * m + n)


def atoms_per_period(n: int, m: int) -> int:
    return 4 * (n * n + n * m + m * m) // math.gcd(2 * n + m, 2 * m + n)


def radius_stats(positions: np.ndarray) -> tuple[float, float, np.ndarray]:
    """(mean, std) of the atoms' distances from the tube axis, axis = centroid in xy, along z."""
    axis = positions[:, :2].mean(axis=0)
    r = np.linalg.norm(positions[:, :2] - axis, axis=1)
    return float(r.mean()), float(r.std()), axis


def write_lammps_data(
    path: Path, positions: np.ndarray, box: tuple[float, float, float, float, float, float],
    comment: str, xy: float = 0.0, types: np.ndarray | None = None,
) -> None:
    """A LAMMPS `atom_style atomic` data file of carbon, triclinic box (xz = yz = 0).

    box = (xlo, xhi, ylo, yhi, zlo, zhi). `types`: one LAMMPS atom type (1, 2, ...) per atom,
    e.g. one per wall; default all 1."""
    xlo, xhi, ylo, yhi, zlo, zhi = box
    types = np.ones(len(positions), dtype=int) if types is None else np.asarray(types, dtype=int)
    if len(types) != len(positions) or types.min() < 1:
        raise ValueError(f"need one atom type >= 1 per atom: {len(types)} types for "
                         f"{len(positions)} atoms, smallest {types.min()}")
    n_types = int(types.max())
    lines = [
        comment.replace("\n", " "),
        "",
        f"{len(positions)} atoms",
        f"{n_types} atom types",
        "",
        f"{xlo:.17g} {xhi:.17g} xlo xhi",
        f"{ylo:.17g} {yhi:.17g} ylo yhi",
        f"{zlo:.17g} {zhi:.17g} zlo zhi",
        f"{xy:.17g} 0 0 xy xz yz",
        "",
        "Masses",
        "",
        *(f"{t} {CARBON_MASS}" for t in range(1, n_types + 1)),
        "",
        "Atoms # atomic",
        "",
    ]
    lines += [f"{i + 1} {t} {p[0]:.17g} {p[1]:.17g} {p[2]:.17g}"
              for i, (t, p) in enumerate(zip(types, positions))]
    Path(path).write_text("\n".join(lines) + "\n")


def read_dump(path: Path) -> dict:
    """A `write_dump ... custom id x y z c_pe` file sorted by id: box and per-atom columns."""
    lines = Path(path).read_text().splitlines()
    i = lines.index(next(l for l in lines if l.startswith("ITEM: BOX BOUNDS")))
    header = lines[i].split()
    b = [list(map(float, lines[i + k].split())) for k in (1, 2, 3)]
    if "xy" in header:
        # bounding-box form: xlo_bound xhi_bound xy / ylo yhi xz / zlo zhi yz
        xy, xz, yz = b[0][2], b[1][2], b[2][2]
        xlo = b[0][0] - min(0.0, xy, xz, xy + xz)
        xhi = b[0][1] - max(0.0, xy, xz, xy + xz)
        ylo, yhi = b[1][0] - min(0.0, yz), b[1][1] - max(0.0, yz)
    else:
        xy = 0.0
        xlo, xhi, ylo, yhi = b[0][0], b[0][1], b[1][0], b[1][1]
    zlo, zhi = b[2][0], b[2][1]
    j = lines.index(next(l for l in lines if l.startswith("ITEM: ATOMS")))
    cols = lines[j].split()[2:]
    data = np.array([list(map(float, l.split())) for l in lines[j + 1 :] if l.strip()])
    data = data[np.argsort(data[:, cols.index("id")])]
    return {
        "lx": xhi - xlo, "ly": yhi - ylo, "lz": zhi - zlo, "xy": xy,
        "origin": (xlo, ylo, zlo),
        "columns": {c: data[:, k] for k, c in enumerate(cols)},
    }


def dump_configuration(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 3) of a sheet dump, in-plane relative to the box origin, and the rows of
    its in-plane periodic cell [[lx, 0], [xy, ly]]."""
    d = read_dump(path)
    c = d["columns"]
    xyz = np.c_[c["x"] - d["origin"][0], c["y"] - d["origin"][1], c["z"]]
    return xyz, np.array([[d["lx"], 0.0], [d["xy"], d["ly"]]])


def read_dump_series(path: Path) -> list[dict[str, np.ndarray]]:
    """Every frame of a multi-frame `write_dump ... custom id ... modify append yes` file, each
    as {column: values sorted by id}; a truncated last frame raises ValueError."""
    lines = Path(path).read_text().splitlines()
    frames, k = [], 0
    while k < len(lines):
        if not lines[k].startswith("ITEM: TIMESTEP"):
            k += 1
            continue
        n = int(lines[k + 3])
        cols = lines[k + 8].split()[2:]
        body = lines[k + 9 : k + 9 + n]
        if len(body) != n:
            raise ValueError(f"{path}: frame {len(frames)} is truncated ({len(body)} of {n} atoms)")
        data = np.array([l.split() for l in body], dtype=float)
        data = data[np.argsort(data[:, cols.index("id")])]
        frames.append({c: data[:, i] for i, c in enumerate(cols)})
        k += 9 + n
    return frames
