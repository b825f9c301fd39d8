#!/usr/bin/env python3
"""Post-buckling resolution study of the Fig. 4 DWCNT: how the energy after buckling (up to 8 %), the
buckling strain and the post-buckling pattern move with the mesh (issue 8: resolution error
or another branch?).

    python bench/post_buckling.py [--cases NAME ...] [--strain S] [--jobs 2] [--threads 1]
                                  [--config bench/post_buckling.json] [--out bench]

Each case of the config is a scene variant (base scene, `common`, then the case's `override`,
deep-merged as in make bench). It runs `cntqc run SCENE --out RUNS/NAME --force --quiet`
(RUNS = $CNTQC_CACHE/bench/post), `--jobs` at a time with `--threads` rayon threads each,
cached by the scene, the binary's sha256 and the thread count (the key is written beside the
run as RUNS/NAME.key once it has finished). Writes OUT/post_buckling.csv (one row per case)
and OUT/post_buckling.png (energy against the load per case; the energy at the post-buckling
strain against the degrees of freedom). The post-buckling strain is `--strain`, or the
config's `strain`, or else the largest load that every case reached converged (a fine mesh can stop early: a ridge sharper than the lattice
brings a second neighbour inside the 2 A cutoff, and the run ends marked incomplete; its
converged steps still count). Units: eV, A; energies relative to the relaxed, clamped
tube; strain dimensionless.

Columns: `case`, `span_a`, `columns` (around, per wall), `axial_spans`, `quadrature`, `dofs`,
`wall_s` (the whole process), `evaluations` (over the run, relaxation included),
`buckling_strain` (cntqc's: the reaction's first drop), `energy_pre_ev` (at the last step
before that drop, pre-buckling), `energy_post_ev` (at `post_strain`), `phase` there, `complete`,
`last_converged_strain`, and of the outer wall there `wave_number`, `axial_wavelength_a`,
`periodic_amplitude_a` (`src/morphology.rs`), `max_step_evaluations` (of the largest step),
`escapes` (steps along unstable modes, `solver.escape`) and `first_escape_strain`,
`error_vs_limit` (E / E0 - 1 at `post_strain`). The three finest cases marked `"uniform"` give the limit E0 of E(h) = E0 +
c h^p (p on a grid; the order is not constant from 1 to 2.5 A), written to
OUT/post_buckling_limit.json with p.

A config may also name a `reference` case (the 10-wall piece, bench/post_buckling_mwcnt10.json:
issue 8's "within 1 % of the reference model at every converged step"): every case is then
compared with it at each load both converged, written to OUT/PREFIX_steps.csv (`case`, `load`,
`energy_ev`, `reference_energy_ev`, `rel_error` = E / E_ref - 1) and summarised per case in
the main table (`max_abs_rel_error`, `worst_load`, `loads_compared`, `loads_missing`: loads
the reference converged and the case did not; with relaxed vdW audits in the runs also
`audit_energy_ev`, `model_error`, `audit_rel_error` per load and `max_abs_model_error`,
`max_abs_audit_rel_error` per case, bench/post_buckling_mwcnt10_audit.json). Other config keys: `prefix` (output file stem,
default post_buckling; its runs go to $CNTQC_CACHE/bench/PREFIX), `title`, `plot_from`
(the strain from which the curves are drawn, default 0.05) and `plot` ("solver": evaluations
per step and the lowest curvature of the searches for unstable modes instead of the energies,
bench/escape_dwcnt.json).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "calibration"))

from cntqc_calib import bench_metrics as M  # noqa: E402
from cntqc_calib.cache import write_text_atomic  # noqa: E402

COLUMNS = ["case", "span_a", "columns", "axial_spans", "quadrature", "dofs", "wall_s",
           "evaluations", "buckling_strain", "energy_pre_ev", "energy_post_ev", "post_strain",
           "phase", "complete", "last_converged_strain", "wave_number", "axial_wavelength_a",
           "periodic_amplitude_a", "max_step_evaluations", "escapes", "first_escape_strain"]


def scenes(cfg: dict, repo: Path = REPO) -> dict[str, dict]:
    """Case name -> scene."""
    base = json.loads((repo / cfg["base_scene"]).read_text())
    out = {}
    for c in cfg["cases"]:
        s = M.deep_merge(M.deep_merge(base, cfg.get("common", {})), c.get("override", {}))
        s["name"] = f"{base['name']}_post_{c['name']}"
        out[c["name"]] = s
    return out


def converged_steps(run: Path) -> list[dict]:
    """The converged rows of a run's steps.csv."""
    return [r for r in M.read_csv_rows(run / "steps.csv") if r["converged"] == "true"]


