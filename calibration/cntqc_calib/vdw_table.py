"""The inter-wall van der Waals law of the Rust shell solver (`src/shell/vdw.rs`), tabulated for
LAMMPS `pair_style table`, and its exact pair sum for checking the tabulation.

Law (PHYSICS.md section 2; Girifalco et al. 2000): V(r) = S(t) (C12 / r^12 - C6 / r^6) with
C6 = 15.2 eV A^6 and C12 = 24.1e3 eV A^12, switched off by the quintic
S(t) = 1 - 10 t^3 + 15 t^4 - 6 t^5, t = (r - r_on) / (r_cut - r_on), on [r_on, r_cut]; S = 1
below r_on and V = 0 above r_cut. S' and S'' vanish at both ends, so V is C2 everywhere and
the table needs no energy shift at the cutoff.

The table is written in `RSQ` spacing: `pair_style table spline N` with the same N then uses
the file's points as its own spline knots (no second interpolation), and the file carries
the analytic force F = -dV/dr and, after `FPRIME`, dF/dr at both ends for the force spline.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

GIRIFALCO_C6 = 15.2  # eV A^6
GIRIFALCO_C12 = 24.1e3  # eV A^12
DEFAULT_R_ON = 8.0  # A
DEFAULT_R_CUT = 10.0  # A
TABLE_KEYWORD = "CNTQC_TAPERED_LJ"


@dataclass(frozen=True)
class TaperedLJ:
    """Lennard-Jones with a C2 quintic taper. Units: eV, A."""

    c6_ev_a6: float = GIRIFALCO_C6
    c12_ev_a12: float = GIRIFALCO_C12
    r_on_a: float = DEFAULT_R_ON
    r_cut_a: float = DEFAULT_R_CUT

    def __post_init__(self):
        for name in ("c6_ev_a6", "c12_ev_a12", "r_on_a", "r_cut_a"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v} must be positive and finite")
        if self.r_on_a >= self.r_cut_a:
            raise ValueError(f"taper start r_on_a = {self.r_on_a} A must lie below the cutoff "
                             f"r_cut_a = {self.r_cut_a} A")

    def params(self) -> dict:
        return asdict(self)

    def bare(self, r):
        """Untapered (V, dV/dr, d2V/dr2)."""
        r = np.asarray(r, dtype=float)
        a = self.c12_ev_a12 / r**12
        b = self.c6_ev_a6 / r**6
        return a - b, (6.0 * b - 12.0 * a) / r, (156.0 * a - 42.0 * b) / r**2

    def switch(self, r):
        """(S, dS/dr, d2S/dr2); S = 1 below r_on, 0 above r_cut."""
        r = np.asarray(r, dtype=float)
        w = self.r_cut_a - self.r_on_a
        t = np.clip((r - self.r_on_a) / w, 0.0, 1.0)
        s = 1.0 - t**3 * (10.0 - 15.0 * t + 6.0 * t * t)
        ds = -30.0 * t * t * (1.0 - t) ** 2 / w
        d2s = -60.0 * t * (1.0 - t) * (1.0 - 2.0 * t) / (w * w)
        return s, ds, d2s

    def eval(self, r):
        """Tapered (V, dV/dr, d2V/dr2); exactly zero at and beyond r_cut."""
        v, dv, d2v = self.bare(r)
        s, ds, d2s = self.switch(r)
        out = (s * v, s * dv + ds * v, s * d2v + 2.0 * ds * dv + d2s * v)
        beyond = np.asarray(r) >= self.r_cut_a
        return tuple(np.where(beyond, 0.0, x) for x in out)


@dataclass(frozen=True)
class Table:
    path: Path
    keyword: str
    points: int
    r_min_a: float
    r_max_a: float


def write_table(path: Path, law: TaperedLJ, points: int = 20000, r_min_a: float = 2.0,
                keyword: str = TABLE_KEYWORD) -> Table:
    """Write a LAMMPS pair table of `law` from r_min_a to r_cut, `points` points evenly spaced
    in r^2 (`RSQ`), energy V and force F = -dV/dr analytic; written through a rename."""
    if points < 2 or not 0 < r_min_a < law.r_cut_a:
        raise ValueError(f"table needs points >= 2 (got {points}) and 0 < r_min_a < r_cut "
                         f"(got r_min_a = {r_min_a}, r_cut = {law.r_cut_a})")
    r_max = law.r_cut_a
    r = np.sqrt(np.linspace(r_min_a**2, r_max**2, points))
    r[0], r[-1] = r_min_a, r_max  # exact ends (the cutoff row is V = F = 0)
    v, dv, d2v = law.eval(r)
    p = law.params()
    head = [
        f"# cntqc tapered Lennard-Jones (calibration/cntqc_calib/vdw_table.py): V = S(t) "
        f"(C12/r^12 - C6/r^6), C6 = {p['c6_ev_a6']!r} eV A^6, C12 = {p['c12_ev_a12']!r} eV A^12,",
        f"# S = 1 - 10 t^3 + 15 t^4 - 6 t^5, t = (r - {p['r_on_a']!r}) / ({p['r_cut_a']!r} - "
        f"{p['r_on_a']!r}); units metal (eV, A); F = -dV/dr analytic",
        "",
        keyword,
        f"N {points} RSQ {r_min_a!r} {r_max!r} FPRIME {-d2v[0]:.17g} {-d2v[-1]:.17g}",
        "",
    ]
    rows = "".join(f"{i + 1} {r[i]:.17g} {v[i]:.17g} {-dv[i]:.17g}\n" for i in range(points))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write("\n".join(head) + "\n" + rows)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Table(path, keyword, points, r_min_a, r_max)


def read_table(path: Path) -> tuple[dict, np.ndarray]:
    """(header fields, rows (index, r, V, F)) of a table written by `write_table`."""
    lines = [l for l in Path(path).read_text().splitlines() if l.strip() and not l.startswith("#")]
    keyword, params = lines[0].strip(), lines[1].split()
    head = {"keyword": keyword, "N": int(params[1]), "spacing": params[2],
            "r_lo": float(params[3]), "r_hi": float(params[4])}
    if "FPRIME" in params:
        k = params.index("FPRIME")
        head["fprime"] = (float(params[k + 1]), float(params[k + 2]))
    return head, np.array([[float(x) for x in l.split()] for l in lines[2:]])


def pair_energy(a: np.ndarray, b: np.ndarray, law: TaperedLJ, period_z: float | None) -> float:
    """Exact sum of V over all pairs (one atom in `a`, one in `b`), with every periodic image
    along z when `period_z` is given (as LAMMPS counts them, also for periods below 2 r_cut)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if period_z is None:
        shifts = [0.0]
    else:
        k = int(np.ceil(law.r_cut_a / period_z)) + 1
        shifts = [j * period_z for j in range(-k, k + 1)]
    total = 0.0
    for chunk in np.array_split(a, max(1, len(a) // 256)):
        d = chunk[:, None, :] - b[None, :, :]
        for shift in shifts:
            e = d.copy()
            e[..., 2] += shift
            r = np.sqrt((e * e).sum(-1))
            r = r[r < law.r_cut_a]
            total += float(law.eval(r)[0].sum())
    return total
