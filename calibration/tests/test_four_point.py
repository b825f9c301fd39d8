"""The four-point bending reader: the central curvature of a known arc, a ripple placed
under a loading roller found there with its wavelength, the moments read from a run's log,
and clear errors for a scene of another load."""

import json

import numpy as np
import pytest

from cntqc_calib import four_point
from cntqc_calib.wall_map import WallMapError
from test_wall_map import bent_wall, write_vtu

GEOM = four_point.Geometry(length_a=1080.0, support_span_a=980.0, load_span_a=630.0)


def along_z(pts, length=1080.0):
    """bent_wall is centred at z = 0; the scenes' tube runs from z = 0 to L."""
    out = pts.copy()
    out[..., 2] += length / 2
    return out


def test_the_central_curvature_of_an_arc_is_its_inverse_radius():
    for bend in (9000.0, 3000.0):
        pts, _ = bent_wall(nb=216, radius=33.9, length=1080.0, bend_radius=bend)
        # The parabola through an arc over +-252 A: relative error of order (252 / R)^2.
        kappa = four_point.central_curvature(along_z(pts), GEOM)
        assert kappa == pytest.approx(1.0 / bend, rel=3e-3)
    straight, _ = bent_wall(nb=216, radius=33.9, length=1080.0, bend_radius=1e12)
    assert abs(four_point.central_curvature(along_z(straight), GEOM)) < 1e-12


def test_a_ripple_beside_a_loading_roller_is_found_there_with_its_wavelength():
    # Centred 35 A outside the left loading roller (at 225 A), in its flank (12 to 60 A).
    amp, wavelength, at = 0.5, 16.0, 540.0 - 315.0 - 35.0

    def ripple(th, s):
        side = np.exp(-((np.angle(np.exp(1j * th))) / 0.5) ** 2)
        return (amp * side * np.exp(-(((s - at) / 12.0) ** 2))
                * np.cos(2 * np.pi * (s - at) / wavelength))

    pts, _ = bent_wall(na=48, nb=541, radius=33.9, length=1080.0, bend_radius=9000.0,
                       ripple=ripple)
    from cntqc_calib.wall_map import ripple_field

    grid = along_z(pts)
    s, theta, dev = ripple_field(grid)
    masks = four_point.region_masks(grid.mean(axis=1)[:, 2], GEOM, 0.8, 60.0)
    # The regions split the rows.
    assert sum(m.astype(int) for m in masks.values()).tolist() == [1] * 541
    got = {k: four_point.region_stats(s, theta, dev, m, 45.0) for k, m in masks.items()}
    # The expected field: the ripple less its ring mean and half its m = 1 part (the row
    # centre; test_wall_map), whose half peak-to-peak on the compressed side in the region
    # (about 0.65 of the peak here) the periodic amplitude must match.
    _, th0 = bent_wall(na=48, nb=541)
    want = ripple(th0[None, :], s[:, None])
    for basis, share in ((np.ones_like(th0), 1.0), (np.cos(th0), 0.5), (np.sin(th0), 0.5)):
        want = want - share * np.outer(want @ basis / (basis @ basis), basis)
    side = np.abs(np.angle(np.exp(1j * th0))) <= np.radians(45.0)
    region = want[masks["flanks"]][:, side]
    lo = got["flanks"]
    assert lo["periodic_a"] == pytest.approx(0.5 * np.ptp(region), rel=0.05)
    assert lo["wavelength_a"] == pytest.approx(wavelength, rel=0.05)
    assert lo["inward_a"] == pytest.approx(-region.min(), rel=0.05)
    assert lo["outward_a"] == pytest.approx(region.max(), rel=0.05)
    # Elsewhere at most the envelope's tail: exp(-(23/12)^2) = 2.5 % of it at the dent's
    # edge, 23 A from the ripple's centre; nothing at the supports and the central span.
    assert got["contact"]["periodic_a"] < 0.05 * amp
    for quiet in ("central", "support"):
        assert got[quiet]["periodic_a"] < 1e-3 * amp, quiet


