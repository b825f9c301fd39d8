"""`make bench` (bench/run_bench.py, cntqc_calib.bench_metrics, cntqc_calib.bench_lammps): the
metrics on synthetic curves, the scene merge, the cache keys, and one tiny LAMMPS run."""

from __future__ import annotations

import csv
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from cntqc_calib import bench_lammps as BL
from cntqc_calib import bench_metrics as M

REPO = Path(__file__).resolve().parents[2]


def _linear_then_flat(k=1000.0, eb=0.05, n=33, smax=0.08):
    """Force k s up to eb, then constant k eb (a plateau); energy its integral."""
    s = np.linspace(0.0, smax, n)
    f = np.where(s <= eb, k * s, k * eb)
    e = np.where(s <= eb, 0.5 * k * s * s, 0.5 * k * eb * eb + k * eb * (s - eb))
    return M.Curve.of(s, e, f)


def test_buckling_strain_softening_and_drop():
    c = _linear_then_flat(eb=0.05)
    b = M.buckling(c)
    assert b["strain"] == pytest.approx(0.05) and b["kind"] == "softening"
    assert b["initial_stiffness_ev_per_a"] == pytest.approx(1000.0)
    # a force drop after 0.04
    s = np.linspace(0, 0.08, 33)
    f = np.where(s <= 0.04 + 1e-12, 1000 * s, 10.0)
    assert M.buckling_strain(M.Curve.of(s, 0.5 * 1000 * s * s, f)) == pytest.approx(0.04)
    # a straight line never buckles; unconverged points are ignored
    conv = np.ones(33, bool)
    conv[20] = False
    f2 = 1000 * s
    f2[20] = -5.0
    assert M.buckling(M.Curve.of(s, 0.5 * 1000 * s * s, f2, conv)) is None


def test_err_pre_rel_known_value_and_window():
    ref = _linear_then_flat(eb=0.05)
    # 2 % too stiff everywhere: relative error (E - Eref) / max Eref = 0.02 * s^2 / eb^2
    s = ref.strain
    off = M.Curve.of(s, 1.02 * ref.energy_ev, 1.02 * ref.force_ev_per_a)
    r = M.err_pre_rel(off, ref)
    sel = (s > 0) & (s <= 0.05 + 1e-12)
    expect = np.sqrt(np.mean((0.02 * s[sel] ** 2 / 0.05**2) ** 2))
    assert r["err"] == pytest.approx(expect, rel=1e-12)
    assert r["points"] == sel.sum() and r["window_end"] == pytest.approx(0.05)
    # pointwise: 2 % at every point
    assert r["max_pointwise"] == pytest.approx(0.02, rel=1e-12)
    # post-buckling differences do not count
    e2 = ref.energy_ev.copy()
    e2[s > 0.05 + 1e-12] *= 1.5
    assert M.err_pre_rel(M.Curve.of(s, e2, ref.force_ev_per_a), ref)["err"] == pytest.approx(0)
    # an explicit window end
    assert M.err_pre_rel(off, ref, 0.02)["points"] == 8


def test_interpolation_exact_at_points_and_accurate_between():
    s = np.linspace(0, 0.08, 33)
    c = M.Curve.of(s, 500 * s * s, 1000 * s)
    assert np.array_equal(M.interpolate(c, s[1:5]), c.energy_ev[1:5])
    mid = 0.5 * (s[1:] + s[:-1])
    e = M.interpolate(c, mid)
    assert np.max(np.abs(e - 500 * mid**2) / (500 * mid**2)) < 1e-12  # exact on E ~ s^2
    cubic = M.Curve.of(s, 500 * s * s + 3000 * s**3, 1000 * s)
    exact = 500 * mid**2 + 3000 * mid**3
    assert np.max(np.abs(M.interpolate(cubic, mid) - exact)) / exact.max() < 1e-4
    assert np.isnan(M.interpolate(c, [0.09])[0])
    # a curve on another grid (half steps) against it: only interpolation error remains
    s2 = np.linspace(0, 0.05, 41)
    other = M.Curve.of(s2, 500 * s2 * s2, 1000 * s2)
    assert M.err_pre_rel(other, c, 0.05)["err"] < 1e-12


def test_spread_and_last_common_strain():
    a = _linear_then_flat()
    conv = np.ones(33, bool)
    conv[30:] = False
    b = M.Curve.of(a.strain, a.energy_ev, a.force_ev_per_a, conv)
    assert M.last_common_strain([a, b]) == pytest.approx(a.strain[29])
    sp = M.spread([1.0, 2.0, 3.0, None])
    assert sp == {"mean": 2.0, "min": 1.0, "max": 3.0, "std": pytest.approx(np.std([1, 2, 3])),
                  "n": 3}
    assert M.spread([])["mean"] is None


