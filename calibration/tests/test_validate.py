"""`make validate` (validation/run_validate.py, cntqc_calib.validate_metrics,
cntqc_calib.fig4_lammps): the bridge count and placement, the buckling detector and the metrics
on synthetic curves, the calibration staleness check, the driver with a stand-in cntqc and
LAMMPS, and one tiny bridged LAMMPS run."""

from __future__ import annotations

import csv
import hashlib
import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from cntqc_calib import bench_lammps as BL
from cntqc_calib import fig4_lammps as F4
from cntqc_calib import validate_metrics as VM

REPO = Path(__file__).resolve().parents[2]


# ---- bridge density and placement


def test_bridge_count_rule():
    assert F4.bridge_count(0.01, 1000) == 5  # (10,10), 25 periods: 500 cells at 1 %
    assert F4.bridge_count(0.0, 1000) == 0
    assert F4.bridge_count(0.005, 1000) == 3  # 2.5 rounds half up
    assert F4.bridge_count(0.00498, 1000) == 2  # 2.49
    assert F4.bridge_count(0.01, 300) == 2  # 1.5 -> 2
    for bad in (-0.01, 1.0 / 3.0, 0.5, math.nan, math.inf):
        with pytest.raises(F4.BridgeError):
            F4.bridge_count(bad, 1000)
    with pytest.raises(F4.BridgeError, match="rounds to none"):
        F4.bridge_count(0.0009, 1000)  # 0.45 bridges
    with pytest.raises(F4.BridgeError):
        F4.bridge_count(0.01, 999)


def _pairwise_min_spacing(t: F4.BridgedTube, radius: float) -> float:
    b = t.bridges
    return min(float(F4.surface_distance(p["phi_rad"], p["z_a"], q["phi_rad"], q["z_a"], radius))
               for i, p in enumerate(b) for q in b[i + 1:])


def test_placement_spacing_clearance_and_seed():
    t = F4.bridged_tube(0.01, seed=1)
    assert len(t.bridges) == 5 and t.placement["master_atoms"] == 1000
    outer = t.positions[t.types == 2]
    r_out = float(np.hypot(*(outer[:, :2] - outer[:, :2].mean(0)).T).mean())
    assert _pairwise_min_spacing(t, r_out) >= F4.MIN_SPACING_A
    zmin, zmax = t.positions[t.types < 3, 2].min(), t.positions[t.types < 3, 2].max()
    for b in t.bridges:
        assert zmin + BL.SLAB_A + F4.END_CLEARANCE_A <= b["z_a"] <= zmax - BL.SLAB_A - 3.0
    # the start geometry: 4 intended bonds of 1.6 A, nothing else within 2.0 A
    for c in F4.bridge_coordination(t.positions, t.bridges):
        assert c["count"] == 4 and c["intended"] and c["max_bond_a"] == pytest.approx(1.6)
    assert (t.types == 3).sum() == 5 and t.extra_types == 1
    # the same seed reproduces the sites, another seed moves them
    again = F4.bridged_tube(0.01, seed=1)
    assert [b["bonded_ids"] for b in again.bridges] == [b["bonded_ids"] for b in t.bridges]
    other = F4.bridged_tube(0.01, seed=2)
    assert [b["bonded_ids"] for b in other.bridges] != [b["bonded_ids"] for b in t.bridges]
    assert np.allclose(again.positions, t.positions)


def test_choose_sites_spacing_and_failure():
    cand = np.array([[0.0, z] for z in np.arange(0.0, 30.0, 1.0)])
    for seed in range(5):
        k = F4.choose_sites(cand, 4, seed, 6.0, 6.8)
        z = np.sort(cand[k, 1])
        assert np.all(np.diff(z) >= 6.0)
        assert F4.choose_sites(cand, 4, seed, 6.0, 6.8) == k
    with pytest.raises(F4.BridgeError, match="fit"):
        F4.choose_sites(cand, 6, 0, 6.0, 6.8)  # at most 5 sites 6 A apart in 29 A


def test_surface_distance_wraps():
    assert F4.surface_distance(0.1, 0.0, 2 * np.pi - 0.1, 0.0, 10.0) == pytest.approx(2.0)
    assert F4.surface_distance(0.0, 0.0, 0.0, 3.0, 10.0) == pytest.approx(3.0)


# ---- the buckling detector and the metrics


