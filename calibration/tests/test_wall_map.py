"""The unrolled ripple map: the field of a known surface, global bending removed, and clear
errors on bad snapshots."""

import numpy as np
import pytest

from cntqc_calib import wall_map


def bent_wall(na=48, nb=80, radius=30.0, length=400.0, bend_radius=900.0, ripple=None):
    """Rows of a tube of `radius` whose axis is an arc of `bend_radius` in the x-z plane,
    curving towards +x (so +x is the compressed, inner side, as in cntqc's bending scenes),
    with an optional radial ripple(theta, s) added (theta from +x, s the arc length)."""
    s = np.linspace(0.0, length, nb)
    phi = (s - length / 2) / bend_radius
    centre = np.stack([bend_radius * (1.0 - np.cos(phi)), np.zeros(nb),
                       bend_radius * np.sin(phi)], axis=1)
    tangent = np.stack([np.sin(phi), np.zeros(nb), np.cos(phi)], axis=1)
    e1 = np.stack([np.cos(phi), np.zeros(nb), -np.sin(phi)], axis=1)  # normal to t, "+x"
    e2 = np.cross(tangent, e1)
    theta = 2 * np.pi * np.arange(na) / na
    r = radius + (ripple(theta[None, :], s[:, None]) if ripple else 0.0 * theta[None, :])
    pts = (centre[:, None, :] + r[..., None] * (np.cos(theta)[None, :, None] * e1[:, None, :]
           + np.sin(theta)[None, :, None] * e2[:, None, :]))
    return pts, theta


def test_a_bent_tube_without_ripple_maps_to_zero():
    pts, _ = bent_wall()
    z, theta, dev = wall_map.ripple_field(pts)
    # The straight-axis radius of the snapshot would deviate by about R^2/(2 R_b) ~ tens of
    # A here; about the local axis the ripple is zero up to the central-difference tangent.
    assert np.abs(dev).max() < 1e-3
    # The arc length of the centre line (summed chords), not the z of the chord.
    assert np.allclose(z, np.linspace(0.0, 400.0, 80), rtol=0, atol=1e-3)


def test_a_ripple_on_the_compressed_side_is_recovered_with_its_angle():
    amp, wavelength = 0.7, 40.0

    def ripple(th, s):
        # Dimples along the axis, confined to +-35 degrees about +x.
        return amp * np.exp(-((np.angle(np.exp(1j * th))) / 0.6) ** 2) * np.cos(
            2 * np.pi * s / wavelength)

    def angle_error(theta, th0):
        expect_deg = (np.degrees(th0) + 180.0) % 360.0 - 180.0
        return np.abs(np.angle(np.exp(1j * np.radians(theta - expect_deg[None, :])))).max()

    # Angles: column i is at th0[i] from +x, wrapped to (-180, 180]; without the ripple up to
    # the central-difference tangent, within 0.5 degree with it (it moves the row centre).
    _, theta, _ = wall_map.ripple_field(bent_wall()[0])
    assert angle_error(theta, bent_wall()[1]) < 1e-5
    pts, th0 = bent_wall(ripple=ripple)
    z, theta, dev = wall_map.ripple_field(pts)
    assert angle_error(theta, th0) < np.radians(0.5)
    # The field: the ripple without its row mean and half its m = 1 Fourier part (the row
    # centre, the mean of the points, moves by half the m = 1 amplitude), up to terms of
    # second order in amp / R.
    s = np.linspace(0.0, 400.0, 80)
    want = ripple(th0[None, :], s[:, None])
    for basis, share in ((np.ones_like(th0), 1.0), (np.cos(th0), 0.5), (np.sin(th0), 0.5)):
        want = want - share * np.outer(want @ basis / (basis @ basis), basis)
    assert np.abs(dev - want).max() < 0.02 * amp
    j, i = np.unravel_index(np.argmax(np.abs(dev)), dev.shape)
    assert abs(theta[j, i]) < 20.0
    # Regular angle grid: the field at the grid's angles (linear interpolation between the
    # columns, each 7.5 degrees apart).
    grid, reg = wall_map.regular_theta(theta, dev)
    assert np.all(np.diff(grid) > 0) and grid[0] > -180 and grid[-1] < 180
    at_grid = ripple(np.radians(grid)[None, :], s[:, None])
    at_grid = at_grid - at_grid.mean(axis=1, keepdims=True)
    cos, sin = np.cos(np.radians(grid)), np.sin(np.radians(grid))
    for basis in (cos, sin):
        at_grid -= 0.5 * np.outer(at_grid @ basis / (basis @ basis), basis)
    assert np.abs(reg - at_grid).max() < 0.05 * amp


