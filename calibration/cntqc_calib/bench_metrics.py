"""What `make bench` (bench/run_bench.py) computes from the load curves: pure numpy/scipy, no
runs. A curve is a list of points (strain, energy_ev, force_ev_per_a, converged), from the QC
`steps.csv` (load, energy_ev, reaction) or the LAMMPS `curve.csv` (strain, energy_ev,
force_ev_per_a). Only converged points enter any metric.

Definitions (bench/README.md repeats them):

- `buckling_strain`: k0 = least-squares slope dF/dstrain (with intercept) over the converged
  points with strain <= 1 %; the first increment between consecutive converged points whose
  slope (F_i - F_{i-1}) / (s_i - s_{i-1}) is below 50 % of k0 (a force drop included) marks
  buckling, and the buckling strain is s_{i-1}, the last point on the pre-buckling branch
  (None: no such increment within the curve).
- `err_pre_rel` of a curve against a reference: over the curve's converged points with
  0 < strain <= the reference's buckling strain (the whole common range if the reference does
  not buckle), RMS of (E - E_ref(strain)) / max |E_ref| over those points; E_ref is the
  reference interpolated in strain (monotone cubic, PCHIP, through its converged points; exact
  where the strains coincide; PCHIP acts on sign(E) sqrt|E|, exact for E ~ strain^2).
- post-buckling: the energy at the last common strain (the largest strain that every compared
  run reached converged), per seed; mean, min, max and population std over seeds.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Initial stiffness window and the stiffness-loss ratio of the buckling detector.
K0_MAX_STRAIN = 0.01
STIFFNESS_RATIO = 0.5
#: Strains closer than this are the same load.
STRAIN_TOL = 1e-9


def converged_unique(strain: np.ndarray, keep_mask: np.ndarray,
                     tol: float = STRAIN_TOL) -> np.ndarray:
    """Indices of the points where `keep_mask` holds, sorted by strain, a strain met twice (to
    `tol`) reduced to its last point (a halved step's repeat of a target)."""
    idx = np.flatnonzero(keep_mask)
    idx = idx[np.argsort(strain[idx], kind="stable")]
    keep: list[int] = []
    for i in idx:
        if keep and abs(strain[i] - strain[keep[-1]]) < tol:
            keep[-1] = i
        else:
            keep.append(i)
    return np.array(keep, dtype=int)


def savefig_atomic(fig, path: Path) -> None:
    """Save a matplotlib figure beside `path` and rename it into place (no half-written PNG)."""
    tmp = Path(path).with_name(f".{Path(path).name}.tmp-{os.getpid()}.png")
    fig.savefig(tmp)
    os.replace(tmp, path)


@dataclass(frozen=True)
class Curve:
    strain: np.ndarray
    energy_ev: np.ndarray
    force_ev_per_a: np.ndarray
    converged: np.ndarray  # bool

    @staticmethod
    def of(strain, energy, force, converged=None) -> "Curve":
        s = np.asarray(strain, dtype=float)
        c = np.ones(len(s), bool) if converged is None else np.asarray(converged, dtype=bool)
        return Curve(s, np.asarray(energy, dtype=float), np.asarray(force, dtype=float), c)

    def good(self) -> "Curve":
        """Converged points, sorted by strain, duplicates (same strain) reduced to the last."""
        k = converged_unique(self.strain, self.converged)
        return Curve(self.strain[k], self.energy_ev[k], self.force_ev_per_a[k],
                     np.ones(len(k), bool))

    @property
    def max_strain(self) -> float:
        g = self.good()
        return float(g.strain.max()) if len(g.strain) else 0.0


def _bool(text: str) -> bool:
    t = text.strip().lower()
    if t in ("true", "1"):
        return True
    if t in ("false", "0"):
        return False
    raise ValueError(f"not a boolean: {text!r}")


def read_csv_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def qc_curve(rows: list[dict]) -> Curve:
    """A cntqc `steps.csv` (load, energy_ev, reaction, converged)."""
    return Curve.of([float(r["load"]) for r in rows], [float(r["energy_ev"]) for r in rows],
                    [float(r["reaction"]) for r in rows], [_bool(r["converged"]) for r in rows])


def lammps_curve(rows: list[dict]) -> Curve:
    """A bench_lammps `curve.csv` (strain, energy_ev, force_ev_per_a, converged)."""
    return Curve.of([float(r["strain"]) for r in rows], [float(r["energy_ev"]) for r in rows],
                    [float(r["force_ev_per_a"]) for r in rows],
                    [_bool(r["converged"]) for r in rows])


def interpolate(curve: Curve, strains) -> np.ndarray:
    """The converged energy of `curve` at `strains` (PCHIP in strain of sign(E) sqrt|E|; exact
    at its own points and for E proportional to strain^2); NaN outside its converged range."""
    from scipy.interpolate import PchipInterpolator

    g = curve.good()
    x = np.asarray(strains, dtype=float)
    out = np.full(x.shape, np.nan)
    if len(g.strain) == 0:
        return out
    inside = (x >= g.strain[0] - STRAIN_TOL) & (x <= g.strain[-1] + STRAIN_TOL)
    if len(g.strain) == 1:
        out[inside] = g.energy_ev[0]
        return out
    # PCHIP of u = sign(E) sqrt|E|, which is linear in strain on a linear-elastic branch
    # (E = k s^2 / 2): interpolation is then exact there, also next to the zero at s = 0
    u = np.sign(g.energy_ev) * np.sqrt(np.abs(g.energy_ev))
    f = PchipInterpolator(g.strain, u, extrapolate=True)
    v = f(np.clip(x[inside], g.strain[0], g.strain[-1]))
    out[inside] = v * np.abs(v)
    # exact values where the strains coincide
    for k, xi in enumerate(x.flat):
        j = np.searchsorted(g.strain, xi)
        for jj in (j - 1, j):
            if 0 <= jj < len(g.strain) and abs(g.strain[jj] - xi) < STRAIN_TOL:
                out.flat[k] = g.energy_ev[jj]
    return out


def initial_stiffness(curve: Curve, max_strain: float = K0_MAX_STRAIN) -> float | None:
    g = curve.good()
    sel = (g.strain >= -STRAIN_TOL) & (g.strain <= max_strain + STRAIN_TOL)
    if sel.sum() >= 2:
        return float(np.polyfit(g.strain[sel], g.force_ev_per_a[sel], 1)[0])
    if len(g.strain) >= 2:
        return float((g.force_ev_per_a[1] - g.force_ev_per_a[0]) / (g.strain[1] - g.strain[0]))
    return None


def buckling(curve: Curve, ratio: float = STIFFNESS_RATIO,
             k0_max_strain: float = K0_MAX_STRAIN) -> dict | None:
    """The first stiffness loss (module docstring); None if the curve has none."""
    g = curve.good()
    k0 = initial_stiffness(curve, k0_max_strain)
    if k0 is None or k0 <= 0:
        return None
    for i in range(1, len(g.strain)):
        k = (g.force_ev_per_a[i] - g.force_ev_per_a[i - 1]) / (g.strain[i] - g.strain[i - 1])
        if k < ratio * k0:
            return {"strain": float(g.strain[i - 1]), "strain_after": float(g.strain[i]),
                    "stiffness_ev_per_a": float(k), "initial_stiffness_ev_per_a": k0,
                    "kind": "drop" if g.force_ev_per_a[i] < g.force_ev_per_a[i - 1]
                    else "softening"}
    return None


def buckling_strain(curve: Curve) -> float | None:
    b = buckling(curve)
    return None if b is None else b["strain"]


def err_pre_rel(curve: Curve, ref: Curve, ref_buckling_strain: float | None = None,
                *, use_ref_buckling: bool = True) -> dict:
    """RMS relative pre-buckling energy error of `curve` against `ref` (module docstring).
    `ref_buckling_strain` defaults to the reference's own (`buckling_strain(ref)`); pass a
    number to use another window end. Returns {"err", "points", "window_end", "scale_ev"};
    err is None when no point lies in the window."""
    if use_ref_buckling and ref_buckling_strain is None:
        ref_buckling_strain = buckling_strain(ref)
    g = curve.good()
    end = ref.max_strain if ref_buckling_strain is None else min(ref_buckling_strain,
                                                                  ref.max_strain)
    sel = (g.strain > STRAIN_TOL) & (g.strain <= end + STRAIN_TOL)
    if not sel.any():
        return {"err": None, "points": 0, "window_end": end, "scale_ev": None,
                "max_pointwise": None}
    e_ref = interpolate(ref, g.strain[sel])
    scale = float(np.max(np.abs(e_ref)))
    if not np.isfinite(scale) or scale == 0:
        return {"err": None, "points": int(sel.sum()), "window_end": end, "scale_ev": scale,
                "max_pointwise": None}
    rel = (g.energy_ev[sel] - e_ref) / scale
    # pointwise: |E - E_ref| / |E_ref| at every point of the window (the strictest reading of
    # "within 1 % at every step")
    pointwise = np.abs(g.energy_ev[sel] - e_ref) / np.abs(e_ref)
    return {"err": float(np.sqrt(np.mean(rel * rel))), "points": int(sel.sum()),
            "window_end": float(end), "scale_ev": scale,
            "max_pointwise": float(np.max(pointwise))}


def last_common_strain(curves: list[Curve]) -> float | None:
    """The largest strain every curve reached converged (the smallest of their last strains)."""
    ends = [c.max_strain for c in curves]
    return min(ends) if ends else None


def spread(values) -> dict:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if len(v) == 0:
        return {"mean": None, "min": None, "max": None, "std": None, "n": 0}
    return {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()),
            "std": float(v.std()), "n": int(len(v))}


