"""Uniaxial tension of the periodic sheet to failure along x (zigzag) and y (armchair), lateral
direction relaxed to zero stress, atoms relaxed: a homogeneous path for comparison with the
homogeneous continuum (inner relaxation only). The supercell could localise; every step says
whether it stayed homogeneous, and the path is cut after the first step that did not."""

from __future__ import annotations

import numpy as np

from .fixtures_common import ETOL, FTOL_EV_PER_A, Context, log, stress_2d
from .fixtures_geometry import (
    CUTOFF_A, STOCK_RCMIN_A, bond_lengths, bond_vectors_a, deformation_gradient,
    dump_configuration, inner_shift, read_dump, write_lammps_data,
)
from .fixtures_lmp import run_deck

TENSION_DECK = "fixture_tension.lmp"
COARSE_STEP = 0.005
FINE_STEP = 0.001
FINEST_STEP = 0.0001
MAX_STRAIN = 0.6
#: A step is homogeneous when all per-atom energies agree to this (eV) and every atom's
#: displacement from the affine position matches its sublattice's to HOMOGENEOUS_U_A.
HOMOGENEOUS_PE_EV = 1.0e-6
HOMOGENEOUS_U_A = 1.0e-6
#: A step counts as converged when the largest force component is below this (eV/A).
CONVERGED_FMAX_EV_PER_A = 1.0e-8
DIRECTIONS = {"x": ("zigzag", "y"), "y": ("armchair", "x")}
_COLS = "step strain pe pe_max pe_min pxx pyy pxy lx ly lz xy fmax fnorm".split()


def _strain_grid(start: float, stop: float, step: float) -> list[float]:
    n = int(round((stop - start) / step))
    return [round(start + k * step, 10) for k in range(1, n + 1)]


