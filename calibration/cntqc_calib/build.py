"""ASE builders: a coaxial double-walled nanotube, periodic along its axis, carrying one bridge.

Conventions of every built structure (the decks and the topology check rely on them):

- The tube axis is the z axis through the centre of the box (x and y are padded with vacuum
  and periodic, so no atom ever meets a box face); z is periodic with the tube's length.
- LAMMPS atom types: 1 inner wall, 2 outer wall, 3 bridge atoms. Molecule IDs say which wall
  an atom belongs to (1 inner, 2 outer, 3 interstitial): the sp2 bridge atoms are wall atoms of
  type 3, so the decks move walls by molecule ID and exclude direct type 1-2 pairs during
  loading without cutting the sp2 cross bond.
- The bridge sits on the +x side of the axis at z = length / 2, so the bridge direction is +x
  and the axial position farthest from it is z = 0 (the periodic boundary).
- Every intended bond starts below `MAX_PREPLACED_BOND_A` (MTB-G2 has a step cutoff at 2.0 A:
  atoms farther apart never interact, so a bond must exist in the start geometry).

Bridges (PHYSICS.md section 3):
- `sp3`: one interstitial carbon bonded to the two atoms of one inner-wall bond and the two
  atoms of one outer-wall bond. By default the inner bond is circumferential and the outer one
  oblique (30 degrees from the axis): the two bonded pairs then lie in planes 60 degrees apart,
  the nearest an armchair pair of walls comes to a tetrahedral (spiro) centre.
- `sp2_parallel`, `sp2_perpendicular`: one vacancy in each wall. Of the three atoms around a
  vacancy, two are pulled together (the reconstruction bond) and the third (the bridge atom,
  type 3) is pulled toward the other wall, where it meets the other vacancy's bridge atom.
  "parallel": the reconstruction bond is parallel to the axis; "perpendicular": it is the
  one across the axis (at 60 degrees from it, the closest an armchair lattice allows).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from ase import Atoms
from ase.build import nanotube

BRIDGES = ("sp3", "sp2_parallel", "sp2_perpendicular")
TYPE_INNER, TYPE_OUTER, TYPE_BRIDGE = 1, 2, 3
MOL_INNER, MOL_OUTER, MOL_INTERSTITIAL = 1, 2, 3
MAX_PREPLACED_BOND_A = 2.0  # MTB-G2 step cutoff
BOND_ORIENTATIONS = ("circumferential", "oblique+", "oblique-")


class BuildError(ValueError):
    pass


@dataclass(frozen=True)
class TubeSpec:
    """Geometry of the double-walled tube. Lengths in Angstrom."""

    inner: tuple[int, int] = (5, 5)
    outer: tuple[int, int] = (10, 10)
    periods: int | None = 24  # axial translational periods; or give length_a
    length_a: float | None = None  # rounded to a whole number of periods
    bond_a: float = 1.42  # a_cc of the built walls
    vacuum_a: float = 12.0  # vacuum between the outer wall and the box face in x and y


@dataclass(frozen=True)
class BridgeSpec:
    """Pre-placement of the bridge (start geometry; relaxation decides the final one)."""

    sp3_bond_a: float = 1.60  # start length of the four sp3 bonds
    sp3_inner_bond: str = "circumferential"
    sp3_outer_bond: str = "oblique+"
    sp2_cross_bond_a: float = 1.70  # start length of the sp2 cross bond
    sp2_reconstruction_bond_a: float = 1.80  # start length of each vacancy's reconstruction bond


@dataclass
class BridgeTopology:
    """What the builder intended; 1-based LAMMPS atom IDs."""

    bridge: str
    bridge_ids: list[int]  # type-3 atoms
    cross_bonds: list[tuple[int, int]]  # the bridge's inter-wall bonds
    reconstruction_bonds: list[tuple[int, int]]  # sp2: one per vacancy, within a wall
    moved_ids: list[int]  # atoms displaced from their ideal wall position by the pre-placement
    chiralities: list[list[int]]
    periods: int
    period_a: float
    length_a: float
    radius_inner_a: float
    radius_outer_a: float
    gap_a: float  # material inter-wall gap d = R_outer - R_inner
    axis_xy_a: tuple[float, float]
    bridge_direction: tuple[float, float, float]
    bridge_z_a: float
    n_atoms: int
    spec: dict = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    @classmethod
    def from_json(cls, text: str) -> "BridgeTopology":
        d = json.loads(text)
        d["cross_bonds"] = [tuple(b) for b in d["cross_bonds"]]
        d["reconstruction_bonds"] = [tuple(b) for b in d["reconstruction_bonds"]]
        d["axis_xy_a"] = tuple(d["axis_xy_a"])
        d["bridge_direction"] = tuple(d["bridge_direction"])
        return cls(**d)


@dataclass
class Built:
    atoms: Atoms  # arrays "type" and "mol-id" set
    topology: BridgeTopology


# ----------------------------------------------------------------------------------------------
# walls


def wall_radius(n: int, m: int, bond_a: float = 1.42) -> float:
    """R = |C_h| / (2 pi), |C_h| = sqrt(3) a_cc sqrt(n^2 + n m + m^2)."""
    return np.sqrt(3.0) * bond_a * np.sqrt(n * n + n * m + m * m) / (2.0 * np.pi)


def _periods(spec: TubeSpec, period_a: float) -> int:
    if spec.length_a is not None:
        p = int(round(spec.length_a / period_a))
        if p < 2 or abs(p * period_a - spec.length_a) > 0.5 * period_a:
            raise BuildError(f"length_a={spec.length_a} A is not close to a whole number (>= 2) "
                             f"of axial periods of {period_a:.4f} A")
        return p
    if spec.periods is None or spec.periods < 2:
        raise BuildError(f"periods must be >= 2, got {spec.periods}")
    return spec.periods


def _wall(chirality: tuple[int, int], periods: int, bond_a: float) -> Atoms:
    n, m = chirality
    return nanotube(n, m, length=periods, bond=bond_a)


def _period(chirality: tuple[int, int], bond_a: float) -> float:
    return float(nanotube(*chirality, length=1, bond=bond_a).cell[2, 2])


def _min_image_dz(dz: np.ndarray, length: float) -> np.ndarray:
    return dz - length * np.round(dz / length)


def _neighbours(pos: np.ndarray, length: float, cutoff: float) -> list[list[int]]:
    d = pos[None, :, :] - pos[:, None, :]
    d[..., 2] = _min_image_dz(d[..., 2], length)
    r = np.linalg.norm(d, axis=-1)
    np.fill_diagonal(r, np.inf)
    return [list(np.nonzero(row < cutoff)[0]) for row in r]


def _bond_vector(pos: np.ndarray, i: int, j: int, length: float) -> np.ndarray:
    d = pos[j] - pos[i]
    d[2] = _min_image_dz(np.array(d[2]), length)
    return d


def _orientation(pos: np.ndarray, i: int, j: int, length: float) -> str:
    """'circumferential', 'oblique+' or 'oblique-' of the bond from i to j.

    Oblique bonds are 30 degrees from the axis; '+' when the axial and azimuthal steps have the
    same sign (a right-handed tilt), independent of the direction the bond is walked.
    """
    d = _bond_vector(pos, i, j, length)
    mid = pos[i] + 0.5 * d
    t_hat = np.array([-mid[1], mid[0], 0.0]) / np.hypot(mid[0], mid[1])  # azimuthal direction
    dz, dt = d[2], d @ t_hat
    if abs(dz) < 1e-6 * np.linalg.norm(d):
        return "circumferential"
    return "oblique+" if dz * dt > 0 else "oblique-"


def _rotate_z(pos: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = pos.copy()
    out[:, 0] = c * pos[:, 0] - s * pos[:, 1]
    out[:, 1] = s * pos[:, 0] + c * pos[:, 1]
    return out


def _place(pos: np.ndarray, point: np.ndarray, length: float) -> np.ndarray:
    """Rotate about z and shift along z (wrapping) so that `point` lands at azimuth 0, z = L/2."""
    out = _rotate_z(pos, -np.arctan2(point[1], point[0]))
    out[:, 2] = np.mod(out[:, 2] + (0.5 * length - point[2]), length)
    return out


def _nearest(points: np.ndarray, target_z: float, length: float) -> int:
    """Index of the point nearest to azimuth 0, z = target_z (any choice is symmetric; this one
    keeps builds reproducible)."""
    az = np.arctan2(points[:, 1], points[:, 0])
    dz = _min_image_dz(points[:, 2] - target_z, length)
    return int(np.argmin(np.abs(az) + 1e-3 * np.abs(dz)))


# ----------------------------------------------------------------------------------------------
# bridges


def _sp3_site(pos: np.ndarray, length: float,
              orientation: str) -> tuple[np.ndarray, tuple[int, int]]:
    """Wall positions placed so a bond of `orientation` is centred at azimuth 0, z = L/2."""
    if orientation not in BOND_ORIENTATIONS:
        raise BuildError(f"unknown bond orientation {orientation!r}; "
                         f"use one of {BOND_ORIENTATIONS}")
    nb = _neighbours(pos, length, 1.2 * 1.42 + 0.1)
    bonds = [(i, j) for i in range(len(pos)) for j in nb[i] if i < j
             and _orientation(pos, i, j, length) == orientation]
    mids = np.array([pos[i] + 0.5 * _bond_vector(pos, i, j, length) for i, j in bonds])
    k = _nearest(mids, 0.5 * length, length)
    return _place(pos, mids[k], length), bonds[k]


def _radial_to_distance(p: np.ndarray, target: np.ndarray, dist: float, below: bool) -> np.ndarray:
    """Move wall atom p radially (keeping azimuth and z) so that |p - target| = dist.

    With p = rho (cos phi, sin phi) + z e_z: rho^2 - 2 rho (t_xy . u) + |t_xy|^2 + dz^2 = dist^2,
    u the radial unit vector of p; `below` takes the root nearer the axis (inner wall).
    """
    u = np.array([p[0], p[1]]) / np.hypot(p[0], p[1])
    txy = target[:2]
    b = txy @ u
    disc = dist**2 - (txy @ txy - b * b) - (target[2] - p[2]) ** 2
    if disc < 0:
        raise BuildError(f"cannot pre-place a bond of {dist} A: the site is too far off axis")
    rho = b - np.sqrt(disc) if below else b + np.sqrt(disc)
    return np.array([rho * u[0], rho * u[1], p[2]])


def preplace_sp3(inner: np.ndarray, outer: np.ndarray, inner_bond: tuple[int, int],
                 outer_bond: tuple[int, int], site: np.ndarray, bond_a: float) -> None:
    """The sp3 start geometry, in place: the two atoms of `inner_bond` (rows of `inner`) and of
    `outer_bond` (rows of `outer`) moved radially until each is `bond_a` from the interstitial
    at `site` (axis along z through the origin). Also used by `fig4_lammps` for many bridges."""
    for i in inner_bond:
        inner[i] = _radial_to_distance(inner[i], site, bond_a, below=True)
    for o in outer_bond:
        outer[o] = _radial_to_distance(outer[o], site, bond_a, below=False)


def _radial_move(p: np.ndarray, rho: float) -> np.ndarray:
    u = np.array([p[0], p[1]]) / np.hypot(p[0], p[1])
    return np.array([rho * u[0], rho * u[1], p[2]])


def _toward(p: np.ndarray, q: np.ndarray, dist: float) -> tuple[np.ndarray, np.ndarray]:
    """Move p and q symmetrically along their join until |p - q| = dist (no periodic wrap: the
    bridge sits mid-cell)."""
    mid, half = 0.5 * (p + q), 0.5 * (q - p)
    half *= 0.5 * dist / np.linalg.norm(half)
    return mid - half, mid + half


def _sp2_site(pos: np.ndarray, length: float,
              bridge: str) -> tuple[np.ndarray, int, int, tuple[int, int]]:
    """Wall positions placed so that the bridge atom A is at azimuth 0, z = L/2.

    Returns (positions, A, vacancy V, reconstruction pair). The vacancy is the neighbour of A
    at larger azimuth, in the circumferential direction (parallel: the two other neighbours of
    V then lie on an axial line) or oblique with dz > 0 (perpendicular).
    """
    nb = _neighbours(pos, length, 1.2 * 1.42 + 0.1)
    want_circ = bridge == "sp2_parallel"
    candidates = []
    for a in range(len(pos)):
        for v in nb[a]:
            d = _bond_vector(pos, a, v, length)
            t_hat = np.array([-pos[a, 1], pos[a, 0], 0.0]) / np.hypot(pos[a, 0], pos[a, 1])
            circ = _orientation(pos, a, v, length) == "circumferential"
            if d @ t_hat > 0 and circ == want_circ and (want_circ or d[2] > 0):
                candidates.append((a, v))
    k = _nearest(pos[[a for a, _ in candidates]], 0.5 * length, length)
    a, v = candidates[k]
    placed = _place(pos, pos[a], length)
    pair = tuple(int(j) for j in nb[v] if j != a)
    if len(pair) != 2:
        raise BuildError(f"vacancy site {v} has {len(nb[v])} neighbours, expected 3")
    return placed, a, v, pair  # type: ignore[return-value]


def build(bridge: str, tube: TubeSpec = TubeSpec(), spec: BridgeSpec = BridgeSpec()) -> Built:
    """A periodic DWCNT with exactly one bridge of type `bridge` (see the module docstring)."""
    if bridge not in BRIDGES:
        raise BuildError(f"unknown bridge {bridge!r}; use one of {BRIDGES}")
    p_in, p_out = _period(tube.inner, tube.bond_a), _period(tube.outer, tube.bond_a)
    if abs(p_in - p_out) > 1e-6:
        raise BuildError(f"walls {tube.inner} and {tube.outer} have axial periods {p_in:.5f} and "
                         f"{p_out:.5f} A: a periodic cell needs commensurate walls (e.g. two "
                         "armchair or two zigzag walls)")
    periods = _periods(tube, p_in)
    length = periods * p_in
    inner = _wall(tube.inner, periods, tube.bond_a).positions
    outer = _wall(tube.outer, periods, tube.bond_a).positions
    r_in = wall_radius(*tube.inner, tube.bond_a)
    r_out = wall_radius(*tube.outer, tube.bond_a)
    r_mid = 0.5 * (r_in + r_out)
    site = np.array([r_mid, 0.0, 0.5 * length])
    n_in = len(inner)

    extra = np.zeros((0, 3))
    types_extra: list[int] = []
    mols_extra: list[int] = []
    keep_in = np.ones(len(inner), bool)
    keep_out = np.ones(len(outer), bool)
    if bridge == "sp3":
        inner, (i1, i2) = _sp3_site(inner, length, spec.sp3_inner_bond)
        outer, (o1, o2) = _sp3_site(outer, length, spec.sp3_outer_bond)
        preplace_sp3(inner, outer, (i1, i2), (o1, o2), site, spec.sp3_bond_a)
        extra = site[None, :]
        types_extra, mols_extra = [TYPE_BRIDGE], [MOL_INTERSTITIAL]
        moved_local = [("in", i1), ("in", i2), ("out", o1), ("out", o2)]
        bridge_local = [("x", 0)]
        cross_local = [(("x", 0), w) for w in moved_local]
        recon_local: list = []
    else:
        inner, a_in, v_in, rp_in = _sp2_site(inner, length, bridge)
        outer, a_out, v_out, rp_out = _sp2_site(outer, length, bridge)
        half = 0.5 * spec.sp2_cross_bond_a
        inner[a_in] = _radial_move(inner[a_in], r_mid - half)
        outer[a_out] = _radial_move(outer[a_out], r_mid + half)
        inner[rp_in[0]], inner[rp_in[1]] = _toward(inner[rp_in[0]], inner[rp_in[1]],
                                                   spec.sp2_reconstruction_bond_a)
        outer[rp_out[0]], outer[rp_out[1]] = _toward(outer[rp_out[0]], outer[rp_out[1]],
                                                     spec.sp2_reconstruction_bond_a)
        keep_in[v_in] = False
        keep_out[v_out] = False
        moved_local = [("in", a_in), ("in", rp_in[0]), ("in", rp_in[1]),
                       ("out", a_out), ("out", rp_out[0]), ("out", rp_out[1])]
        bridge_local = [("in", a_in), ("out", a_out)]
        cross_local = [(("in", a_in), ("out", a_out))]
        recon_local = [(("in", rp_in[0]), ("in", rp_in[1])),
                       (("out", rp_out[0]), ("out", rp_out[1]))]

    # LAMMPS ids: kept inner atoms, kept outer atoms, interstitials; 1-based
    idx_in = np.cumsum(keep_in) * keep_in
    idx_out = (np.cumsum(keep_out) + keep_in.sum()) * keep_out
    n_walls = int(keep_in.sum() + keep_out.sum())

    def lid(ref: tuple[str, int]) -> int:
        w, i = ref
        return int(idx_in[i] if w == "in" else idx_out[i] if w == "out" else n_walls + 1 + i)

    box_xy = 2.0 * (r_out + tube.vacuum_a)
    centre = np.array([0.5 * box_xy, 0.5 * box_xy, 0.0])
    pos = np.vstack([inner[keep_in], outer[keep_out], extra]) + centre
    types = np.array([TYPE_INNER] * int(keep_in.sum()) + [TYPE_OUTER] * int(keep_out.sum())
                     + types_extra, dtype=np.int64)
    mols = np.array([MOL_INNER] * int(keep_in.sum()) + [MOL_OUTER] * int(keep_out.sum())
                    + mols_extra, dtype=np.int64)
    bridge_ids = [lid(r) for r in bridge_local]
    types[np.array(bridge_ids) - 1] = TYPE_BRIDGE
    atoms = Atoms("C" * len(pos), positions=pos, cell=[box_xy, box_xy, length], pbc=True)
    atoms.set_array("type", types)
    atoms.set_array("mol-id", mols)

    topo = BridgeTopology(
        bridge=bridge,
        bridge_ids=bridge_ids,
        cross_bonds=[(lid(a), lid(b)) for a, b in cross_local],
        reconstruction_bonds=[(lid(a), lid(b)) for a, b in recon_local],
        moved_ids=sorted(lid(r) for r in moved_local),
        chiralities=[list(tube.inner), list(tube.outer)],
        periods=periods,
        period_a=p_in,
        length_a=length,
        radius_inner_a=r_in,
        radius_outer_a=r_out,
        gap_a=r_out - r_in,
        axis_xy_a=(float(centre[0]), float(centre[1])),
        bridge_direction=(1.0, 0.0, 0.0),
        bridge_z_a=0.5 * length,
        n_atoms=len(pos),
        spec=json.loads(json.dumps({"tube": asdict(tube), "bridge": asdict(spec)})),
    )
    _check_preplaced(atoms, topo)
    return Built(atoms, topo)


def _check_preplaced(atoms: Atoms, topo: BridgeTopology) -> None:
    pos = atoms.positions
    for i, j in topo.cross_bonds + topo.reconstruction_bonds:
        r = np.linalg.norm(pos[j - 1] - pos[i - 1])
        if not r < MAX_PREPLACED_BOND_A:
            raise BuildError(f"{topo.bridge}: intended bond {i}-{j} starts at {r:.3f} A, not below "
                             f"the {MAX_PREPLACED_BOND_A} A MTB-G2 cutoff; it would never form")


def write_structure(built: Built, path: Path) -> tuple[Path, Path]:
    """Write `<path>` (LAMMPS data, atom_style full) and `<path>.json` (the topology).

    Both are written to temporary names and renamed, so files that exist are complete.
    """
    import ase.io

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    ase.io.write(tmp, built.atoms, format="lammps-data", atom_style="full", masses=True,
                 units="metal")
    meta = path.with_name(path.name + ".json")
    tmp_meta = meta.with_name(meta.name + ".tmp")
    tmp_meta.write_text(built.topology.to_json())
    tmp.replace(path)
    tmp_meta.replace(meta)
    return path, meta