def energy_at(curve: Curve, strain: float) -> float | None:
    e = float(interpolate(curve, [strain])[0])
    return None if math.isnan(e) else e


# ---- scenes and caching


def deep_merge(base, override):
    """`override` merged onto `base` (neither changed): dicts merge key by key, recursively;
    anything else (lists, numbers, null) replaces the base value."""
    if isinstance(base, dict) and isinstance(override, dict):
        out = {k: v for k, v in base.items()}
        for k, v in override.items():
            out[k] = deep_merge(base[k], v) if k in base else _copy(v)
        return out
    return _copy(override)


def _copy(v):
    return json.loads(json.dumps(v))


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def qc_cache_key(scene: dict, binary_sha256: str, threads: int) -> str:
    """What decides a QC run: the scene (canonical JSON), the cntqc binary, the thread count."""
    return hashlib.sha256(canonical_json({"scene": scene, "binary_sha256": binary_sha256,
                                          "threads": int(threads)}).encode()).hexdigest()


def choose_fastest(rows: list[dict], max_err: float) -> dict | None:
    """The row with the smallest `wall_s` among those with err_pre_rel <= max_err (rows with
    err None or not `eligible` are skipped)."""
    ok = [r for r in rows if r.get("eligible", True) and r.get("err_pre_rel") is not None
          and r["err_pre_rel"] <= max_err and r.get("wall_s") is not None]
    return min(ok, key=lambda r: r["wall_s"]) if ok else None