class TensionPath:
    """One direction of one cutoff: runs deck passes and turns their rows into step records."""

    def __init__(self, ctx: Context, cutoff: str, pull: str):
        self.ctx, self.cutoff, self.pull = ctx, cutoff, pull
        self.lateral = DIRECTIONS[pull][1]
        self.ref = ctx.sheet_reference(cutoff)
        self.len0 = {"x": self.ref.sheet.lx, "y": self.ref.sheet.ly}
        self.dir = ctx.run_dir(cutoff, f"tension_{pull}")
        self.results = []
        self.passes = 0

    def run(self, strains: list[float], start: dict | None) -> list[dict]:
        """Steps at `strains`, starting from the reference sheet or from step record `start`."""
        tag = f"pass{self.passes}"
        self.passes += 1
        (self.dir / f"{tag}.strains").write_text("".join(f"{s:.10f}\n" for s in strains))
        if start is None:
            data = self.ref.data_file
        else:
            data = self.dir / f"{tag}.start.data"
            d = read_dump(start["_dump"])
            xyz = np.c_[d["columns"]["x"], d["columns"]["y"], d["columns"]["z"]]
            (x0, y0, z0) = d["origin"]
            write_lammps_data(data, xyz, (x0, x0 + d["lx"], y0, y0 + d["ly"], z0, z0 + d["lz"]),
                              f"cntqc tension snapshot at strain {start['strain']}", xy=d["xy"])
        res = run_deck(
            self.ctx.lmp_info.executable, TENSION_DECK,
            {"data": data, "potential": self.ctx.potential(self.cutoff).path,
             "pull": self.pull, "lateral": self.lateral, "ref_length": repr(self.len0[self.pull]),
             "strains": self.dir / f"{tag}.strains", "dump": self.dir / f"{tag}.dump",
             "spread_tol": HOMOGENEOUS_PE_EV, "ftol": FTOL_EV_PER_A, "etol": ETOL},
            self.dir, tag,
        )
        self.results.append(res)
        steps = [self._record(dict(zip(_COLS, row)), self.dir / f"{tag}.dump.{int(row[0])}", tag)
                 for row in res.table()]
        return steps

    def _record(self, row: dict, dump_path, tag: str) -> dict:
        sheet, lz = self.ref.sheet, row["lz"]
        e_pull = row[f"l{self.pull}"] / self.len0[self.pull] - 1.0
        e_lat = row[f"l{self.lateral}"] / self.len0[self.lateral] - 1.0
        exx, eyy = (e_pull, e_lat) if self.pull == "x" else (e_lat, e_pull)
        F = deformation_gradient(exx, eyy, row["xy"] / sheet.ly)
        sig = {c: stress_2d(row[f"p{c}"], lz) for c in ("xx", "yy", "xy")}
        pp, ll = self.pull * 2, self.lateral * 2
        xyz, box = dump_configuration(dump_path)
        eta, u_spread = inner_shift(sheet.positions, xyz, sheet.sublattice, F, box)
        bonds = bond_lengths(xyz, box, CUTOFF_A)
        spread = row["pe_max"] - row["pe_min"]
        homogeneous = bool(spread < HOMOGENEOUS_PE_EV and u_spread < HOMOGENEOUS_U_A)
        rec = {
            "strain": row["strain"],
            "energy_per_atom_ev": row["pe"],
            "stress_n_per_m": sig[pp],
            "nominal_stress_n_per_m": sig[pp] * (1.0 + e_lat),
            "lateral_strain": e_lat,
            "lateral_stress_n_per_m": sig[ll],
            "shear_stress_n_per_m": sig["xy"],
            "homogeneous": homogeneous,
            "intact": bool(len(bonds) == 3 * sheet.n_atoms // 2),
            "converged": bool(row["fmax"] < CONVERGED_FMAX_EV_PER_A),
            "fmax_ev_per_a": row["fmax"],
            "pe_atom_spread_ev": spread,
            "bonds_below_cutoff": int(len(bonds)),
            "bond_length_max_a": float(bonds.max()),
        }
        if homogeneous:
            rec["inner_shift_a"] = eta.tolist()
            rec["bond_lengths_a"] = np.linalg.norm(
                (bond_vectors_a(sheet.a0) + eta) @ F.T, axis=1).tolist()
        rec["_dump"] = dump_path
        rec["_pass"] = tag
        return rec


def _ok(step: dict) -> bool:
    """Still the homogeneous, fully bonded sheet the continuum describes."""
    return step["homogeneous"] and step["intact"]


def _first_failure(steps: list[dict]) -> int | None:
    for i, s in enumerate(steps):
        if not _ok(s):
            return i
    return None


def _quadratic_peak(xs, ys) -> tuple[float, float]:
    a, b, c = np.polyfit(xs, ys, 2)
    if a >= 0:
        raise ValueError("no maximum")
    x = -b / (2 * a)
    return float(x), float(np.polyval([a, b, c], x))


def _smooth_peak(steps: list[dict], key: str) -> dict:
    """Peak of `key` over homogeneous steps by a local quadratic through the sampled maximum
    and its neighbours (fine spacing), with the 5-point fit as the error estimate."""
    hs = [s for s in steps if _ok(s)]
    ys = [s[key] for s in hs]
    i = int(np.argmax(ys))
    if i == 0 or i == len(hs) - 1:
        return {"kind": "failure", "strain": hs[i]["strain"], "value": ys[i], "index": i}
    xs3 = [hs[j]["strain"] for j in (i - 1, i, i + 1)]
    x3, y3 = _quadratic_peak(xs3, ys[i - 1 : i + 2])
    lo, hi = max(0, i - 2), min(len(hs), i + 3)
    x5, y5 = _quadratic_peak([s["strain"] for s in hs[lo:hi]], ys[lo:hi])
    return {
        "kind": "smooth", "strain": x3, "value": y3, "index": i,
        "sample_spacing": float(max(np.diff(xs3))),
        "uncertainty_rel": abs(y5 - y3) / abs(y3),
        "strain_uncertainty": abs(x5 - x3),
    }


def _merge(*passes: list[dict]) -> tuple[list[dict], float]:
    """One list sorted by strain; steps at the same strain from different passes must agree
    (homogeneous paths do not remember their history): the largest energy difference. A
    good step wins over a failed one at the same strain (a finer path can last longer)."""
    merged: dict[float, dict] = {}
    worst = 0.0
    for steps in passes:
        for s in steps:
            k = round(s["strain"], 8)
            if k not in merged or (_ok(s) and not _ok(merged[k])):
                merged[k] = s
            elif _ok(merged[k]) and _ok(s):
                worst = max(worst, abs(merged[k]["energy_per_atom_ev"] - s["energy_per_atom_ev"]))
    return [merged[k] for k in sorted(merged)], worst


def tension_direction(ctx: Context, cutoff: str, pull: str) -> tuple[dict, list]:
    path = TensionPath(ctx, cutoff, pull)
    coarse = path.run(_strain_grid(0.0, MAX_STRAIN, COARSE_STEP), None)
    fail = _first_failure(coarse)
    homog = coarse[:fail] if fail is not None else coarse
    if len(homog) < 3:
        raise RuntimeError(f"tension {cutoff} {pull}: fewer than 3 homogeneous steps")
    i_peak = int(np.argmax([s["stress_n_per_m"] for s in homog]))
    passes = [coarse]
    # failure: refine from the last homogeneous coarse step, 0.001 then 0.0001
    last = homog[-1]
    # (the deck stops at the first failed step; the grids reach beyond the coarse failure
    # because a finer path can stay homogeneous a little longer)
    fine_fail = path.run(_strain_grid(last["strain"], last["strain"] + 4 * COARSE_STEP, FINE_STEP), last)
    passes.append(fine_fail)
    k = _first_failure(fine_fail)
    last_fine = fine_fail[k - 1] if k else (last if k == 0 else fine_fail[-1])
    finest = path.run(_strain_grid(last_fine["strain"], last_fine["strain"] + 4 * FINE_STEP, FINEST_STEP),
                      last_fine)
    passes.append(finest)
    if i_peak < len(homog) - 1:
        # interior maximum: 0.001 steps over +-0.01 around it
        j = max(0, i_peak - 2)
        start = homog[j] if i_peak >= 2 else None
        s0 = homog[j]["strain"] if i_peak >= 2 else 0.0
        passes.append(path.run(_strain_grid(s0, homog[i_peak]["strain"] + 2 * COARSE_STEP, FINE_STEP),
                               start))
    steps, path_mismatch = _merge(*passes)
    fail = _first_failure(steps)
    steps = steps[: fail + 1] if fail is not None else steps
    hs = [s for s in steps if _ok(s)]
    first_bad = steps[fail] if fail is not None else None
    out = {
        "pull": pull, "direction": DIRECTIONS[pull][0], "lateral": path.lateral,
        "peak": {}, "failure": {
            "last_homogeneous_strain": hs[-1]["strain"],
            "first_inhomogeneous_strain": first_bad["strain"] if first_bad else None,
            "bond_length_max_at_last_homogeneous_a": hs[-1]["bond_length_max_a"],
            "stress_at_last_homogeneous_n_per_m": hs[-1]["stress_n_per_m"],
            "stress_at_first_inhomogeneous_n_per_m": first_bad["stress_n_per_m"] if first_bad else None,
            "bonds_below_cutoff_at_first_inhomogeneous": first_bad["bonds_below_cutoff"] if first_bad else None,
            "mechanism": _mechanism(cutoff, hs[-1], first_bad, 3 * path.ref.sheet.n_atoms // 2),
        },
        "path_consistency_max_energy_difference_ev": path_mismatch,
        "n_passes": path.passes,
    }
    for key, name in (("stress_n_per_m", "stress"), ("nominal_stress_n_per_m", "nominal_stress")):
        p = _smooth_peak(steps, key)
        if p["kind"] == "failure":
            # the maximum is the last homogeneous step: resolution = the last strain increment
            prev = hs[p["index"] - 1]
            p["sample_spacing"] = hs[p["index"]]["strain"] - prev["strain"]
            p["uncertainty_rel"] = abs(p["value"] - prev[key]) / abs(p["value"])
            p["strain_uncertainty"] = p["sample_spacing"]
        p.pop("index")
        out["peak"][f"{name}_n_per_m"] = p.pop("value")
        out["peak"][f"{name}_strain"] = p.pop("strain")
        out["peak"][f"{name}_detail"] = p
    out["steps"] = [{k: v for k, v in s.items() if not k.startswith("_")} for s in steps]
    return out, path.results


def _mechanism(cutoff: str, last: dict, bad: dict | None, n_bonds: int) -> str:
    if bad is None:
        return f"no failure up to strain {MAX_STRAIN}"
    where = (f"between strain {last['strain']:.4f} (last homogeneous) and "
             f"{bad['strain']:.4f}")
    lmax = last["bond_length_max_a"]
    if cutoff == "stock" and lmax > STOCK_RCMIN_A:
        zone = f"longest bond {lmax:.4f} A inside the stock switching zone 1.7-2.0 A"
    else:
        zone = f"longest bond {lmax:.4f} A"
    broke = n_bonds - bad["bonds_below_cutoff"]
    return (f"the supercell stops being homogeneous {where} ({zone}); at the first "
            f"inhomogeneous step {broke} of {n_bonds} bonds are beyond {CUTOFF_A} A")


def tension_fixture(ctx: Context, cutoff: str) -> dict:
    ref = ctx.sheet_reference(cutoff)
    dirs, results = {}, [ref.relax]
    for pull in ("x", "y"):
        rec, res = tension_direction(ctx, cutoff, pull)
        results += res
        dirs[f"{pull}_{rec['direction']}"] = rec
        pk = rec["peak"]
        log(f"  pull {pull} ({rec['direction']}): peak {pk['stress_n_per_m']:.4f} N/m at strain "
            f"{pk['stress_strain']:.5f} ({pk['stress_detail']['kind']}); homogeneous up to "
            f"{rec['failure']['last_homogeneous_strain']:.4f}; {len(rec['steps'])} steps")
    return {
        "schema": "cntqc.fixture.tension.v1",
        "description": "Uniaxial tension of the periodic sheet along x (zigzag) and y "
        "(armchair): engineering strain along the pull imposed by the box (affine remap of the "
        "previous step), the lateral in-plane box length relaxed to zero stress (fix box/relax "
        "on it only) together with the atoms at every step. Steps 0.005, 0.001 around the "
        "peak and before failure, 0.0001 at failure. The path is cut after the first step at "
        "which the supercell is no longer homogeneous.",
        "cutoff": cutoff,
        "reference": {"bond_length_a": ref.sheet.a0, "energy_per_atom_ev": ref.energy_per_atom_ev,
                      "area_per_atom_a2": ref.sheet.area_per_atom,
                      "supercell": {"nx": ctx.nx, "ny": ctx.ny, "n_atoms": ref.sheet.n_atoms,
                                    "lx_a": ref.sheet.lx, "ly_a": ref.sheet.ly, "lz_a": ref.lz_a}},
        "definitions": {
            "strain": "engineering strain along the pull, L / L0 - 1 (box length)",
            "lateral_strain": "L_lateral / L0_lateral - 1",
            "stress_n_per_m": "Cauchy 2D stress along the pull, -p * lz * 1e-5 N/m (p in bar, lz "
            "in A), force per current width",
            "nominal_stress_n_per_m": "force per reference width = stress * (1 + lateral_strain) "
            "= (1 / area_per_atom) dE/dstrain",
            "homogeneous": f"per-atom energies within {HOMOGENEOUS_PE_EV} eV and displacements "
            f"from F X matching per sublattice within {HOMOGENEOUS_U_A} A",
            "converged": f"fmax < {CONVERGED_FMAX_EV_PER_A} eV/A",
            "bond_lengths_a": "|F (A_m + eta)| for A_m = (sqrt3/2 a0, a0/2), (-sqrt3/2 a0, a0/2), "
            "(0, -a0) (homogeneous steps only)",
            "inner_shift_a": "eta, reference coordinates, as in sheet_strains",
            "peak": "maximum over homogeneous steps; 'smooth': vertex of the quadratic through "
            "the sampled maximum and its two neighbours, uncertainty from the 5-point fit; "
            "'failure': the maximum is the last homogeneous step, uncertainty = the change over "
            "the last increment",
        },
        "x_zigzag": dirs["x_zigzag"],
        "y_armchair": dirs["y_armchair"],
        "provenance": ctx.provenance(
            cutoff, [TENSION_DECK], results,
            max(s["fmax_ev_per_a"] for r in dirs.values() for s in r["steps"] if s["homogeneous"])),
    }