def converged_loads(steps: list[dict]) -> set[float]:
    """The loads of converged steps (rounded, so that equal grid loads compare equal)."""
    return {round(float(r["load"]), 10) for r in steps}


def collect(name: str, run: Path, wall_s: float | None, strain: float | None = None,
            allow_missing: bool = False, steps: list[dict] | None = None) -> dict:
    """The row of one run directory, its post-buckling energy at `strain` (default: its last
    converged load; with `allow_missing`, None where the run stopped before it); `steps`: its
    converged steps if already read."""
    prov = json.loads((run / "provenance.json").read_text())
    steps = converged_steps(run) if steps is None else steps
    if not steps:
        raise SystemExit(f"error: {run}/steps.csv: no converged step; rerun case {name}")
    summ = prov["summary"]
    walls = prov["mesh"]["walls"]
    buck = summ.get("buckling_load")
    last = steps[-1]
    reached = True
    if strain is not None:
        at = [r for r in steps if abs(float(r["load"]) - strain) < 1e-9]
        if not at and not allow_missing:
            raise SystemExit(f"error: {run}: no converged step at strain {strain}")
        reached = bool(at)
        last = at[0] if at else last
    pre = [r for r in steps if buck is None or float(r["load"]) <= float(buck) + 1e-12]
    morph = [r for r in M.read_csv_rows(run / "morphology.csv") if r["step"] == last["step"]]
    outer = max(morph, key=lambda r: int(r["wall"])) if morph else {}
    return {
        "case": name,
        "span_a": prov["scene"]["mesh"]["span_a"],
        "columns": "/".join(str(w["columns"]) for w in walls),
        "axial_spans": walls[0]["axial_spans"],
        "quadrature": "x".join(str(q) for q in prov["scene"]["mesh"]["quadrature"]),
        "dofs": prov["mesh"]["dofs"],
        "wall_s": wall_s,
        "evaluations": prov["relaxation"]["evaluations"] + sum(int(r["evaluations"]) for r in steps),
        "buckling_strain": buck,
        "energy_pre_ev": float(pre[-1]["energy_ev"]) if pre else None,
        "energy_post_ev": float(last["energy_ev"]) if reached else None,
        "post_strain": strain if strain is not None else float(last["load"]),
        "phase": last["phase"] if reached else None,
        "complete": bool(prov.get("complete")),
        "last_converged_strain": float(steps[-1]["load"]),
        "wave_number": outer.get("wave_number") if reached else None,
        "axial_wavelength_a": (outer.get("axial_wavelength_a") or None) if reached else None,
        "periodic_amplitude_a": outer.get("periodic_amplitude_a") if reached else None,
        "max_step_evaluations": max(int(r["evaluations"]) for r in steps),
        "escapes": sum(int(r.get("escapes") or 0) for r in steps),
        "first_escape_strain": next((float(r["load"]) for r in steps
                                     if int(r.get("escapes") or 0) > 0), None),
    }


REFERENCE_COLUMNS = ["max_abs_rel_error", "worst_load", "loads_compared", "loads_missing"]
AUDIT_COLUMNS = ["max_abs_model_error", "max_abs_audit_rel_error"]


def audit_energy(row: dict) -> float | None:
    """The relaxed vdW audit's energy of a steps.csv row (`energy_audit_relaxed_ev`,
    src/scene/audit.rs), or None without one (or where its minimisation did not converge)."""
    v = row.get("energy_audit_relaxed_ev")
    if v in (None, ""):
        return None
    v = float(v)
    return v if v == v else None


