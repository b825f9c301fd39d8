"""Real LAMMPS runs on short tubes (12 axial periods, ~720 atoms): the bridges form, the
frozen-wall relaxation holds the walls, the loading force is the derivative of the energy,
the sp3 bridge breaks once, and the runner caches and writes the records."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from cntqc_calib.analysis import analyse_load
from cntqc_calib.build import BRIDGES, MOL_INNER, MOL_OUTER, build, write_structure
from cntqc_calib.runner import DUMP_NAME, Executor, Job, Options, _relax_variables, run_calibration
from cntqc_calib.topology import BOND_MAX_A, check_bridge, read_data, read_dump_frames

from conftest import SHORT_TUBE
from test_records import contract_json_fields


def _relax(bridge, tmp_path, lmp_info, mtb, stock, kind="relax", data=None):
    built = build(bridge, SHORT_TUBE)
    if data is None:
        data, _ = write_structure(built, tmp_path / f"{bridge}.data")
    pots = {"potential": mtb}
    if bridge.startswith("sp2"):
        pots["prerelax_potential"] = stock
    name = "pristine.data" if kind == "frozen" else "structure.data"
    job = Job(bridge, kind, {name: data}, _relax_variables(bridge, kind), pots)
    res = Executor(lmp_info, tmp_path / "runs").run(job)
    return built, res


@pytest.fixture(scope="module")
def sp3_relaxed(tmp_path_factory, lmp_info, mtb_potential, stock_potential):
    tmp = tmp_path_factory.mktemp("sp3")
    built, res = _relax("sp3", tmp, lmp_info, mtb_potential, stock_potential)
    return tmp, built, res


@pytest.mark.parametrize("bridge", BRIDGES)
def test_bridge_forms_in_a_real_relaxation(bridge, tmp_path, lmp_info, mtb_potential,
                                           stock_potential):
    built, res = _relax(bridge, tmp_path, lmp_info, mtb_potential, stock_potential)
    frame = read_data(res.run_dir / "relaxed.data")
    topo = check_bridge(frame, built.topology)  # raises BridgeNotFormed with the reason
    stage = res.log.tagged("CNTQC_STAGE")[-1].fields
    assert stage["fmax_ev_per_a"] <= 1e-4
    if bridge == "sp3":
        (x,) = built.topology.bridge_ids
        nb = frame.neighbours_of(x, 2.0)
        walls = sorted(int(frame.mols[frame.index(j)]) for j, _ in nb)
        assert walls == [MOL_INNER, MOL_INNER, MOL_OUTER, MOL_OUTER]
        assert all(r < BOND_MAX_A for _, r in nb)
    else:
        (i, j), = topo.cross_bonds
        assert frame.distance(i, j) < BOND_MAX_A


def test_frozen_walls_hold_all_but_the_bridge_site(tmp_path, lmp_info, mtb_potential,
                                                   stock_potential, sp3_relaxed):
    built, pristine = _relax("sp3", tmp_path, lmp_info, mtb_potential, stock_potential,
                             kind="pristine")
    ref = read_data(pristine.run_dir / "pristine.data")
    (x,) = built.topology.bridge_ids
    # The pristine walls relaxed on their own; the held bridge atom did not move.
    assert np.linalg.norm(ref.positions[ref.index(x)] - built.atoms.positions[x - 1]) < 1e-9
    _, res = _relax("sp3", tmp_path, lmp_info, mtb_potential, stock_potential, kind="frozen",
                    data=pristine.run_dir / "pristine.data")
    frame = read_data(res.run_dir / "frozen.data")
    start = ref.positions
    (x,) = built.topology.bridge_ids
    d = start - start[x - 1]
    d -= built.atoms.cell.lengths() * np.round(d / built.atoms.cell.lengths())
    mobile = np.linalg.norm(d, axis=1) < 3.0
    step = frame.positions - start
    step -= built.atoms.cell.lengths() * np.round(step / built.atoms.cell.lengths())
    moved = np.linalg.norm(step, axis=1) > 1e-6
    assert not np.any(moved & ~mobile), "an atom beyond 3 A of the bridge moved"
    assert moved.sum() > 1
    assert res.log.tagged("CNTQC_STAGE")[-1].fields["n_mobile"] == mobile.sum()
    _, _, relaxed = sp3_relaxed
    # holding the walls can only cost energy
    assert res.log.done.fields["energy_ev"] > relaxed.log.done.fields["energy_ev"]


@pytest.mark.parametrize("mode", ["pull", "shear"])
def test_force_is_the_derivative_of_the_energy(mode, lmp_info, mtb_potential, sp3_relaxed):
    tmp, built, relaxed = sp3_relaxed
    job = Job("sp3", mode, {"relaxed.data": relaxed.run_dir / "relaxed.data"},
              {"data_file": "relaxed.data", "dump_file": DUMP_NAME, "max_disp_a": "0.3"},
              {"potential": mtb_potential})
    res = Executor(lmp_info, tmp / "runs").run(job)
    an = analyse_load(res.log, read_dump_frames(res.run_dir / DUMP_NAME), built.topology)
    s = np.array([r.displacement_a for r in an.rows])
    e = np.array([r.energy_ev for r in an.rows])
    f = np.array([r.force_ev_per_a for r in an.rows])
    assert len(s) == 7 and np.allclose(np.diff(s), 0.05)
    assert np.all(np.diff(f) > 0), "the bridge stiffens the response: force must grow"
    slope = np.diff(e) / np.diff(s)
    assert np.allclose(slope, 0.5 * (f[1:] + f[:-1]), rtol=0.02, atol=0.01)
    assert an.break_increment is None and all(r.converged for r in an.rows)


def test_sp3_pull_breaks_once_and_the_cache_hits(lmp_info, mtb_potential, sp3_relaxed):
    tmp, built, relaxed = sp3_relaxed
    job = Job("sp3", "pull", {"relaxed.data": relaxed.run_dir / "relaxed.data"},
              {"data_file": "relaxed.data", "dump_file": DUMP_NAME}, {"potential": mtb_potential})
    ex = Executor(lmp_info, tmp / "runs")
    res = ex.run(job)
    an = analyse_load(res.log, read_dump_frames(res.run_dir / DUMP_NAME), built.topology)
    assert an.break_increment is not None
    assert an.force_drops_a == [an.rows[an.break_increment].displacement_a]
    k = an.break_increment
    assert an.rows[k - 1].force_ev_per_a > 1.0
    assert all(abs(r.force_ev_per_a) < 0.05 for r in an.rows[k:])
    assert an.rows[k].displacement_a - an.rows[k - 1].displacement_a == pytest.approx(0.01)
    t0 = time.monotonic()
    again = ex.run(job)
    assert again.cached and again.run_dir == res.run_dir and time.monotonic() - t0 < 2.0


def test_runner_end_to_end(tmp_path, lmp_info):
    opts = Options(bridges=("sp3",), modes=("pull",), jobs=2, length_a=SHORT_TUBE.periods * 2.4595,
                   runs_dir=tmp_path / "runs", records_dir=tmp_path / "records")
    report = run_calibration(opts)
    assert report.errors == []
    meta = json.loads((tmp_path / "records" / "sp3_pull.json").read_text())
    assert contract_json_fields() <= set(meta)
    assert meta["bridge"] == "sp3" and meta["mode"] == "pull" and meta["cutoff"] == "mtb-g2"
    assert meta["chiralities"] == [[5, 5], [10, 10]] and meta["n_atoms"] == 721
    assert meta["e_walls_frozen_ev"] > meta["e_relaxed_ev"]
    assert meta["break_increment"] is not None and len(meta["force_drops"]) == 1
    csv = (tmp_path / "records" / "sp3_pull.csv").read_text().splitlines()
    assert csv[1 + meta["break_increment"]].endswith(",true")
    assert csv[meta["break_increment"]].endswith(",false")
    t0 = time.monotonic()
    second = run_calibration(opts)
    assert time.monotonic() - t0 < 5.0
    assert all(r.cached for r in second.outcomes["sp3"].results.values())
    assert second.outcomes["sp3"].records_changed == {"pull": False}
