"""bench/post_buckling.py: the case scenes built from the committed config, and the row read
back from a run directory (a stand-in run: its steps, morphology and provenance files)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _load():
    spec = importlib.util.spec_from_file_location("post_buckling", REPO / "bench" / "post_buckling.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["post_buckling"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_the_cases_are_the_base_scene_with_graded_ends_and_one_change_each():
    pb = _load()
    cfg = json.loads((REPO / "bench" / "post_buckling.json").read_text())
    sc = pb.scenes(cfg)
    base = json.loads((REPO / cfg["base_scene"]).read_text())
    assert len(sc) == len(cfg["cases"]) and len({s["name"] for s in sc.values()}) == len(sc)
    for name, s in sc.items():
        assert s["mesh"]["end_span_a"] == 0.4 and s["mesh"]["end_zone_a"] == 10.0
        assert s["loading"] == base["loading"] and s["vdw"] == base["vdw"]
    assert sc["span1.0"]["mesh"]["span_a"] == 1.0 and "columns" not in sc["span1.0"]["mesh"]
    assert sc["span2.5_around1.5"]["mesh"]["columns"] == [14, 28]
    assert sc["span2.5_q3"]["mesh"]["quadrature"] == [3, 3]
    assert base["mesh"].get("end_span_a") is None  # the base scene is not changed


def test_a_run_directory_reads_back_as_one_row(tmp_path):
    pb = _load()
    run = tmp_path / "span2.5"
    run.mkdir()
    (run / "steps.csv").write_text(
        "step,target_step,load,energy_ev,converged,evaluations,phase\n"
        "1,1,0.02,10.0,true,5,I\n2,2,0.04,40.0,true,6,I\n3,3,0.06,70.0,true,30,II\n"
        "4,4,0.08,80.0,false,900,II\n")
    (run / "morphology.csv").write_text(
        "step,load,wall,amplitude_a,rms_deviation_a,smooth_amplitude_a,periodic_amplitude_a,"
        "wave_number,axial_wavelength_a,helicity\n"
        "3,0.06,0,1,0.5,0.1,0.9,2,27.5,0\n3,0.06,1,2,0.7,0.2,1.9,2,27.5,0\n")
    (run / "provenance.json").write_text(json.dumps({
        "scene": {"mesh": {"span_a": 2.5, "quadrature": [2, 2]}},
        "mesh": {"dofs": 2000, "walls": [{"columns": 9, "axial_spans": 26},
                                         {"columns": 17, "axial_spans": 26}]},
        "summary": {"buckling_load": 0.04}, "relaxation": {"evaluations": 7}}))
    row = pb.collect("span2.5", run, 12.5)
    assert row["columns"] == "9/17" and row["axial_spans"] == 26 and row["dofs"] == 2000
    # The unconverged last step is left out; the pre-buckling energy is at the drop.
    assert row["post_strain"] == pytest.approx(0.06) and row["energy_post_ev"] == 70.0
    assert row["energy_pre_ev"] == 40.0 and row["evaluations"] == 7 + 5 + 6 + 30
    assert row["wave_number"] == "2" and row["periodic_amplitude_a"] == "1.9"
    assert row["complete"] is False and row["last_converged_strain"] == pytest.approx(0.06)
    # At a common strain that every case reached.
    assert pb.converged_loads(pb.converged_steps(run)) == {0.02, 0.04, 0.06}
    assert pb.collect("span2.5", run, 12.5, strain=0.04)["energy_post_ev"] == 40.0
    with pytest.raises(SystemExit, match="no converged step at strain 0.08"):
        pb.collect("span2.5", run, 12.5, strain=0.08)


def test_the_limit_of_a_known_power_law_is_recovered():
    pb = _load()
    h = [2.5, 2.0, 1.5, 1.25, 1.0]
    fit = pb.extrapolate(h, [200.0 + 3.0 * x ** 2.4 for x in h])
    assert fit["energy_limit_ev"] == pytest.approx(200.0, abs=0.05)
    assert fit["order"] == pytest.approx(2.4, abs=0.02)
    assert pb.extrapolate([2.0, 1.0], [1.0, 2.0]) is None


def test_the_piece_config_changes_one_thing_per_case_from_the_34nm_setting():
    pb = _load()
    cfg = json.loads((REPO / "bench" / "post_buckling_mwcnt10.json").read_text())
    sc = pb.scenes(cfg)
    assert cfg["reference"] in sc
    scene34 = json.loads((REPO / "scenes" / "mwcnt10_compression.json").read_text())
    quick = sc["span6_tol1e-3"]
    # The 34 nm scene's setting, on the piece.
    for key in ("span_a", "end_span_a", "end_zone_a", "quadrature"):
        assert quick["mesh"][key] == scene34["mesh"][key]
    assert quick["vdw"]["model"] == scene34["vdw"]["model"] == "local"
    assert quick["solver"]["gradient_rms_tolerance_ev_per_a"] == (
        scene34["solver"]["gradient_rms_tolerance_ev_per_a"])
    assert quick["solver"]["preconditioner"] == scene34["solver"]["preconditioner"]
    ref = sc["reference"]
    assert ref["vdw"]["model"] == "exact" and ref["vdw"]["quadrature"] == [3, 3]
    assert ref["mesh"]["span_a"] == 2.5 and ref["mesh"]["end_span_a"] == 0.5
    assert ref["solver"]["gradient_rms_tolerance_ev_per_a"] == 1e-4
    for s in sc.values():
        assert s["loading"] == {"kind": "compression", "max_strain": 0.04, "steps": 16}
        assert s["walls"] == scene34["walls"] and s["length_a"] == 60.0


def test_each_case_is_compared_with_the_reference_where_both_converged():
    pb = _load()
    steps = {
        "ref": [{"load": "0", "energy_ev": "0"}, {"load": "0.01", "energy_ev": "10"},
                {"load": "0.02", "energy_ev": "40"}, {"load": "0.03", "energy_ev": "50"}],
        "a": [{"load": "0", "energy_ev": "0"}, {"load": "0.01", "energy_ev": "10.1"},
              {"load": "0.02", "energy_ev": "38"}],
    }
    long, summary = pb.against_reference(steps, "ref")
    a = [r for r in long if r["case"] == "a"]
    # The unloaded state (zero energy) is not compared; 0.03 is missing from a.
    assert [r["load"] for r in a] == [0.01, 0.02]
    assert a[0]["rel_error"] == pytest.approx(0.01) and a[1]["rel_error"] == pytest.approx(-0.05)
    assert summary["a"] == {"max_abs_rel_error": pytest.approx(0.05), "worst_load": 0.02,
                            "loads_compared": 2, "loads_missing": 1}
    assert summary["ref"]["max_abs_rel_error"] == 0.0 and summary["ref"]["loads_missing"] == 0


def test_a_relaxed_audit_splits_the_error_into_model_and_the_rest():
    pb = _load()
    steps = {
        "ref": [{"load": "0", "energy_ev": "0"}, {"load": "0.01", "energy_ev": "10"},
                {"load": "0.02", "energy_ev": "40"}],
        # The audit model on a's branch: 10.0 and 41 eV; one minimisation failed (nan).
        "a": [{"load": "0", "energy_ev": "0", "energy_audit_relaxed_ev": "0"},
              {"load": "0.01", "energy_ev": "10.1", "energy_audit_relaxed_ev": "10.0"},
              {"load": "0.02", "energy_ev": "41.41", "energy_audit_relaxed_ev": "41"}],
        "b": [{"load": "0", "energy_ev": "0"}, {"load": "0.01", "energy_ev": "10.2"},
              {"load": "0.02", "energy_ev": "39"}],
    }
    long, summary = pb.against_reference(steps, "ref")
    a = [r for r in long if r["case"] == "a"]
    assert a[0]["model_error"] == pytest.approx(0.01) and a[0]["audit_rel_error"] == 0.0
    assert a[1]["model_error"] == pytest.approx(0.01)
    assert a[1]["audit_rel_error"] == pytest.approx(0.025)
    assert a[1]["rel_error"] == pytest.approx(0.03525)
    assert summary["a"]["max_abs_model_error"] == pytest.approx(0.01)
    assert summary["a"]["max_abs_audit_rel_error"] == pytest.approx(0.025)
    # A case without an audit keeps its comparison; its audit columns are empty.
    assert summary["b"]["max_abs_model_error"] is None
    assert all(r["model_error"] is None for r in long if r["case"] == "b")
    steps["a"][2]["energy_audit_relaxed_ev"] = "nan"
    _, summary = pb.against_reference(steps, "ref")
    assert summary["a"]["max_abs_audit_rel_error"] == 0.0
    # Without any audit the rows and the summary are those of the plain comparison.
    del steps["a"]
    long, summary = pb.against_reference(steps, "ref")
    assert "model_error" not in long[0] and "max_abs_model_error" not in summary["b"]


def test_the_audit_config_audits_piece_cases_in_the_other_model():
    pb = _load()
    audit = pb.scenes(json.loads((REPO / "bench" / "post_buckling_mwcnt10_audit.json").read_text()))
    piece = pb.scenes(json.loads((REPO / "bench" / "post_buckling_mwcnt10.json").read_text()))
    for name, s in audit.items():
        a = s["vdw"].pop("audit")
        # The same run as the piece study's case of that name, audited in the other model.
        p = piece[name]
        p.pop("name"), s.pop("name")
        assert s == p, name
        assert a["relax"] and a["gradient_rms_tolerance_ev_per_a"] == 1e-4
        assert a["model"] == ("local" if s["vdw"]["model"] == "exact" else "exact")


def test_the_solver_plot_draws_evaluations_and_curvatures(tmp_path):
    pb = _load()
    steps = {
        "a": [{"load": "0", "evaluations": "1", "lowest_curvature": "NaN", "escapes": "0"},
              {"load": "0.01", "evaluations": "12", "lowest_curvature": "NaN", "escapes": "0"}],
        "a_check": [{"load": "0", "evaluations": "1", "lowest_curvature": "NaN", "escapes": "0"},
                    {"load": "0.01", "evaluations": "40", "lowest_curvature": "0.3", "escapes": "0"},
                    {"load": "0.02", "evaluations": "90", "lowest_curvature": "-0.1",
                     "escapes": "1"}],
    }
    out = tmp_path / "solver.png"
    pb.plot_solver(steps, out, "title", 0.0)
    assert out.stat().st_size > 10_000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