def write_vtu(path, grids):
    pts = np.concatenate([g.reshape(-1, 3) for g in grids])
    wall = np.concatenate([np.full(g.shape[0] * g.shape[1], w) for w, g in enumerate(grids)])
    quads, base = [], 0
    for g in grids:
        nb, na = g.shape[:2]
        for j in range(nb - 1):
            for i in range(na):
                i1 = (i + 1) % na
                quads.append([base + j * na + i, base + j * na + i1,
                              base + (j + 1) * na + i1, base + (j + 1) * na + i])
        base += nb * na
    lines = ['<?xml version="1.0"?>', '<VTKFile type="UnstructuredGrid">', "<UnstructuredGrid>",
             f'<Piece NumberOfPoints="{len(pts)}" NumberOfCells="{len(quads)}">',
             '<PointData Scalars="radial_deviation_a">',
             '<DataArray type="Int32" Name="wall" format="ascii">',
             " ".join(map(str, wall)), "</DataArray>", "</PointData>",
             '<Points>\n<DataArray type="Float64" NumberOfComponents="3" format="ascii">']
    lines += [f"{p[0]:.9e} {p[1]:.9e} {p[2]:.9e}" for p in pts]
    lines += ["</DataArray>\n</Points>",
              '<Cells>\n<DataArray type="Int64" Name="connectivity" format="ascii">']
    lines += [" ".join(map(str, q)) for q in quads]
    lines += ["</DataArray>", "</Cells>", "</Piece>", "</UnstructuredGrid>", "</VTKFile>"]
    path.write_text("\n".join(lines))


def test_reads_the_grid_of_each_wall_from_a_snapshot_and_plots(tmp_path):
    inner, _ = bent_wall(na=24, nb=10, radius=10.0)
    outer, _ = bent_wall(na=40, nb=10, radius=13.4)
    run = tmp_path / "run"
    (run / "morphology").mkdir(parents=True)
    write_vtu(run / "morphology" / "step_0000.vtu", [inner, outer])
    write_vtu(run / "morphology" / "step_0005.vtu", [inner, outer])
    snap = wall_map.read_vtu(run / "morphology" / "step_0005.vtu")
    assert np.allclose(wall_map.wall_grid(snap, -1), outer)
    assert np.allclose(wall_map.wall_grid(snap, 0), inner)
    with pytest.raises(wall_map.WallMapError, match="no wall 2"):
        wall_map.wall_grid(snap, 2)
    assert wall_map.main([str(run), "--csv", str(tmp_path / "f.csv")]) == 0
    assert (run / "wall_map.png").stat().st_size > 0
    rows = (tmp_path / "f.csv").read_text().splitlines()
    assert rows[0] == "step,s_a,theta_deg,deviation_a"
    assert len(rows) == 1 + 2 * 10 * 40
    assert wall_map.main([str(run), "--steps", "3"]) == 2


def test_a_truncated_snapshot_or_an_empty_run_is_named(tmp_path, capsys):
    g, _ = bent_wall(na=24, nb=6, radius=10.0)
    run = tmp_path / "run"
    (run / "morphology").mkdir(parents=True)
    path = run / "morphology" / "step_0000.vtu"
    write_vtu(path, [g])
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    assert wall_map.main([str(run)]) == 2
    err = capsys.readouterr().err
    assert "step_0000.vtu" in err and "truncated" in err
    assert not (run / "wall_map.png").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(wall_map.WallMapError, match="vtu_every"):
        wall_map.snapshots(empty)