def test_deep_merge():
    base = {"mesh": {"span_a": 2.5, "quadrature": [2, 2]}, "vdw": {"pairs": "all", "q": [2, 2]},
            "name": "a"}
    over = {"mesh": {"span_a": 5.0}, "vdw": {"q": [4, 4], "model": "local"}, "name": "b"}
    m = M.deep_merge(base, over)
    assert m == {"mesh": {"span_a": 5.0, "quadrature": [2, 2]},
                 "vdw": {"pairs": "all", "q": [4, 4], "model": "local"}, "name": "b"}
    assert base["mesh"]["span_a"] == 2.5  # untouched
    assert M.deep_merge(base, {"vdw": None})["vdw"] is None
    m["vdw"]["q"][0] = 9
    assert over["vdw"]["q"] == [4, 4]  # no shared lists


def test_cache_keys_change_with_inputs():
    scene = {"mesh": {"span_a": 2.5}}
    k = M.qc_cache_key(scene, "abc", 2)
    assert k == M.qc_cache_key(json.loads(json.dumps(scene)), "abc", 2)
    assert k != M.qc_cache_key({"mesh": {"span_a": 2.50001}}, "abc", 2)
    assert k != M.qc_cache_key(scene, "abd", 2)
    assert k != M.qc_cache_key(scene, "abc", 1)
    files = {"tube.data": b"x"}
    h = BL.input_hash("deck", files, {"a": 1}, 2, "v")
    assert h == BL.input_hash("deck", dict(files), {"a": "1"}, 2, "v")
    assert h != BL.input_hash("deck ", files, {"a": 1}, 2, "v")
    assert h != BL.input_hash("deck", {"tube.data": b"y"}, {"a": 1}, 2, "v")
    assert h != BL.input_hash("deck", files, {"a": 2}, 2, "v")
    assert h != BL.input_hash("deck", files, {"a": 1}, 1, "v")