def against_reference(steps: dict[str, list[dict]], reference: str) -> tuple[list[dict], dict]:
    """Each case's energy at every load (> 0) that it and `reference` both converged, relative
    to the reference's: the long rows (case, load, energy_ev, reference_energy_ev, rel_error)
    and per case the largest |rel_error|, its load, the number of loads compared and the
    reference's converged loads the case lacks. If any case carries a relaxed vdW audit, the
    long rows add `audit_energy_ev` (the audit model minimised from the case's state),
    `model_error` = E / E_audit - 1 (the case's model error on its own branch) and
    `audit_rel_error` = E_audit / E_ref - 1 (what is left: mesh and branch), and the summary
    the largest |model_error| and |audit_rel_error| (None for a case without an audit)."""
    ref = {round(float(r["load"]), 10): float(r["energy_ev"]) for r in steps[reference]}
    ref = {k: v for k, v in ref.items() if k > 0 and v > 0}
    audited = any(audit_energy(r) is not None for rows in steps.values() for r in rows)
    long, summary = [], {}
    for name, rows in steps.items():
        own = {round(float(r["load"]), 10): float(r["energy_ev"]) for r in rows}
        audit = {round(float(r["load"]), 10): audit_energy(r) for r in rows}
        worst, at = 0.0, None
        model, left = [], []
        common = set(own) & set(ref)
        for load in sorted(common):
            e = own[load] / ref[load] - 1
            row = {"case": name, "load": load, "energy_ev": own[load],
                   "reference_energy_ev": ref[load], "rel_error": e}
            if audited:
                a = audit[load]
                row.update({"audit_energy_ev": a,
                            "model_error": own[load] / a - 1 if a else None,
                            "audit_rel_error": a / ref[load] - 1 if a else None})
                if a:
                    model.append(abs(row["model_error"]))
                    left.append(abs(row["audit_rel_error"]))
            long.append(row)
            if at is None or abs(e) > abs(worst):
                worst, at = e, load
        summary[name] = {"max_abs_rel_error": abs(worst) if at is not None else None,
                         "worst_load": at, "loads_compared": len(common),
                         "loads_missing": len(set(ref) - set(own))}
        if audited:
            summary[name].update({"max_abs_model_error": max(model) if model else None,
                                  "max_abs_audit_rel_error": max(left) if left else None})
    return long, summary


def extrapolate(h: list[float], e: list[float]) -> dict | None:
    """E(h) = E0 + c h^p by least squares (p on a grid from 0.5 to 12, E0 and c linear): the
    h -> 0 limit of a uniformly refined sequence (at least three spans)."""
    import numpy as np

    if len(h) < 3:
        return None
    h, e = np.asarray(h, float), np.asarray(e, float)
    best = None
    for p in np.arange(0.5, 12.0001, 0.01):
        a = np.stack([np.ones_like(h), h ** p], axis=1)
        coef, *_ = np.linalg.lstsq(a, e, rcond=None)
        res = float(np.sum((a @ coef - e) ** 2))
        if best is None or res < best[0]:
            best = (res, float(p), float(coef[0]), float(coef[1]))
    res, p, e0, c = best
    return {"energy_limit_ev": e0, "order": p, "coefficient": c,
            "rms_residual_ev": (res / len(h)) ** 0.5, "spans_a": h.tolist()}