def _kinked(s_b=0.05, k=1000.0, soft=0.3, n=33, smax=0.08) -> VM.Run:
    """E = k s^2 / 2 up to s_b; beyond it the secant force drops to soft * k s_b."""
    s = np.linspace(0.0, smax, n)
    e = np.where(s <= s_b, 0.5 * k * s * s, 0.5 * k * s_b * s_b + soft * k * s_b * (s - s_b))
    return VM.Run.of(s, e)


def test_buckling_piecewise_linear_force():
    # force linear in strain (E quadratic) to s = 0.04, then linear with a third of the slope:
    # a kink of the force, the stiffness falls by 2/3 at 0.04
    s = np.linspace(0.0, 0.08, 33)
    f = np.where(s <= 0.04, 1000.0 * s, 40.0 + 333.3 * (s - 0.04))
    e = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(s))])
    b = VM.buckling(VM.Run.of(s, e))
    assert b["strain"] == pytest.approx(0.04) and b["kind"] == "softening"
    assert b["drop"] == pytest.approx(1 / 3, abs=0.02)
    assert VM.buckling_strain(_kinked(0.05)) == pytest.approx(0.05)  # a force drop (snap)
    assert VM.buckling(_kinked(0.05))["kind"] == "drop"
    # a 15 % stiffness loss is below the 20 % threshold
    f2 = np.where(s <= 0.04, 1000.0 * s, 40.0 + 850.0 * (s - 0.04))
    e2 = np.concatenate([[0.0], np.cumsum(0.5 * (f2[1:] + f2[:-1]) * np.diff(s))])
    assert VM.buckling(VM.Run.of(s, e2)) is None
    assert VM.buckling(VM.Run.of(s, e2), drop_fraction=0.05)["strain"] == pytest.approx(0.04,
                                                                                        abs=0.003)


def test_buckling_none_without_kink():
    s = np.linspace(0.0, 0.08, 33)
    assert VM.buckling(VM.Run.of(s, 0.5 * 1000 * s * s)) is None
    # stiffening (REBO-II in compression) is no buckling
    assert VM.buckling(VM.Run.of(s, 0.5 * 1000 * s * s + 3000 * s ** 3)) is None
    # an energy piecewise linear in strain has no stiffness to lose: no buckling by this rule
    assert VM.buckling(VM.Run.of(s, np.where(s <= 0.04, 10 * s, 0.4 + 5 * (s - 0.04)))) is None
    assert VM.buckling(VM.Run.of(s[:3], s[:3] ** 2)) is None


def test_unconverged_steps_ignored():
    r = _kinked(0.05)
    e = r.energy_ev.copy()
    conv = np.ones(len(e), bool)
    e[8] = -5.0  # a bogus dip at s = 0.02, not converged
    conv[8] = False
    b = VM.buckling(VM.Run.of(r.strain, e, conv))
    assert b["strain"] == pytest.approx(0.05)
    # the ensemble skips it too
    ens = VM.ensemble([VM.Run.of(r.strain, e, conv), r])
    k = np.flatnonzero(np.abs(ens["strain"] - 0.02) < 1e-9)[0]
    assert ens["n"][k] == 1 and ens["mean"][k] == pytest.approx(r.energy_ev[8])


def test_ensemble_and_median_rule():
    runs = [_kinked(0.05, k=1000.0), _kinked(0.05, k=1100.0), _kinked(0.0525, k=1050.0)]
    ens = VM.ensemble(runs)
    assert len(ens["strain"]) == 33 and (ens["n"] == 3).all()
    assert (ens["min"] <= ens["mean"]).all() and (ens["mean"] <= ens["max"]).all()
    assert VM.ensemble_buckling_strain([0.05, None, 0.0525]) == 0.0525
    assert VM.ensemble_buckling_strain([0.05, None, None]) is None
    assert VM.ensemble_buckling_strain([0.06, 0.05]) == 0.05
    assert VM.ensemble_buckling_strain([]) is None


