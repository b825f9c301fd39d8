"""Builders: atom counts, walls against ase.build.nanotube, bridge pre-placement."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ase.build import nanotube

from cntqc_calib.build import (BRIDGES, MAX_PREPLACED_BOND_A, MOL_INNER, MOL_INTERSTITIAL,
                               MOL_OUTER, TYPE_BRIDGE, BridgeSpec, BridgeTopology, BuildError,
                               TubeSpec, build, write_structure)
from cntqc_calib.topology import read_data

A_CC = 1.42
PERIOD = np.sqrt(3.0) * A_CC  # armchair axial period


@pytest.fixture(scope="module", params=BRIDGES)
def built(request):
    return build(request.param)


def _rel(built):
    """Positions relative to the box axis."""
    cx, cy = built.topology.axis_xy_a
    return built.atoms.positions - np.array([cx, cy, 0.0])


def _wall_mask(built, mol):
    return built.atoms.get_array("mol-id") == mol


def _ase_wall(n, m, periods):
    return nanotube(n, m, length=periods, bond=A_CC).positions


def _matches_rigidly(reference: np.ndarray, wall: np.ndarray, length: float) -> bool:
    """Is `wall` (a subset of sites) the `reference` tube rotated about z and shifted along z?

    Tries every reference atom as the image of wall[0]; a candidate transform is checked on a
    few atoms first, then on all of them (periodic in z).
    """
    def transformed(angle, dz):
        c, s = np.cos(angle), np.sin(angle)
        out = reference @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
        out[:, 2] = np.mod(out[:, 2] + dz, length)
        return out

    def all_found(ref, pts):
        d = pts[:, None, :] - ref[None, :, :]
        d[..., 2] -= length * np.round(d[..., 2] / length)
        return bool(np.all(np.linalg.norm(d, axis=-1).min(axis=1) < 1e-6))

    q0 = wall[0]
    probe = wall[np.linspace(0, len(wall) - 1, 6).astype(int)]
    for p in reference:
        angle = np.arctan2(q0[1], q0[0]) - np.arctan2(p[1], p[0])
        ref = transformed(angle, q0[2] - p[2])
        if all_found(ref, probe) and all_found(ref, wall):
            return True
    return False


def test_atom_counts_follow_the_walls_and_the_bridge(built):
    t = built.topology
    n_in, n_out = len(_ase_wall(5, 5, 24)), len(_ase_wall(10, 10, 24))
    vacancies = 0 if t.bridge == "sp3" else 1
    interstitials = 1 if t.bridge == "sp3" else 0
    assert _wall_mask(built, MOL_INNER).sum() == n_in - vacancies
    assert _wall_mask(built, MOL_OUTER).sum() == n_out - vacancies
    assert _wall_mask(built, MOL_INTERSTITIAL).sum() == interstitials
    assert len(built.atoms) == t.n_atoms == n_in + n_out - 2 * vacancies + interstitials
    types = built.atoms.get_array("type")
    assert sorted(np.nonzero(types == TYPE_BRIDGE)[0] + 1) == sorted(t.bridge_ids)
    assert len(t.bridge_ids) == (1 if t.bridge == "sp3" else 2)
    # outside the bridge, the type says the wall
    mols = built.atoms.get_array("mol-id")
    wall = types != TYPE_BRIDGE
    assert np.all(types[wall] == mols[wall])


def test_walls_are_ase_nanotubes_coaxial_on_the_box_axis(built):
    t = built.topology
    rel = _rel(built)
    moved = np.zeros(len(rel), bool)
    moved[np.array(t.moved_ids) - 1] = True
    for mol, (n, m) in ((MOL_INNER, (5, 5)), (MOL_OUTER, (10, 10))):
        ref = _ase_wall(n, m, 24)
        r_ref = np.hypot(ref[:, 0], ref[:, 1])
        sel = _wall_mask(built, mol) & ~moved
        r = np.hypot(rel[sel, 0], rel[sel, 1])
        assert np.allclose(r, r_ref.mean(), atol=1e-6), "a wall is not a cylinder about the box axis"
        assert _matches_rigidly(ref, rel[sel], t.length_a), f"wall {(n, m)} differs from ASE's"
    assert t.radius_inner_a == pytest.approx(3 * 5 * A_CC / (2 * np.pi), abs=1e-3)
    assert t.gap_a == pytest.approx(t.radius_outer_a - t.radius_inner_a)
    assert t.gap_a == pytest.approx(3.39, abs=0.01)


def test_default_length_is_24_periods(built):
    assert built.topology.length_a == pytest.approx(24 * PERIOD, abs=1e-6)
    assert built.atoms.cell[2, 2] == pytest.approx(24 * PERIOD, abs=1e-6)
    assert built.atoms.pbc.all()


def test_length_keyword_rounds_to_whole_periods():
    b = build("sp3", TubeSpec(length_a=30.0))
    assert b.topology.periods == round(30.0 / PERIOD)
    assert b.topology.length_a == pytest.approx(b.topology.periods * PERIOD)
    with pytest.raises(BuildError, match="periods"):
        build("sp3", TubeSpec(length_a=1.0))


def test_incommensurate_walls_are_refused():
    with pytest.raises(BuildError, match="commensurate"):
        build("sp3", TubeSpec(inner=(9, 0), outer=(10, 10)))


def test_unknown_bridge_is_refused():
    with pytest.raises(BuildError, match="unknown bridge"):
        build("sp4")


def _close_pairs(pos, length, cutoff):
    d = pos[:, None, :] - pos[None, :, :]
    d[..., 2] -= length * np.round(d[..., 2] / length)
    r = np.linalg.norm(d, axis=-1)
    i, j = np.nonzero(np.triu(r < cutoff, 1))
    return {(int(a) + 1, int(b) + 1): float(r[a, b]) for a, b in zip(i, j)}


def test_sp3_preplacement():
    spec = BridgeSpec()
    b = build("sp3", spec=spec)
    t, rel = b.topology, _rel(b)
    (x,) = t.bridge_ids
    p = rel[x - 1]
    r_mid = 0.5 * (t.radius_inner_a + t.radius_outer_a)
    assert np.hypot(p[0], p[1]) == pytest.approx(r_mid, abs=1e-9)
    assert abs(np.arctan2(p[1], p[0])) < 1e-9 and p[2] == pytest.approx(t.length_a / 2)
    pairs = _close_pairs(b.atoms.positions, t.length_a, MAX_PREPLACED_BOND_A)
    partners = {j if i == x else i: r for (i, j), r in pairs.items() if x in (i, j)}
    assert len(partners) == 4 and all(r == pytest.approx(spec.sp3_bond_a) for r in partners.values())
    mols = b.atoms.get_array("mol-id")
    by_wall = {m: sorted(k for k in partners if mols[k - 1] == m) for m in (MOL_INNER, MOL_OUTER)}
    assert len(by_wall[MOL_INNER]) == 2 and len(by_wall[MOL_OUTER]) == 2
    di = rel[by_wall[MOL_INNER][1] - 1] - rel[by_wall[MOL_INNER][0] - 1]
    do = rel[by_wall[MOL_OUTER][1] - 1] - rel[by_wall[MOL_OUTER][0] - 1]
    assert abs(di[2]) < 1e-9, "inner bond should be circumferential"
    assert abs(do[2]) == pytest.approx(A_CC * np.sqrt(3) / 2, abs=1e-6), "outer bond: oblique"
    assert {tuple(sorted(c)) for c in t.cross_bonds} == {tuple(sorted((x, k))) for k in partners}


@pytest.mark.parametrize("bridge", ["sp2_parallel", "sp2_perpendicular"])
def test_sp2_preplacement(bridge):
    spec = BridgeSpec()
    b = build(bridge, spec=spec)
    t, rel = b.topology, _rel(b)
    a_in, a_out = t.bridge_ids
    cross = rel[a_out - 1] - rel[a_in - 1]
    assert np.linalg.norm(cross) == pytest.approx(spec.sp2_cross_bond_a)
    assert abs(cross[1]) < 1e-9 and abs(cross[2]) < 1e-9, "cross bond should be radial (along x)"
    pairs = _close_pairs(b.atoms.positions, t.length_a, MAX_PREPLACED_BOND_A)
    mols = b.atoms.get_array("mol-id")
    for a in (a_in, a_out):
        nb = [j if i == a else i for (i, j) in pairs if a in (i, j)]
        same_wall = [k for k in nb if mols[k - 1] == mols[a - 1]]
        assert len(nb) == 3 and len(same_wall) == 2, "bridge atom: two wall bonds + cross bond"
    interwall = [(i, j) for (i, j) in pairs if {mols[i - 1], mols[j - 1]} == {MOL_INNER, MOL_OUTER}]
    assert interwall == [tuple(sorted((a_in, a_out)))]
    assert len(t.reconstruction_bonds) == 2
    for p, q in t.reconstruction_bonds:
        d = rel[q - 1] - rel[p - 1]
        assert np.linalg.norm(d) == pytest.approx(spec.sp2_reconstruction_bond_a)
        axis_angle = np.degrees(np.arccos(abs(d[2]) / np.linalg.norm(d)))
        if bridge == "sp2_parallel":
            assert axis_angle < 1.0
        else:
            assert axis_angle == pytest.approx(60.0, abs=6.0)
        # a vacancy: besides each other, the reconstruction atoms keep two wall bonds each
        # (their third neighbour was the removed atom), stretched a little by the pre-placement
        for k, partner in ((p, q), (q, p)):
            nb = {(j if i == k else i): r for (i, j), r in pairs.items() if k in (i, j)}
            nb.pop(partner)
            assert len(nb) == 2 and all(mols[j - 1] == mols[k - 1] for j in nb)
            assert all(A_CC - 1e-6 < r < MAX_PREPLACED_BOND_A for r in nb.values())


def test_write_structure_round_trip(tmp_path):
    b = build("sp2_parallel", TubeSpec(periods=8))
    data, meta = write_structure(b, tmp_path / "s.data")
    f = read_data(data)
    assert np.allclose(f.positions, b.atoms.positions, atol=1e-9)
    assert np.array_equal(f.types, b.atoms.get_array("type"))
    assert np.array_equal(f.mols, b.atoms.get_array("mol-id"))
    assert np.allclose(f.box_len, b.atoms.cell.lengths())
    t = BridgeTopology.from_json(meta.read_text())
    assert t == b.topology
    assert json.loads(meta.read_text())["bridge"] == "sp2_parallel"
    assert not list(tmp_path.glob("*.tmp"))