def run_cases(todo: dict[str, dict], runs: Path, binary: Path, threads: int, jobs: int) -> dict:
    """Run the scenes not in the cache, `jobs` at a time; name -> wall seconds."""
    bin_sha = hashlib.sha256(binary.read_bytes()).hexdigest()
    runs.mkdir(parents=True, exist_ok=True)
    times, pending, active = {}, [], {}
    for name, scene in todo.items():
        key = M.qc_cache_key(scene, bin_sha, threads)
        keyfile = runs / f"{name}.key"
        if keyfile.is_file() and (runs / name / "provenance.json").is_file():
            cached = json.loads(keyfile.read_text())
            if cached.get("key") == key:
                times[name] = cached.get("wall_s")
                print(f"  {name}: cached")
                continue
        pending.append((name, scene, key))
    env = {**os.environ, "RAYON_NUM_THREADS": str(threads)}
    while pending or active:
        while pending and len(active) < jobs:
            name, scene, key = pending.pop(0)
            path = runs / f"{name}.json"
            path.write_text(json.dumps(scene, indent=1))
            print(f"  {name}: running ({threads} thread(s))", flush=True)
            proc = subprocess.Popen([str(binary), "run", str(path), "--out", str(runs / name),
                                     "--force", "--quiet"], env=env, stderr=subprocess.PIPE,
                                    text=True)
            active[name] = (proc, key, time.monotonic())
        time.sleep(0.5)
        for name in [n for n, (p, _, _) in active.items() if p.poll() is not None]:
            proc, key, t0 = active.pop(name)
            wall = time.monotonic() - t0
            err = proc.stderr.read()
            if not (runs / name / "provenance.json").is_file():
                raise SystemExit(f"error: case {name} failed (exit {proc.returncode}) before "
                                 f"writing its run: {err[-2000:]}")
            # A run that stopped early (it is marked incomplete) still has its converged
            # steps; it is kept and reported with the reason.
            why = err.strip().splitlines()[-1] if proc.returncode != 0 and err.strip() else None
            write_text_atomic(runs / f"{name}.key",
                              json.dumps({"key": key, "wall_s": wall, "stopped": why}))
            times[name] = wall
            print(f"  {name}: {'stopped early' if why else 'done'} in {wall:.0f} s", flush=True)
    return times