def _load_run_bench():
    spec = importlib.util.spec_from_file_location("run_bench", REPO / "bench" / "run_bench.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["run_bench"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def test_settings_file_and_scene_variants():
    rb = _load_run_bench()
    cfg = rb.load_config(REPO / "bench" / "settings.json")
    for tube, spec in cfg.tubes.items():
        assert spec["reference"] in {s.name for s in cfg.settings if s.enabled}
        assert spec["lammps_case"] in BL.CASES
    s = cfg.by_name("dwcnt_span5_exact_q2")
    scene = rb.scene_for(cfg, s, 7, quick=False)
    assert scene["mesh"]["span_a"] == 5.0 and scene["vdw"]["quadrature"] == [2, 2]
    assert scene["vdw"]["model"] == "exact" and scene["solver"]["preconditioner"] == "shell"
    assert scene["imperfection"]["seed"] == 7 and scene["name"] == "dwcnt_span5_exact_q2-seed7"
    assert scene["walls"] == [[5, 5], [10, 10]] and scene["output"]["vtu_every"] == 0
    base = cfg.by_name("dwcnt_span4_local")
    committed = json.loads((REPO / "scenes" / "dwcnt_compression.json").read_text())
    got = rb.scene_for(cfg, base, 1, quick=False)
    assert {k: v for k, v in got.items() if k not in ("name", "output")} == \
        {k: v for k, v in committed.items() if k not in ("name", "output")}
    assert any(not s.enabled for s in cfg.settings)
    mw = json.loads((REPO / "scenes" / "mwcnt10_piece_compression.json").read_text())
    assert mw["walls"] == [[n, n] for n in range(5, 55, 5)] and mw["length_a"] == 60.0
    # The 10-wall piece stays on the straight branch (LAMMPS leaves it at 2 %), the same
    # path in both models.
    assert mw["loading"] == {"kind": "compression", "max_strain": 0.0175, "steps": 7}
    assert rb.lammps_path(cfg, "mwcnt10", quick=False) == (7, 0.0175)
    assert all(s.seeds == [1] for s in cfg.settings if s.tube == "mwcnt10")
    assert rb.lammps_path(cfg, "dwcnt", quick=False) == (32, 0.08)


def test_analyse_synthetic_runs(tmp_path):
    """The whole report on made-up curves: errors, choice, speed-up."""
    rb = _load_run_bench()
    cfg = rb.load_config(REPO / "bench" / "settings.json")
    ref = _linear_then_flat(eb=0.05)

    def qc(name, scale, wall, seed=1, tube="dwcnt"):
        rows = [{"step": i, "target_step": i, "load": s, "energy_ev": scale * e,
                 "reaction": scale * f, "converged": "true", "iterations": 10,
                 "evaluations": 12, "wall_time_s": wall / 100} for i, (s, e, f) in
                enumerate(zip(ref.strain, ref.energy_ev, ref.force_ev_per_a))]
        meta = {"wall_s": wall, "complete": True, "returncode": 0, "peak_rss_mb": 10.0,
                "cpu_s": wall}
        return rb.QcRun(name, tube, seed, tmp_path, meta, rows,
                        {"summary": {"dofs": 100, "relax_seconds": wall / 10},
                         "relaxation": {"evaluations": 50}})

    ref_name = cfg.tubes["dwcnt"]["reference"]
    sel = [cfg.by_name(n) for n in (ref_name, "dwcnt_span2.5_exact_q2_plain", "dwcnt_span5_local")]
    for s in sel:
        s.seeds = [1]
    runs = {(ref_name, 1): qc(ref_name, 1.0, 100.0),
            ("dwcnt_span2.5_exact_q2_plain", 1): qc("dwcnt_span2.5_exact_q2_plain", 1.005, 10.0),
            ("dwcnt_span5_local", 1): qc("dwcnt_span5_local", 1.05, 2.0)}
    with open(tmp_path / "curve.csv", "w") as f:
        f.write("step,strain,energy_ev,force_ev_per_a,converged,iterations,fmax_ev_per_a,wall_s\n")
        for i, (s_, e_, f_) in enumerate(zip(ref.strain, ref.energy_ev, ref.force_ev_per_a)):
            f.write(f"{i},{s_},{e_},{f_},true,5,1e-5,2.0\n")
    lmp = {"dwcnt": {"dir": tmp_path, "curve": ref,
                     "run": {"wall_s": {"total": 200.0, "free_relaxation": 10.0}, "atoms": 1500,
                             "nprocs": 2,
                             "length_a": 60.3, "protocol": {"steps": 32, "max_strain": 0.08},
                             "steps_unconverged": 0, "minimiser": {}, "lammps_version": "x",
                             "input_hash": "h", "date": "d"}}}
    rows, aggs, tubes = rb.analyse(cfg, runs, lmp, sel)
    assert len(rows) == 3
    t = tubes["dwcnt"]
    assert t["chosen_setting"] == "dwcnt_span2.5_exact_q2_plain"  # span5 is faster but 5 % off
    assert t["speedup"] == pytest.approx(20.0)
    # to the LAMMPS buckling strain 0.05 (21 steps): LAMMPS 10 + 21 * 2 s, QC 1 + 21 * 0.1 s
    assert t["lammps_wall_s_pre_buckling"] == pytest.approx(52.0)
    assert t["speedup_pre_buckling"] == pytest.approx(52.0 / 3.1)
    r25 = next(r for r in rows if r["setting"] == "dwcnt_span2.5_exact_q2_plain")
    assert r25["evaluations_total"] == 50 + 12 * 33 and r25["buckling_strain"] == pytest.approx(0.05)
    assert r25["err_pre_rel"] == pytest.approx(r25["err_pre_rel_lammps"])
    # 0.5 % too stiff at every step
    assert r25["err_pre_max_pointwise"] == pytest.approx(0.005, rel=1e-9)
    assert t["qc_rel_error_pointwise"] == pytest.approx(0.005, rel=1e-9)
    rb.write_results(tmp_path / "results.csv", rows)
    with open(tmp_path / "results.csv") as f:
        got = list(csv.DictReader(f))
    assert len(got) == 3 and float(got[1]["wall_s"]) == 10.0
    rb.write_pareto(tmp_path / "pareto.png", aggs, tubes, 0.01)
    assert (tmp_path / "pareto.png").stat().st_size > 1000


def test_tiny_lammps_run(tmp_path, lmp_info):
    """A (5,5) wall of 4 periods, 2 steps of 0.25 %, one process: the files and the physics."""
    case = BL.Case("tiny", ((5, 5),), 4, 2, 0.005, "")
    s = BL.Settings(steps=2, max_strain=0.005, nprocs=1)
    r = BL.run_case(case, s, root=tmp_path, quiet=True)
    assert not r.cached and r.dir.name == r.run["input_hash"]
    assert not list(tmp_path.glob("*.partial-*"))
    with open(r.dir / "curve.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[:6] == ["step", "strain", "energy_ev", "force_ev_per_a", "converged",
                                 "iterations"]
    assert [float(x["strain"]) for x in rows] == pytest.approx([0.0, 0.0025, 0.005])
    e = [float(x["energy_ev"]) for x in rows]
    assert abs(e[0]) < 1e-6 and 0 < e[1] < e[2]
    assert all(x["converged"] == "true" for x in rows)
    run = json.loads((r.dir / "run.json").read_text())
    assert run["atoms"] == 80 and run["nprocs"] == 1 and run["walls"] == [[5, 5]]
    assert run["minimiser"]["ftol_ev_per_a"] == 1e-4 and run["minimiser"]["etol"] == 0.0
    w = run["wall_s"]
    assert w["total"] >= w["free_relaxation"] > 0 and w["loading"] > 0
    again = BL.run_case(case, s, root=tmp_path, quiet=True)
    assert again.cached and again.curve[2]["energy_ev"] == pytest.approx(e[2])


FAKE_CNTQC = '''#!{python}
import hashlib, json, sys
from pathlib import Path
args = sys.argv[1:]
assert args[0] == "run" and "--force" in args and "--quiet" in args
scene_file = Path(args[1])
out = Path(args[args.index("--out") + 1])
scene = json.loads(scene_file.read_text())
k = 1000.0 / scene["mesh"]["span_a"]
out.mkdir(parents=True, exist_ok=True)
n = scene["loading"]["steps"]
rows = ["step,target_step,load,energy_ev,reaction,converged,iterations,evaluations"]
for i in range(n + 1):
    s = scene["loading"]["max_strain"] * i / n
    rows.append(f"{{i}},{{i}},{{s}},{{0.5 * k * s * s * 60}},{{k * s}},true,3,4")
(out / "steps.csv").write_text("\\n".join(rows) + "\\n")
(out / "provenance.json").write_text(json.dumps({{
    "complete": True, "threads": 2,
    "scene_sha256": hashlib.sha256(scene_file.read_bytes()).hexdigest(),
    "summary": {{"dofs": 10, "relaxed_length_a": 60.0}}, "relaxation": {{"evaluations": 7}}}}))
'''


def test_qc_runner_and_cache(tmp_path, monkeypatch):
    """run_qc with a stand-in binary: outputs read back, cached by key, a new key re-runs."""
    rb = _load_run_bench()
    monkeypatch.setenv("CNTQC_CACHE", str(tmp_path / "cache"))
    fake = tmp_path / "cntqc"
    fake.write_text(FAKE_CNTQC.format(python=sys.executable))
    fake.chmod(0o755)
    cfg = rb.load_config(REPO / "bench" / "settings.json")
    s = cfg.by_name("dwcnt_span5_local")
    scene = rb.scene_for(cfg, s, 1, quick=True)
    root = tmp_path / "qc"
    key = M.qc_cache_key(scene, rb.sha256_file(fake), 2)
    assert rb.load_qc(root, s, 1, key) is None
    r = rb.run_qc(root, s, 1, scene, fake, "sha", 2, key)
    assert r.ok and r.meta["complete"] and r.meta["wall_s"] > 0 and r.meta["peak_rss_mb"] > 0
    st = rb.qc_stats(r)
    assert st["evaluations_total"] == 7 + 4 * 5 and st["evaluations_max_per_step"] == 4
    again = rb.load_qc(root, s, 1, key)
    assert again is not None and again.meta["wall_s"] == r.meta["wall_s"]
    assert rb.load_qc(root, s, 1, M.qc_cache_key(scene, "other", 2)) is None
    # a rebuilt binary that cannot run scenes: the older output of the same scene must not
    # pass for its run, and the sweep stops with the binary's message
    broken = tmp_path / "cntqc-broken"
    broken.write_text("#!/bin/sh\necho 'Error: this binary was built without it' >&2\nexit 1\n")
    broken.chmod(0o755)
    with pytest.raises(SystemExit, match="built without"):
        rb.run_qc(root, s, 1, scene, broken, "sha2", 2, "k3")
    assert rb.load_qc(root, s, 1, key) is None
    # a scene the binary rejects: no output of this scene, reported as failed
    bad = dict(scene, mesh="oops")
    r2 = rb.run_qc(root, s, 1, bad, fake, "sha", 2, "k2")
    assert not r2.ok and r2.meta["returncode"] != 0