def test_main_reads_snapshots_and_the_log_and_writes_tables_and_a_plot(tmp_path, capsys):
    run = tmp_path / "run.partial"
    (run / "morphology").mkdir(parents=True)
    for step, bend in ((1, 20000.0), (2, 10000.0)):
        pts, _ = bent_wall(na=24, nb=217, radius=33.9, length=1080.0, bend_radius=bend)
        inner, _ = bent_wall(na=16, nb=217, radius=30.5, length=1080.0, bend_radius=bend)
        write_vtu(run / "morphology" / f"step_{step:04}.vtu", [along_z(inner), along_z(pts)])
    scene = tmp_path / "fp.json"
    scene.write_text(json.dumps({"length_a": 1080.0, "loading": {
        "kind": "four_point_bending", "support_span_a": 980.0, "load_span_a": 630.0}}))
    log = tmp_path / "run.log"
    # The progress lines of `cntqc run` on a pipe.
    log.write_text(
        "mwcnt10_four_point: 10 walls, ...\n"
        "[###...] 1/10 load 1.00000e1 E 12.3456 eV F 1.2500e3 eV phase I ripple 0.010 A 58 it 200.0 s\n"
        "  ... 1200 energy-gradient evaluations, 300 s\n"
        "[######...] 2/10 load 2.00000e1 E 50.0000 eV F 2.5000e3 eV phase II ripple 0.120 A 77 it 400.0 s\n")
    assert four_point.main([str(run), "--scene", str(scene), "--log", str(log)]) == 0
    rows = (run / "four_point_steps.csv").read_text().splitlines()
    assert rows[0] == "step,deflection_a,curvature_per_nm,moment_nn_nm,energy_ev,phase"
    step2 = rows[2].split(",")
    assert float(step2[1]) == 20.0 and step2[5] == "II"
    assert float(step2[2]) == pytest.approx(10.0 / 10000.0, rel=3e-3)
    assert float(step2[3]) == pytest.approx(2500.0 * 0.1602176634, rel=1e-5)
    table = (run / "four_point.csv").read_text().splitlines()
    assert table[0] == "step,wall,region,inward_a,outward_a,periodic_a,wavelength_a"
    assert len(table) == 1 + 2 * 2 * 5
    assert (run / "four_point.png").stat().st_size > 0
    assert "step 2: kappa 0.00100" in capsys.readouterr().out


def test_without_a_log_the_moments_come_from_the_runs_steps_csv(tmp_path, capsys):
    run = tmp_path / "run.partial"
    (run / "morphology").mkdir(parents=True)
    pts, _ = bent_wall(na=24, nb=217, radius=33.9, length=1080.0, bend_radius=10000.0)
    write_vtu(run / "morphology" / "step_0003.vtu", [along_z(pts)])
    (run / "steps.csv").write_text(
        "step,target_step,load,energy_ev,reaction,moment_nn_nm,phase\n"
        "3,3,30.0,332.8,2123.1,340.16,I\n")
    scene = tmp_path / "fp.json"
    scene.write_text(json.dumps({"length_a": 1080.0, "loading": {
        "kind": "four_point_bending", "support_span_a": 980.0, "load_span_a": 630.0}}))
    assert four_point.main([str(run), "--scene", str(scene)]) == 0
    rows = (run / "four_point_steps.csv").read_text().splitlines()
    assert rows[1].split(",")[0:2] == ["3", "30"]
    assert rows[1].split(",")[3:] == ["340.16", "332.8", "I"]
    assert "M 340 nN nm" in capsys.readouterr().out


def test_a_scene_of_another_load_or_a_log_without_steps_is_refused(tmp_path, capsys):
    scene = tmp_path / "c.json"
    scene.write_text(json.dumps({"length_a": 60.0, "loading": {"kind": "compression"}}))
    with pytest.raises(WallMapError, match="four_point_bending"):
        four_point.Geometry.of_scene(scene)
    log = tmp_path / "quiet.log"
    log.write_text("wrote runs/x\n")
    with pytest.raises(WallMapError, match="not --quiet"):
        four_point.read_log(log)
    assert four_point.main([str(tmp_path), "--scene", str(scene)]) == 2
    assert "c.json" in capsys.readouterr().err
