"""From increments to records: break detection, force drops, elastic limit (synthetic data)."""

from __future__ import annotations

import numpy as np
import pytest

from cntqc_calib.analysis import analyse_load, force_drops, walls_connected
from cntqc_calib.build import build
from cntqc_calib.lammps_log import LogResult, MalformedRecord, parse_line
from cntqc_calib.topology import Frame

from conftest import SHORT_TUBE


def _frame(atoms, positions=None):
    return Frame(np.arange(1, len(atoms) + 1), atoms.get_array("mol-id"),
                 atoms.get_array("type"), atoms.positions if positions is None else positions,
                 np.zeros(3), atoms.cell.lengths())


def _log(forces, displacements, converged=None):
    lines = []
    for k, (f, s) in enumerate(zip(forces, displacements)):
        c = 1 if converged is None else converged[k]
        lines.append(parse_line(f"CNTQC_RECORD increment={k} displacement_a={s} energy_ev={-k} "
                                f"force_ev_per_a={f} iterations={10 + k} converged={c}", 100 + k))
    return LogResult(path="log.lammps", lines=lines)


def test_force_drops():
    assert force_drops([0.0, 1.0, 2.0, 0.9, 0.8, 0.1]) == [3, 5]
    assert force_drops([0.0, 0.1, 0.01]) == []  # below the noise floor
    assert force_drops([0.0, 1.0, 0.6]) == []  # a 40 % fall is not a drop


def test_sp3_break_is_when_the_interstitial_leaves_a_wall():
    b = build("sp3", SHORT_TUBE)
    (x,) = b.topology.bridge_ids
    inner = [j for i, j in b.topology.cross_bonds if b.atoms.get_array("mol-id")[j - 1] == 1]
    frames, shifts = [], np.arange(0.0, 1.21, 0.2)
    for s in shifts:  # the interstitial walks radially outward, away from the inner wall
        pos = b.atoms.positions.copy()
        pos[x - 1, 0] += s
        frames.append(_frame(b.atoms, pos))
    # independent expectation: the first shift at which both inner bonds exceed 2.0 A
    d_inner = [[np.linalg.norm(f.positions[x - 1] - f.positions[j - 1]) for j in inner]
               for f in frames]
    expected = next(k for k, d in enumerate(d_inner) if min(d) >= 2.0)
    assert 0 < expected < len(frames) - 1
    forces = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    forces[expected] = 0.01
    forces[expected + 1:] = [0.0] * (len(forces) - expected - 1)
    an = analyse_load(_log(forces, shifts), frames, b.topology)
    assert an.break_increment == expected
    assert [r.broken for r in an.rows] == [k >= expected for k in range(len(frames))]
    assert an.force_drops_a == [pytest.approx(shifts[expected])]
    assert an.elastic_limit_increment is not None and an.elastic_limit_increment <= expected
    assert an.rows[0].bridge_bond_max_a == pytest.approx(1.6)
    assert an.rows[expected].bridge_bond_max_a == pytest.approx(max(d_inner[expected]))
    assert [r.iterations for r in an.rows] == [10 + k for k in range(len(frames))]


def test_walls_connected_for_sp2():
    b = build("sp2_parallel", SHORT_TUBE)
    f = _frame(b.atoms)
    assert walls_connected(f, b.topology.bridge_ids)
    a_in, a_out = b.topology.bridge_ids
    pos = b.atoms.positions.copy()
    pos[a_out - 1, 0] += 1.0  # cross bond 1.7 -> 2.7 A
    assert not walls_connected(_frame(b.atoms, pos), b.topology.bridge_ids)


def test_non_converged_increments_are_listed_with_their_log_line():
    b = build("sp3", SHORT_TUBE)
    frames = [_frame(b.atoms)] * 3
    an = analyse_load(_log([0.0, 0.5, 1.0], [0.0, 0.05, 0.1], converged=[1, 0, 1]), frames,
                      b.topology)
    assert an.non_converged == [(1, 101)]
    assert [r.converged for r in an.rows] == [True, False, True]
    assert an.break_increment is None and an.force_drops_a == []


def test_frames_and_records_must_agree():
    b = build("sp3", SHORT_TUBE)
    with pytest.raises(MalformedRecord, match="2 increments in the log but 1 frames"):
        analyse_load(_log([0.0, 1.0], [0.0, 0.05]), [_frame(b.atoms)], b.topology)