def test_case_metrics_known_values():
    lmp = {k: _kinked(0.05, k=1000.0 + 10 * k) for k in (1, 2, 3)}
    qc = {k: VM.Run.of(r.strain, 1.02 * r.energy_ev) for k, r in lmp.items()}
    m = VM.case_metrics(lmp, qc)
    assert m["buckling_strain_lammps"] == pytest.approx(0.05)
    assert m["buckling_strain_qc"] == pytest.approx(0.05)
    assert m["rms_rel_error_prebuckling"] == pytest.approx(0.02)
    assert m["prebuckling_points"] == 20 and m["prebuckling_window_end_strain"] == 0.05
    assert m["max_rel_error_post"] == pytest.approx(0.02)
    assert m["post"]["spread_rel_lammps"] > 0 and m["post"]["points"] == 12
    assert VM.acceptance(m) == []
    # 10 % too stiff, and buckling three steps later: both criteria fail
    qc2 = {k: _kinked(0.0575, k=1.1 * (1000.0 + 10 * k)) for k in (1, 2, 3)}
    m2 = VM.case_metrics(lmp, qc2)
    assert m2["rms_rel_error_prebuckling"] == pytest.approx(0.1)
    assert m2["buckling_strain_qc"] == pytest.approx(0.0575)
    bad = VM.acceptance(m2)
    assert len(bad) == 2 and "RMS" in bad[0] and "differ by 0.0075" in bad[1]
    # exactly 0.005 apart passes the buckling criterion
    qc3 = {k: VM.Run.of(r.strain, r.energy_ev) for k, r in
           {k: _kinked(0.055, k=1000.0 + 10 * k) for k in (1, 2, 3)}.items()}
    m3 = VM.case_metrics({k: _kinked(0.05, k=1000.0 + 10 * k) for k in (1, 2, 3)}, qc3)
    assert not any("buckling" in w for w in VM.acceptance(m3))
    # one model never buckles
    m4 = VM.case_metrics(lmp, {1: VM.Run.of(lmp[1].strain, 0.5 * 1000 * lmp[1].strain ** 2)})
    assert m4["buckling_strain_qc"] is None and m4["max_rel_error_post"] is None
    assert any("only one model" in w for w in VM.acceptance(m4))


# ---- calibration staleness


def _params_repo(tmp_path: Path) -> Path:
    rec = tmp_path / "calibration" / "records"
    rec.mkdir(parents=True)
    prov = {}
    for mode in ("pull", "shear"):
        for kind in ("csv", "json"):
            (rec / f"sp3_{mode}.{kind}").write_text(f"{mode} {kind}\n")
        prov[mode] = {f"{k}_file": f"calibration/records/sp3_{mode}.{k}" for k in ("csv", "json")}
        prov[mode].update({f"{k}_sha256": hashlib.sha256(f"{mode} {k}\n".encode()).hexdigest()
                           for k in ("csv", "json")})
    p = tmp_path / "calibration" / "bridge_params.json"
    p.write_text(json.dumps({"bridges": {"sp3": {"provenance": prov}}}))
    return p


def test_params_staleness(tmp_path):
    p = _params_repo(tmp_path)
    assert VM.params_staleness(p, tmp_path) == []
    assert VM.params_staleness(p, tmp_path, ["sp3"]) == []
    assert "no parameters for bridge type 'sp2_parallel'" in VM.params_staleness(
        p, tmp_path, ["sp2_parallel"])[0]
    (tmp_path / "calibration" / "records" / "sp3_shear.csv").write_text("changed\n")
    why = VM.params_staleness(p, tmp_path)
    assert len(why) == 1 and "sp3_shear.csv changed" in why[0]
    (tmp_path / "calibration" / "records" / "sp3_pull.json").unlink()
    assert any("sp3_pull.json is missing" in w for w in VM.params_staleness(p, tmp_path))
    p.write_text("{not json")
    assert "unreadable" in VM.params_staleness(p, tmp_path)[0]
    p.unlink()
    assert "missing" in VM.params_staleness(p, tmp_path)[0]


def test_committed_params_are_fresh():
    assert VM.params_staleness(REPO / "calibration" / "bridge_params.json", REPO, ["sp3"]) == []


# ---- scenes and driver