def plot(rows: list[dict], curves: dict[str, list[tuple[float, float]]], out: Path,
         fit: dict | None = None, uniform: set[str] = frozenset(), *,
         errors: list[dict] | None = None, plot_from: float = 0.05,
         title: str = "Fig. 4 DWCNT after buckling: energy against resolution (local vdW, graded ends)",
         reference: str | None = None) -> None:
    """Energy against strain per case; energy at the post-buckling strain against DOFs (filled:
    the cases in `uniform`), or with `errors` (rows of `against_reference`) each case's
    relative error against the reference per load, with the 1 % band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8), dpi=110)
    for i, (name, pts) in enumerate(curves.items()):
        late = [(x, y) for x, y in pts if x >= plot_from - 1e-12]  # buckling and after
        if late:
            x, y = zip(*late)
            a.plot([100 * v for v in x], y, "-", lw=1.0, color=f"C{i % 10}", label=name)
    a.set_xlabel(f"compressive strain (%), from {100 * plot_from:g} %")
    a.set_ylabel("energy (eV)")
    a.legend(fontsize=7)
    a.grid(alpha=0.3)
    if errors is not None:
        # Each case against the reference, and with a relaxed audit also the audit model
        # minimised on the case's branch.
        series = [("rel_error", "o-", 3, 1.0, ""),
                  ("audit_rel_error", "x--", 4, 0.8, ": audit model on its branch")]
        for i, name in enumerate(curves):
            for key, style, ms, lw, suffix in series:
                pts = [(e["load"], e[key]) for e in errors
                       if e["case"] == name and e.get(key) is not None]
                if name != reference and pts:
                    x, y = zip(*pts)
                    b.plot([100 * v for v in x], [100 * v for v in y], style, ms=ms, lw=lw,
                           color=f"C{i % 10}", label=f"{name}{suffix}")
        b.axhspan(-1, 1, color="0.85", zorder=0, label="within 1 %")
        b.axhline(0, color="k", lw=0.6)
        b.set_xlabel("compressive strain (%)")
        b.set_ylabel(f"energy against {reference} (%)")
        b.set_yscale("symlog", linthresh=1.0)
        b.legend(fontsize=7)
    else:
        for r in [r for r in rows if r["energy_post_ev"] is not None]:
            filled = r["case"] in uniform
            b.plot(r["dofs"], r["energy_post_ev"], "o" if filled else "s", ms=6,
                   mfc="C0" if filled else "none", mec="C0")
            b.annotate(r["case"], (r["dofs"], r["energy_post_ev"]), fontsize=7,
                       xytext=(4, 3), textcoords="offset points")
        if fit:
            b.axhline(fit["energy_limit_ev"], color="k", ls="--", lw=0.8,
                      label=f"h -> 0 limit {fit['energy_limit_ev']:.1f} eV "
                            f"(order {fit['order']:.1f})")
            b.legend(fontsize=8)
        b.set_xscale("log")
        b.set_xlabel("degrees of freedom")
        b.set_ylabel(f"energy at {100 * rows[0]['post_strain']:.2f} % (eV)")
        b.set_title("filled: uniform refinement; open: one direction or quadrature", fontsize=9)
    b.grid(alpha=0.3, which="both")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    M.savefig_atomic(fig, out)
    plt.close(fig)


def plot_solver(steps: dict[str, list[dict]], out: Path, title: str, plot_from: float) -> None:
    """The solver's side of a study (config `"plot": "solver"`): evaluations per step against
    the load for every case (left), and the lowest curvature of each step's search for unstable
    modes (`lowest_curvature`, negative: unstable) for the cases that searched (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8), dpi=110)
    for i, (name, rows) in enumerate(steps.items()):
        rows = [r for r in rows if float(r["load"]) >= plot_from - 1e-12 and float(r["load"]) > 0]
        style = "--" if "escape" in name or "check" in name else "-"
        if rows:
            a.plot([100 * float(r["load"]) for r in rows], [int(r["evaluations"]) for r in rows],
                   style, lw=1.0, color=f"C{i % 10}", label=name)
        pts = [(100 * float(r["load"]), float(r["lowest_curvature"])) for r in rows
               if r.get("lowest_curvature") not in (None, "", "NaN", "nan")]
        if pts:
            x, y = zip(*pts)
            b.plot(x, y, "o" + style, ms=3, lw=0.8, color=f"C{i % 10}", label=name)
            for r in rows:
                if int(r.get("escapes") or 0) > 0:
                    b.axvline(100 * float(r["load"]), color=f"C{i % 10}", lw=0.5, alpha=0.5)
    a.set_yscale("log")
    a.set_xlabel("compressive strain (%)")
    a.set_ylabel("evaluations in the step")
    a.legend(fontsize=6, ncol=2)
    a.grid(alpha=0.3, which="both")
    b.axhline(0, color="k", lw=0.6)
    b.set_yscale("symlog", linthresh=0.01)
    b.set_xlabel("compressive strain (%)")
    b.set_ylabel("lowest curvature of P^-1 H (negative: unstable)")
    b.set_title("vertical lines: steps that escaped along an unstable mode", fontsize=9)
    b.legend(fontsize=6)
    b.grid(alpha=0.3, which="both")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    M.savefig_atomic(fig, out)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=REPO / "bench" / "post_buckling.json")
    ap.add_argument("--cases", nargs="*", help="only these cases (default: all)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--strain", type=float, default=None,
                    help="compare at this load (default: the largest every case reached); "
                         "cases that stopped before it are listed without an energy")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=REPO / "bench")
    cache = Path(os.environ.get("CNTQC_CACHE", Path.home() / ".cache" / "cntqc"))
    ap.add_argument("--runs", type=Path, default=None,
                    help="run directories (default $CNTQC_CACHE/bench/post, or "
                         "$CNTQC_CACHE/bench/PREFIX for a config with a prefix)")
    ap.add_argument("--binary", type=Path,
                    default=Path(os.environ.get("CARGO_TARGET_DIR", cache / "target"))
                    / "release" / "cntqc")
    a = ap.parse_args(argv)
    if not a.binary.is_file():
        raise SystemExit(f"error: {a.binary} not found; run `make build` (or pass --binary)")
    cfg = json.loads(a.config.read_text())
    prefix = cfg.get("prefix", "post_buckling")
    if a.runs is None:
        a.runs = cache / "bench" / ("post" if prefix == "post_buckling" else prefix)
    todo = scenes(cfg)
    reference = cfg.get("reference")
    if reference is not None and reference not in todo:
        raise SystemExit(f"error: {a.config}: reference {reference!r} is not a case; "
                         f"cases: {sorted(todo)}")
    if a.cases:
        unknown = sorted(set(a.cases) - set(todo))
        if unknown:
            raise SystemExit(f"error: {a.config}: no case {unknown}; cases: {sorted(todo)}")
        todo = {k: v for k, v in todo.items() if k in a.cases or k == reference}
    times = run_cases(todo, a.runs, a.binary, a.threads, a.jobs)
    if a.strain is None:
        a.strain = cfg.get("strain")
    steps = {n: converged_steps(a.runs / n) for n in todo}
    if a.strain is None:
        common = set.intersection(*(converged_loads(steps[n]) for n in todo))
        if not common:
            raise SystemExit("error: the cases share no converged load")
        strain = max(common)
    else:
        strain = a.strain
    rows = [collect(n, a.runs / n, times.get(n), strain, allow_missing=a.strain is not None,
                    steps=steps[n]) for n in todo]
    curves = {n: [(float(r["load"]), float(r["energy_ev"])) for r in steps[n]] for n in todo}
    # The h -> 0 limit from the three finest cases marked uniform (the order of convergence
    # is not constant over 1 to 2.5 A), and each case against it.
    flagged = {c["name"] for c in cfg["cases"] if c.get("uniform")}
    uniform = sorted((float(r["span_a"]), r["energy_post_ev"]) for r in rows
                     if r["case"] in flagged and r["energy_post_ev"] is not None)
    fit = extrapolate(*zip(*uniform[:3])) if len(uniform) >= 3 else None
    for r in rows:
        r["error_vs_limit"] = (r["energy_post_ev"] / fit["energy_limit_ev"] - 1
                               if fit and r["energy_post_ev"] is not None else None)
    errors = None
    columns = COLUMNS + ["error_vs_limit"]
    if reference is not None:
        errors, per_case = against_reference(steps, reference)
        for r in rows:
            r.update(per_case[r["case"]])
        columns += REFERENCE_COLUMNS
        if errors and "model_error" in errors[0]:
            columns += AUDIT_COLUMNS
        long = io.StringIO()
        lw = csv.DictWriter(long, fieldnames=list(errors[0]) if errors else ["case"],
                            lineterminator="\n")
        lw.writeheader()
        for e in errors:
            lw.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in e.items()})
        write_text_atomic(a.out / f"{prefix}_steps.csv", long.getvalue())
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    if fit:
        write_text_atomic(a.out / f"{prefix}_limit.json", json.dumps(
            {**fit, "post_strain": rows[0]["post_strain"],
             "definition": "E(h) = E0 + c h^p through the three finest uniform cases; "
                           "error_vs_limit = E / E0 - 1"}, indent=2) + "\n")
        print(f"limit h -> 0: E0 = {fit['energy_limit_ev']:.2f} eV, order p = {fit['order']:.2f}, "
              f"rms residual {fit['rms_residual_ev']:.3f} eV over spans {fit['spans_a']}")
    write_text_atomic(a.out / f"{prefix}.csv", buf.getvalue())
    if cfg.get("plot") == "solver":
        plot_solver(steps, a.out / f"{prefix}.png", cfg.get("title", prefix),
                    cfg.get("plot_from", 0.0))
    else:
        plot(rows, curves, a.out / f"{prefix}.png", fit, flagged, errors=errors,
             plot_from=cfg.get("plot_from", 0.05), reference=reference,
             **({"title": cfg["title"]} if "title" in cfg else {}))
    print(buf.getvalue())
    print(f"wrote {a.out / (prefix + '.csv')} and {a.out / (prefix + '.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
