"""The shell solver's inter-wall law and its LAMMPS pair table: formula, derivatives, the C2
taper, the table rows, and the exact pair sum the fixtures check the table against."""

from __future__ import annotations

import numpy as np
import pytest

from cntqc_calib.vdw_table import TaperedLJ, pair_energy, read_table, write_table

LAW = TaperedLJ()


def test_law_defaults_are_the_shell_solvers():
    p = LAW.params()
    assert p == {"c6_ev_a6": 15.2, "c12_ev_a12": 24.1e3, "r_on_a": 8.0, "r_cut_a": 10.0}
    r = np.array([3.0, 3.4, 5.0, 7.9])
    v, dv, d2v = LAW.eval(r)
    assert v == pytest.approx(24.1e3 / r**12 - 15.2 / r**6, rel=1e-14)
    assert dv == pytest.approx(-12 * 24.1e3 / r**13 + 6 * 15.2 / r**7, rel=1e-14)
    assert d2v == pytest.approx(156 * 24.1e3 / r**14 - 42 * 15.2 / r**8, rel=1e-14)


@pytest.mark.parametrize("bad, match", [
    ({"r_on_a": 10.0}, "r_on_a = 10.0 A must lie below the cutoff r_cut_a = 10.0"),
    ({"c6_ev_a6": -1.0}, "c6_ev_a6 = -1.0 must be positive"),
])
def test_law_rejects_bad_parameters(bad, match):
    with pytest.raises(ValueError, match=match):
        TaperedLJ(**bad)


def test_derivatives_match_finite_differences():
    h = 1e-5
    for r in (2.5, 3.4, 4.25, 8.0, 8.7, 9.5, 9.99):
        v, dv, d2v = (float(x) for x in LAW.eval(r))
        vp, dvp, _ = LAW.eval(r + h)
        vm, dvm, _ = LAW.eval(r - h)
        assert (vp - vm) / (2 * h) == pytest.approx(dv, rel=1e-7, abs=1e-12)
        assert (dvp - dvm) / (2 * h) == pytest.approx(d2v, rel=1e-6, abs=1e-8)


def test_taper_is_c2_at_both_ends():
    w = LAW.r_cut_a - LAW.r_on_a
    s, ds, d2s = LAW.switch(np.array([LAW.r_on_a, LAW.r_cut_a]))
    assert s.tolist() == [1.0, 0.0] and ds.tolist() == [0.0, 0.0]
    assert np.abs(d2s).max() == 0.0
    # one-sided: the switched law and its first two derivatives are continuous
    eps = 1e-7
    for r0 in (LAW.r_on_a, LAW.r_cut_a):
        lo, hi = LAW.eval(r0 - eps), LAW.eval(r0 + eps)
        for a, b in zip(lo, hi):
            assert abs(float(a) - float(b)) < 1e-9
    # the switch itself has zero slope and curvature at t = 0 and 1 (finite differences)
    t = np.array([1e-4, 1 - 1e-4])
    s, ds, _ = LAW.switch(LAW.r_on_a + t * w)
    assert abs(ds[0]) < 1e-6 and abs(ds[1]) < 1e-6
    assert LAW.eval(LAW.r_cut_a)[0] == 0.0 and LAW.eval(12.0)[1] == 0.0


def test_table_agrees_with_the_formula(tmp_path):
    table = write_table(tmp_path / "lj.table", LAW, points=5000, r_min_a=2.0)
    head, rows = read_table(table.path)
    assert head["keyword"] == table.keyword and head["N"] == 5000 == len(rows)
    assert head["spacing"] == "RSQ" and (head["r_lo"], head["r_hi"]) == (2.0, 10.0)
    r, v, f = rows[:, 1], rows[:, 2], rows[:, 3]
    assert rows[:, 0].tolist() == list(range(1, 5001))
    assert np.allclose(np.diff(r**2), (100.0 - 4.0) / 4999, rtol=1e-9)
    want_v, want_dv, want_d2v = LAW.eval(r)
    assert np.allclose(v, want_v, rtol=1e-15, atol=0) and np.allclose(f, -want_dv, rtol=1e-15, atol=0)
    assert v[-1] == 0.0 and f[-1] == 0.0
    assert head["fprime"] == pytest.approx((-want_d2v[0], -want_d2v[-1]), rel=1e-15)
    # F = -dV/dr of the tabulated energies themselves (central differences between rows,
    # 0.005 A apart at r = 2 A: the O(h^2) error is 2e-4 of F there)
    fd = -(v[2:] - v[:-2]) / (r[2:] - r[:-2])
    assert np.all(np.abs(fd - f[1:-1]) <= 5e-4 * np.abs(f[1:-1]) + 1e-6)


def test_table_writer_refuses_bad_ranges(tmp_path):
    with pytest.raises(ValueError, match="r_min_a"):
        write_table(tmp_path / "t", LAW, points=100, r_min_a=11.0)
    with pytest.raises(ValueError, match="points >= 2"):
        write_table(tmp_path / "t", LAW, points=1)


def test_pair_energy_counts_every_periodic_image():
    a = np.array([[0.0, 0.0, 0.0]])
    b = np.array([[3.5, 0.0, 0.0]])
    assert pair_energy(a, b, LAW, None) == pytest.approx(float(LAW.eval(3.5)[0]))
    # a period of 4 A: images at dz = +-4, +-8 (within 10 A)
    want = sum(float(LAW.eval(np.hypot(3.5, 4.0 * k))[0]) for k in range(-2, 3))
    assert pair_energy(a, b, LAW, 4.0) == pytest.approx(want, rel=1e-14)