def _load_driver():
    spec = importlib.util.spec_from_file_location("run_validate",
                                                  REPO / "validation" / "run_validate.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["run_validate"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_fig4_scenes_follow_the_dwcnt_scene():
    base = json.loads((REPO / "scenes" / "dwcnt_compression.json").read_text())
    length = 25 * math.sqrt(3) * BL.A0_A
    for name, params in (("fig4_nonbridged", None), ("fig4_sp3_calibrated", "calibrated"),
                         ("fig4_sp3_paper", "paper"), ("fig4_sp3_plain", "plain_curvature")):
        s = json.loads((REPO / "scenes" / f"{name}.json").read_text())
        assert s["name"] == name and s["length_a"] == pytest.approx(length, abs=1e-3)
        # Only the stopping test differs from the DWCNT scene, by design: 1e-5 instead of
        # 1e-4 eV/A, so that no step stops on the unstable straight branch (README).
        assert s["solver"].pop("gradient_rms_tolerance_ev_per_a") == 1e-5
        assert s["mesh"].pop("span_a") == 2.0
        rest = {k: v for k, v in s.items() if k not in ("name", "description", "length_a",
                                                         "bridges")}
        expected = json.loads(json.dumps(base))
        expected["solver"].pop("gradient_rms_tolerance_ev_per_a")
        expected["mesh"].pop("span_a")
        assert rest == {k: v for k, v in expected.items() if k not in ("name", "description",
                                                                       "length_a")}
        if params is None:
            assert "bridges" not in s
        else:
            assert s["bridges"] == {"type": "sp3", "density": F4.DEFAULT_RHO, "params": params}


def test_site_scene_holds_the_atomistic_bridge_sites():
    """scenes/fig4_sp3_sites.json places its discrete bridges where the atomistic builder
    puts them (placement seed 1): angle as built, axial position shifted by half the
    difference between the QC reference length and the built tube's extent."""
    s = json.loads((REPO / "scenes" / "fig4_sp3_sites.json").read_text())
    tube = F4.bridged_tube(F4.DEFAULT_RHO, seed=1)
    z = tube.positions[:, 2]
    offset = 0.5 * (s["length_a"] - (z.max() - z.min()))
    expected = sorted((b["phi_rad"], b["z_a"] - z.min() + offset) for b in tube.bridges)
    got = sorted(tuple(x) for x in s["bridges"]["sites"])
    assert len(got) == len(expected) == 5
    for (p1, z1), (p2, z2) in zip(got, expected):
        assert p1 == pytest.approx(p2, abs=1e-5) and z1 == pytest.approx(z2, abs=1e-3)
    assert s["bridges"]["density"] == F4.DEFAULT_RHO


def test_qc_variant_and_diagnosis():
    rv = _load_driver()
    before = (REPO / "scenes" / "fig4_nonbridged.json").read_text()
    v = rv.qc_variant("scenes/fig4_nonbridged.json", 3)
    assert v["imperfection"]["seed"] == 3 and v["output"]["vtu_every"] == 0
    assert v["imperfection"]["amplitude_a"] == 0.002 and v["name"].endswith("-seed3")
    assert (REPO / "scenes" / "fig4_nonbridged.json").read_text() == before
    msg = rv.diagnose("Error: scene x: unknown field `bridges`, expected one of `name`, ...")
    assert "does not know the scene field `bridges`" in msg
    assert "cannot run scenes" in rv.diagnose("error: this binary was built without it")


FAKE_CNTQC = '''#!{python}
import hashlib, json, sys
from pathlib import Path
args = sys.argv[1:]
scene_file = Path(args[1])
out = Path(args[args.index("--out") + 1])
scene = json.loads(scene_file.read_text())
if "bridges" in scene:
    print("Error: " + str(scene_file) + ": unknown field `bridges`, expected one of `name`",
          file=sys.stderr)
    sys.exit(1)
out.mkdir(parents=True, exist_ok=True)
n = scene["loading"]["steps"]
rows = ["step,target_step,load,energy_ev,reaction,converged"]
for i in range(n + 1):
    s = scene["loading"]["max_strain"] * i / n
    sb = 0.05
    e = 5000 * s * s if s <= sb else 5000 * sb * sb + 0.3 * 10000 * sb * (s - sb)
    e *= 1 + 0.001 * scene["imperfection"]["seed"]
    rows.append(f"{{i}},{{i}},{{s}},{{e}},{{10000 * s}},true")
(out / "steps.csv").write_text("\\n".join(rows) + "\\n")
(out / "provenance.json").write_text(json.dumps({{"complete": True, "summary": {{}}}}))
'''


def test_driver_with_stand_ins(tmp_path, monkeypatch):
    """Fake LAMMPS curves and a stand-in cntqc that rejects `bridges`: the non-bridged case is
    evaluated and passes, the bridged ones are reported as not evaluated (exit status 2), the
    outputs are written and readable, the QC runs are cached."""
    rv = _load_driver()
    monkeypatch.setenv("CNTQC_CACHE", str(tmp_path / "cache"))
    fake = tmp_path / "cntqc"
    fake.write_text(FAKE_CNTQC.format(python=sys.executable))
    fake.chmod(0o755)

    def fake_lammps(cases, seeds, jobs, force, cache_only):
        out = {}
        for c in cases:
            out[c] = {}
            for k in seeds:
                r = _kinked(0.05, k=10000.0 * (1 + 0.002 * k))
                curve = [{"strain": float(s), "energy_ev": float(e), "converged": True}
                         for s, e in zip(r.strain, r.energy_ev)]
                out[c][k] = BL.BenchRun(tmp_path, {"wall_s": {"total": 100.0 + k},
                                                    "steps_unconverged": 0}, curve)
        return out

    monkeypatch.setattr(rv, "run_lammps", fake_lammps)
    out = tmp_path / "fig4"
    rc = rv.main(["--cntqc", str(fake), "--seeds", "1", "2", "--out", str(out), "--jobs", "1",
                  "--no-calibrate"])
    assert rc == 2
    m = json.loads((out / "metrics.json").read_text())
    nb = m["cases"]["nonbridged"]
    assert nb["passes"] and nb["buckling_strain_lammps"] == pytest.approx(0.05)
    assert nb["buckling_strain_qc"] == pytest.approx(0.05)
    assert nb["rms_rel_error_prebuckling"] < 0.01 and nb["seeds_qc"] == [1, 2]
    assert nb["lammps_wall_s"] == pytest.approx(101.5) and nb["qc_wall_s"] > 0
    sp3 = m["cases"]["sp3_calibrated"]
    assert sp3["passes"] is None and "bridges" in sp3["qc_status"][0]
    assert any("sp3_sites" in x for x in m["missing"])  # gated, not evaluated: exit 2
    with open(out / "curves.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["model", "case", "seed", "step", "strain", "energy_ev", "converged"]
    assert {(r["model"], r["case"]) for r in rows} == {("lammps", "nonbridged"), ("lammps", "sp3"),
                                                       ("qc", "nonbridged")}
    with open(out / "ensemble.csv") as f:
        ens = list(csv.DictReader(f))
    assert {r["seeds_converged"] for r in ens} == {"2"}
    assert (out / "fig4.png").stat().st_size > 1000
    # a second run takes the QC runs from the cache (same timings); another binary re-runs
    assert rv.main(["--cntqc", str(fake), "--seeds", "1", "2", "--out", str(out), "--jobs", "1",
                    "--no-calibrate", "--cases", "nonbridged"]) == 0
    again = json.loads((out / "metrics.json").read_text())["cases"]["nonbridged"]
    assert again["qc_wall_s_per_seed"] == nb["qc_wall_s_per_seed"]
    fake.write_text("#!/bin/sh\nexit 7\n")
    assert rv.main(["--cntqc", str(fake), "--seeds", "1", "--out", str(out), "--jobs", "1",
                    "--no-calibrate", "--cases", "nonbridged"]) == 2


# ---- one tiny bridged LAMMPS run


def test_tiny_bridged_lammps_run(tmp_path, lmp_info):
    """8 periods, 2 bridges at 1 %, one step: the bridges stay 4-coordinated after the free
    relaxation, the run is cached, the seeds are recorded."""
    o = F4.Fig4Options(case="sp3", seed=2, periods=8, steps=1, max_strain=0.0025)
    r = F4.run(o, root=tmp_path, quiet=True)
    assert not r.cached and not list(tmp_path.glob("*.partial-*"))
    assert r.run["fig4"]["seed"] == 2 and r.run["fig4"]["placement"]["placement_seed"] == 1
    assert r.run["fig4"]["placement"]["bridges"] == 2
    coord = r.run["checks"]["bridge_coordination_after_relaxation"]
    assert len(coord) == 2 and all(c["count"] == 4 and c["intended"] for c in coord)
    assert r.run["variables"]["extra_types"] == "1" and r.run["variables"]["nudge_seed"] == "2"
    assert all(c["converged"] for c in r.curve) and r.curve[1]["energy_ev"] > 0
    assert F4.run(o, root=tmp_path, quiet=True).cached
