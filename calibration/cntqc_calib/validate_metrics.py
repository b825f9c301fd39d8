"""What `make validate` (validation/run_validate.py) computes from the Fig. 4 load curves: pure
numpy, no runs. A run is a curve of (strain, energy_ev, converged) points; only converged points
enter any metric, and energies are relative to the relaxed clamped state (strain 0).

Definitions (README "Validation" repeats them):

- **buckling detector** (`buckling`), one rule for LAMMPS and QC, on the energy only (both
  models define it the same way; their reaction forces are measured differently): over the
  converged points s_0 < s_1 < ... (energies E_m), the secant force of each increment
  g_m = (E_{m+1} - E_m) / (s_{m+1} - s_m) and the incremental stiffness at each inner point
  k_m = (g_m - g_{m-1}) / ((s_{m+1} - s_{m-1}) / 2) (d^2E/ds^2). Buckling is at the first point
  m with k_{m-1} > 0 (above round-off) and k_m < (1 - DROP_FRACTION) k_{m-1} (DROP_FRACTION = 0.2): the stiffness
  falls by more than 20 % from one step to the next, a snap (force drop) or the onset of a
  force plateau alike. The buckling strain is s_m, the last point before the increment that
  left the pre-buckling branch. None: no such point (also for a curve without stiffness,
  e.g. an energy linear in strain). Pre-buckling both models' k_m grow smoothly (REBO-II
  stiffens in compression: 71 -> 134 eV per unit strain^2 from 0.5 to 5.5 %, steps of a few %).
- an ensemble's buckling strain is the median over its seeds of the per-seed buckling strains,
  a seed that never buckles counting as +inf (None if more than half never buckle; with an
  even count the lower middle value).
- ensemble curves: at every strain (to STRAIN_TOL) the mean, min, max and population std of
  the energies of the seeds converged there (`ensemble`).
- `rms_rel_error_prebuckling`: over the strains with 0 < s <= min(buckling_strain_lammps,
  buckling_strain_qc) (the one that exists; the whole common range if neither buckles) where
  both ensemble means exist: RMS of (E_qc - E_lammps) / E_lammps.
- `max_rel_error_post`: over the common strains s > max(buckling_strain_lammps,
  buckling_strain_qc) (both buckled): max |E_qc - E_lammps| / |E_lammps| of the ensemble means,
  with the strain where it occurs and both relative spreads there, (max - min) / |mean|.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bench_metrics import converged_unique

DROP_FRACTION = 0.2
#: k_{m-1} must exceed this times max|E| / max(s)^2 to count as a stiffness (round-off guard).
STIFFNESS_FLOOR_REL = 1e-6
STRAIN_TOL = 1e-7
#: Acceptance limits of `make validate` (exit status 1 when exceeded).
MAX_RMS_REL_PRE = 0.05
MAX_BUCKLING_STRAIN_DIFF = 0.005


@dataclass(frozen=True)
class Run:
    strain: np.ndarray
    energy_ev: np.ndarray
    converged: np.ndarray

    @staticmethod
    def of(strain, energy, converged=None) -> "Run":
        s = np.asarray(strain, dtype=float)
        c = np.ones(len(s), bool) if converged is None else np.asarray(converged, dtype=bool)
        return Run(s, np.asarray(energy, dtype=float), c)

    def good(self) -> tuple[np.ndarray, np.ndarray]:
        """Converged points sorted by strain; a strain met twice keeps its last point."""
        k = converged_unique(self.strain, self.converged & np.isfinite(self.energy_ev), STRAIN_TOL)
        return self.strain[k], self.energy_ev[k]


def buckling(run: Run, drop_fraction: float = DROP_FRACTION) -> dict | None:
    """The first incremental-stiffness drop (module docstring), or None."""
    s, e = run.good()
    if len(s) < 4:
        return None
    g = np.diff(e) / np.diff(s)
    k = np.full(len(s), np.nan)
    k[1:-1] = (g[1:] - g[:-1]) / (0.5 * (s[2:] - s[:-2]))
    # round-off of a stiffness-free (linear) stretch is no stiffness to lose
    floor = STIFFNESS_FLOOR_REL * np.max(np.abs(e)) / max(np.max(np.abs(s)), STRAIN_TOL) ** 2
    for m in range(2, len(s) - 1):
        if k[m - 1] > floor and k[m] < (1.0 - drop_fraction) * k[m - 1]:
            return {"strain": float(s[m]), "strain_after": float(s[m + 1]),
                    "stiffness_before": float(k[m - 1]), "stiffness_after": float(k[m]),
                    "drop": float(1.0 - k[m] / k[m - 1]),
                    "kind": "drop" if g[m] < g[m - 1] else "softening"}
    return None


def buckling_strain(run: Run, drop_fraction: float = DROP_FRACTION) -> float | None:
    b = buckling(run, drop_fraction)
    return None if b is None else b["strain"]


def ensemble_buckling_strain(values: list[float | None]) -> float | None:
    """Median of per-seed buckling strains, None counting as +inf (module docstring)."""
    if not values:
        return None
    v = sorted(math.inf if x is None else float(x) for x in values)
    m = v[(len(v) - 1) // 2]
    return None if math.isinf(m) else m


def ensemble(runs: list[Run]) -> dict[str, np.ndarray]:
    """Per strain: mean, min, max, std over the seeds converged there, and their count."""
    pts: dict[float, list[float]] = {}
    keys: list[float] = []
    for r in runs:
        for s, e in zip(*r.good()):
            k = next((x for x in keys if abs(x - s) < STRAIN_TOL), None)
            if k is None:
                keys.append(float(s))
                k = float(s)
            pts.setdefault(k, []).append(float(e))
    ss = np.array(sorted(pts))
    vals = [np.array(pts[k]) for k in ss]
    return {"strain": ss, "mean": np.array([v.mean() for v in vals]),
            "min": np.array([v.min() for v in vals]), "max": np.array([v.max() for v in vals]),
            "std": np.array([v.std() for v in vals]), "n": np.array([len(v) for v in vals])}


def _common(a: dict, b: dict) -> list[tuple[int, int]]:
    out = []
    for i, s in enumerate(a["strain"]):
        j = np.flatnonzero(np.abs(b["strain"] - s) < STRAIN_TOL)
        if len(j):
            out.append((i, int(j[0])))
    return out


def rms_rel_error_prebuckling(qc: dict, lmp: dict, b_lammps: float | None,
                              b_qc: float | None) -> dict:
    ends = [x for x in (b_lammps, b_qc) if x is not None]
    end = min(ends) if ends else math.inf
    rel = [(qc["mean"][i] - lmp["mean"][j]) / lmp["mean"][j] for i, j in _common(qc, lmp)
           if STRAIN_TOL < qc["strain"][i] <= end + STRAIN_TOL and lmp["mean"][j] != 0]
    return {"value": float(np.sqrt(np.mean(np.square(rel)))) if rel else None,
            "points": len(rel), "window_end_strain": None if math.isinf(end) else end}


def max_rel_error_post(qc: dict, lmp: dict, b_lammps: float | None,
                       b_qc: float | None) -> dict:
    none = {"value": None, "points": 0, "strain": None, "spread_rel_lammps": None,
            "spread_rel_qc": None, "max_spread_rel_lammps": None, "max_spread_rel_qc": None}
    if b_lammps is None or b_qc is None:
        return none
    start = max(b_lammps, b_qc)
    pairs = [(i, j) for i, j in _common(qc, lmp) if qc["strain"][i] > start + STRAIN_TOL
             and lmp["mean"][j] != 0]
    if not pairs:
        return none
    spread = lambda d, k: float((d["max"][k] - d["min"][k]) / abs(d["mean"][k]))  # noqa: E731
    errs = [abs(qc["mean"][i] - lmp["mean"][j]) / abs(lmp["mean"][j]) for i, j in pairs]
    k = int(np.argmax(errs))
    i, j = pairs[k]
    return {"value": float(errs[k]), "points": len(pairs), "strain": float(qc["strain"][i]),
            "spread_rel_lammps": spread(lmp, j), "spread_rel_qc": spread(qc, i),
            "max_spread_rel_lammps": max(spread(lmp, j) for _, j in pairs),
            "max_spread_rel_qc": max(spread(qc, i) for i, _ in pairs)}


def case_metrics(lammps_runs: dict[int, Run], qc_runs: dict[int, Run]) -> dict:
    """Every metric of one LAMMPS case against one QC case (module docstring)."""
    bl = {k: buckling_strain(r) for k, r in sorted(lammps_runs.items())}
    bq = {k: buckling_strain(r) for k, r in sorted(qc_runs.items())}
    b_l, b_q = ensemble_buckling_strain(list(bl.values())), ensemble_buckling_strain(
        list(bq.values()))
    el, eq = ensemble(list(lammps_runs.values())), ensemble(list(qc_runs.values()))
    pre = rms_rel_error_prebuckling(eq, el, b_l, b_q) if len(el["strain"]) and len(
        eq["strain"]) else {"value": None, "points": 0, "window_end_strain": None}
    post = max_rel_error_post(eq, el, b_l, b_q) if len(el["strain"]) and len(
        eq["strain"]) else max_rel_error_post({}, {}, None, None)
    return {
        "buckling_strain_lammps": b_l,
        "buckling_strain_qc": b_q,
        "buckling_strain_lammps_per_seed": {str(k): v for k, v in bl.items()},
        "buckling_strain_qc_per_seed": {str(k): v for k, v in bq.items()},
        "buckling_strain_lammps_mean_curve": buckling_strain(Run.of(el["strain"], el["mean"])),
        "buckling_strain_qc_mean_curve": buckling_strain(Run.of(eq["strain"], eq["mean"])),
        "rms_rel_error_prebuckling": pre["value"],
        "prebuckling_points": pre["points"],
        "prebuckling_window_end_strain": pre["window_end_strain"],
        "max_rel_error_post": post["value"],
        "post": post,
    }


def acceptance(metrics: dict, max_rms: float = MAX_RMS_REL_PRE,
               max_db: float = MAX_BUCKLING_STRAIN_DIFF) -> list[str]:
    """Why a case fails `make validate` (empty: it passes). A missing number fails."""
    bad = []
    rms = metrics.get("rms_rel_error_prebuckling")
    if rms is None:
        bad.append("no pre-buckling points in common")
    elif rms > max_rms:
        bad.append(f"pre-buckling RMS relative error {rms:.2%} > {max_rms:.0%}")
    b_l, b_q = metrics.get("buckling_strain_lammps"), metrics.get("buckling_strain_qc")
    if (b_l is None) != (b_q is None):
        bad.append(f"only one model buckles (LAMMPS {b_l}, QC {b_q})")
    elif b_l is not None and abs(b_l - b_q) > max_db + STRAIN_TOL:
        bad.append(f"buckling strains differ by {abs(b_l - b_q):.4f} > {max_db} "
                   f"(LAMMPS {b_l:.4f}, QC {b_q:.4f})")
    return bad


# ---- calibration staleness


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def params_staleness(params: Path, repo: Path, bridge_types=None) -> list[str]:
    """Why `params` (calibration/bridge_params.json) must be refitted; empty when it is fresh.
    Stale: missing or unreadable, a named bridge type missing, or a record it names (the
    provenance's csv_file and json_file, repo-relative) missing or with another sha256."""
    params = Path(params)
    if not params.is_file():
        return [f"{params} is missing"]
    try:
        d = json.loads(params.read_text())
        bridges = d["bridges"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        return [f"{params} is unreadable ({e})"]
    why = []
    for b in (bridge_types or sorted(bridges)):
        if b not in bridges:
            why.append(f"{params}: no parameters for bridge type {b!r}")
            continue
        prov = bridges[b].get("provenance") or {}
        if not prov:
            why.append(f"{params}: {b} names no records (no provenance)")
        for mode, rec in sorted(prov.items()):
            for kind in ("csv", "json"):
                name, sha = rec.get(f"{kind}_file"), rec.get(f"{kind}_sha256")
                if not name or not sha:
                    why.append(f"{b} {mode}: provenance lacks {kind}_file/{kind}_sha256")
                    continue
                f = Path(repo) / name
                if not f.is_file():
                    why.append(f"{b} {mode}: {name} is missing")
                elif _sha256(f) != sha:
                    why.append(f"{b} {mode}: {name} changed since the fit (sha256 differs)")
    return why
