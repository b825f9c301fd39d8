#!/usr/bin/env python3
"""`make validate`: the paper's Fig. 4, fully atomistic (LAMMPS) against multiscale (cntqc), on
the 6 nm (5,5)/(10,10) DWCNT under compression, non-bridged and 1 % sp3-bridged, each model as
an ensemble over seeds.

    python validation/run_validate.py [--seeds 1 2 3] [--cases nonbridged sp3_calibrated ...]
        [--jobs auto|1|2] [--threads 2] [--no-lammps] [--no-qc] [--force-qc] [--force-lammps]
        [--no-calibrate] [--cntqc PATH] [--out validation/fig4]

Comparisons (LAMMPS case <- QC scene; `gate`: its numbers decide the exit status):
    nonbridged      nonbridged <- scenes/fig4_nonbridged.json        gate
    sp3_calibrated  sp3        <- scenes/fig4_sp3_calibrated.json    reported (the 1 % density
                                  field; README: it buckles 0.75 % after LAMMPS)
    sp3_paper       sp3        <- scenes/fig4_sp3_paper.json         reported
    sp3_plain       sp3        <- scenes/fig4_sp3_plain.json         reported
    sp3_sites       sp3        <- scenes/fig4_sp3_sites.json         gate (the five atomistic
                                  bridge sites as discrete bridges of the calibrated law)

Steps: (1) when a bridged case is asked for and calibration/bridge_params.json is missing or
stale (a record it names changed, `validate_metrics.params_staleness`), stage one
(`python -m cntqc_calib run`) and the fit (`cntqc fit`) run first; (2) the LAMMPS runs
(`cntqc_calib.fig4_lammps`, one process each, np 1; two side by side only with --jobs 2, or
--jobs auto on an otherwise idle machine), cached in $CNTQC_CACHE/validate/lammps/<hash>/;
(3) the QC runs, `cntqc run` of each scene with `imperfection.seed` = the seed and
`output.vtu_every` = 0, the variant scene written into the cache (never into scenes/), cached in
$CNTQC_CACHE/validate/qc/<scene>/<key>/ (key: sha256 of the variant scene, the binary and the
thread count; made in a partial directory and renamed); (4) the outputs in --out:

- curves.csv: one row per run and step: model (lammps|qc), case, seed, step, strain,
  energy_ev, converged;
- ensemble.csv: per model, case and strain: seeds_converged, energy_mean_ev, energy_min_ev,
  energy_max_ev, energy_std_ev (over the seeds converged at that strain);
- metrics.json: per comparison the metrics of `cntqc_calib.validate_metrics` (definitions
  there and in the file), wall times and seeds;
- fig4.png: energy (aJ) against strain (%), ensemble means with min-max bands.

Exit status: 0 when every gated comparison passes (pre-buckling RMS relative error <= 5 % and
buckling strains within 0.005), 1 when one fails (printed), 2 when a gated comparison could not
be evaluated (runs missing or failed, e.g. a cntqc without the `bridges` scene field).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import datetime as _dt
import hashlib
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "calibration"))

from cntqc_calib import bench_lammps as BL  # noqa: E402
from cntqc_calib import bench_metrics as BM  # noqa: E402
from cntqc_calib import fig4_lammps as F4  # noqa: E402
from cntqc_calib import validate_metrics as VM  # noqa: E402

SCHEMA = "cntqc.validate.fig4.v1"
EV_TO_AJ = 0.160218
PARAMS = REPO / "calibration" / "bridge_params.json"


@dataclass(frozen=True)
class Comparison:
    name: str
    lammps_case: str
    scene: str
    gate: bool
    bridge_type: str | None = None


COMPARISONS = (
    Comparison("nonbridged", "nonbridged", "scenes/fig4_nonbridged.json", True),
    Comparison("sp3_calibrated", "sp3", "scenes/fig4_sp3_calibrated.json", False, "sp3"),
    Comparison("sp3_paper", "sp3", "scenes/fig4_sp3_paper.json", False, "sp3"),
    Comparison("sp3_plain", "sp3", "scenes/fig4_sp3_plain.json", False, "sp3"),
    Comparison("sp3_sites", "sp3", "scenes/fig4_sp3_sites.json", True, "sp3"),
)


def log(msg: str) -> None:
    print(f"[validate] {msg}", file=sys.stderr, flush=True)


def write_atomic(path: Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def find_cntqc(explicit: str | None) -> Path:
    cands = [explicit, os.environ.get("CNTQC_BIN")]
    if os.environ.get("CARGO_TARGET_DIR"):
        cands.append(str(Path(os.environ["CARGO_TARGET_DIR"]) / "release" / "cntqc"))
    cands.append(str(BL.cache_root() / "target" / "release" / "cntqc"))
    for c in cands:
        if c and Path(c).is_file() and os.access(c, os.X_OK):
            return Path(c)
    raise SystemExit("error: the cntqc binary was not found (--cntqc, $CNTQC_BIN, "
                     "$CARGO_TARGET_DIR/release/cntqc). Fix: `make build`")


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def foreign_cores(seconds: float = 2.0) -> float | None:
    """Cores kept busy by other processes over `seconds` (this process sleeps meanwhile)."""
    b0 = BL.machine_busy_s()
    time.sleep(seconds)
    b1 = BL.machine_busy_s()
    return None if b0 is None or b1 is None else (b1 - b0) / seconds


# ---- calibration


def ensure_calibrated(binary: Path | None, bridge_types: list[str], jobs: int,
                      allowed: bool) -> list[str]:
    """Refit when bridge_params.json is stale; returns what was stale (empty: fresh)."""
    why = VM.params_staleness(PARAMS, REPO, bridge_types)
    if not why:
        return []
    log("calibration/bridge_params.json is stale: " + "; ".join(why))
    if not allowed:
        log("  --no-calibrate: going on with it as it is")
        return why
    env = dict(os.environ, PYTHONPATH=str(REPO / "calibration"))
    log(f"  stage one: python -m cntqc_calib run --jobs {jobs}")
    subprocess.run([sys.executable, "-m", "cntqc_calib", "run", "--jobs", str(jobs)], cwd=REPO,
                   env=env, check=True)
    if binary is None:
        raise SystemExit("error: the fit needs the cntqc binary. Fix: `make build`")
    log(f"  stage two: {binary} fit")
    subprocess.run([str(binary), "fit"], cwd=REPO, env=env, check=True)
    left = VM.params_staleness(PARAMS, REPO, bridge_types)
    if left:
        raise SystemExit("error: bridge_params.json still stale after `make calibrate`: "
                         + "; ".join(left))
    return why


# ---- LAMMPS


def run_lammps(cases: list[str], seeds: list[int], jobs: int, force: bool,
               use_cache_only: bool) -> dict[str, dict[int, BL.BenchRun]]:
    todo = [(c, k) for c in cases for k in seeds]
    out: dict[str, dict[int, BL.BenchRun]] = {c: {} for c in cases}

    def one(c: str, k: int) -> BL.BenchRun | None:
        o = F4.Fig4Options(case=c, seed=k)
        if use_cache_only:
            return cached_lammps(o)
        t0 = time.monotonic()
        r = F4.run(o, force=force, quiet=jobs > 1)
        log(f"LAMMPS {c} seed {k}: {'cached' if r.cached else 'ran'} "
            f"{r.run['wall_s']['total']:.1f} s, {r.run['steps_unconverged']} steps unconverged "
            f"[{time.monotonic() - t0:.1f} s here]")
        return r

    with cf.ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futs = {pool.submit(one, c, k): (c, k) for c, k in todo}
        for f in cf.as_completed(futs):
            c, k = futs[f]
            try:
                r = f.result()
            except Exception as e:  # noqa: BLE001 - report, go on with the rest
                log(f"LAMMPS {c} seed {k} FAILED: {e}")
                continue
            if r is not None:
                out[c][k] = r
    return out


def cached_lammps(o: "F4.Fig4Options") -> BL.BenchRun | None:
    """The cached run of `o` or None; nothing is run (the input hash needs the inputs)."""
    root = F4.cache_dir()
    root.mkdir(parents=True, exist_ok=True)
    scratch = root / f".prepare-{os.getpid()}-{threading.get_ident()}"
    try:
        structure = F4.bridged_tube(o.rho if o.case == "sp3" else 0.0, o.placement_seed(),
                                    periods=o.periods) \
            if o.case in ("sp3", "nonbridged_shifted") else None
        case = BL.Case(f"fig4_{o.case}", F4.WALLS, o.periods, o.steps, o.max_strain, "")
        p = BL.prepare(case, F4.settings(o), scratch, structure)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    d = root / p.hash
    return BL.read_run(d) if (d / "run.json").is_file() else None


def lammps_run_curve(r: BL.BenchRun) -> VM.Run:
    return VM.Run.of([c["strain"] for c in r.curve], [c["energy_ev"] for c in r.curve],
                     [c["converged"] for c in r.curve])


# ---- QC


@dataclass
class QcResult:
    seed: int
    dir: Path | None
    meta: dict
    rows: list[dict] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(self.rows)


def qc_variant(scene_path: str, seed: int) -> dict:
    scene = json.loads((REPO / scene_path).read_text())
    scene = BM.deep_merge(scene, {"imperfection": {"seed": int(seed)},
                                  "output": {"vtu_every": 0}})
    scene["name"] = f"{scene['name']}-seed{seed}"
    return scene


def diagnose(log_text: str) -> str:
    tail = log_text.strip().splitlines()[-6:]
    text = " ".join(tail)
    if "unknown field" in text and "bridges" in text:
        return ("this cntqc does not know the scene field `bridges` yet (the Rust side of "
                "issue 9): rebuild with it, then re-run `make validate`. cntqc said: " + text)
    if "built without" in text:
        return "this cntqc cannot run scenes: " + text
    return "cntqc failed: " + text


def run_qc(scene_path: str, seed: int, binary: Path, bin_sha: str, threads: int,
           force: bool, use_cache_only: bool) -> QcResult:
    scene = qc_variant(scene_path, seed)
    key = BM.qc_cache_key(scene, bin_sha, threads)
    root = BL.cache_root() / "validate" / "qc" / Path(scene_path).stem
    final = root / key[:24]
    if (final / "qc.json").is_file() and not force:
        meta = json.loads((final / "qc.json").read_text())
        if meta.get("key") == key:
            return QcResult(seed, final, meta, BM.read_csv_rows(final / "steps.csv"))
    if use_cache_only:
        return QcResult(seed, None, {"status": "not cached", "key": key})
    root.mkdir(parents=True, exist_ok=True)
    work = root / f"{key[:24]}.partial-{os.getpid()}"
    shutil.rmtree(work, ignore_errors=True)
    scene_file = root / f"{key[:24]}.scene.json"
    scene_text = json.dumps(scene, indent=1) + "\n"
    write_atomic(scene_file, scene_text)
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    # `bridges.params: calibrated` must read this work tree's fit (the variant lives in the cache)
    env.setdefault("CNTQC_BRIDGE_PARAMS", str(PARAMS))
    env.setdefault("CNTQC_CACHE", str(BL.cache_root()))
    env.setdefault("CNTQC_VENV", str(BL.cache_root() / "venv"))
    cmd = [str(binary), "run", str(scene_file), "--out", str(work), "--force", "--quiet"]
    date = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    log_file = root / f"{key[:24]}.log"
    busy0 = BL.machine_busy_s()
    t0 = time.monotonic()
    with open(log_file, "w") as out:
        proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - t0
    busy1 = BL.machine_busy_s()
    proc.returncode = os.waitstatus_to_exitcode(status)
    cpu = usage.ru_utime + usage.ru_stime
    log_text = log_file.read_text(errors="replace")
    prov = {}
    if (work / "provenance.json").is_file():
        prov = json.loads((work / "provenance.json").read_text())
    complete = proc.returncode == 0 and bool(prov.get("complete"))
    meta = {"schema": "cntqc.validate.qc_run.v1", "key": key, "scene": scene_path,
            "seed": seed, "wall_s": wall, "returncode": proc.returncode, "complete": complete,
            "threads": threads, "binary": str(binary), "binary_sha256": bin_sha,
            "cpu_s": cpu, "foreign_load_cores": BL.foreign_load(busy0, busy1, cpu, wall),
            "foreign_load_note": "mean number of cores other processes kept busy during the run",
            "summary": prov.get("summary"), "command": cmd, "date": date}
    if not (work / "steps.csv").is_file() or not prov:
        shutil.rmtree(work, ignore_errors=True)
        meta["status"] = diagnose(log_text)
        return QcResult(seed, None, meta)
    (work / "cntqc.log").write_text(log_text)
    write_atomic(work / "qc.json", json.dumps(meta, indent=1) + "\n")
    if final.exists():
        shutil.rmtree(final)
    os.replace(work, final)
    return QcResult(seed, final, meta, BM.read_csv_rows(final / "steps.csv"))


def qc_run_curve(r: QcResult) -> VM.Run:
    return VM.Run.of([float(x["load"]) for x in r.rows], [float(x["energy_ev"]) for x in r.rows],
                     [BM._bool(x["converged"]) for x in r.rows])


# ---- outputs


def _f(x) -> str:
    if x is None:
        return ""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        return repr(x)
    return str(x)


def curves_csv(lmp: dict[str, dict[int, VM.Run]], qc: dict[str, dict[int, VM.Run]]) -> str:
    lines = ["model,case,seed,step,strain,energy_ev,converged"]
    for model, runs in (("lammps", lmp), ("qc", qc)):
        for case, by_seed in runs.items():
            for seed, r in sorted(by_seed.items()):
                for step, (s, e, c) in enumerate(zip(r.strain, r.energy_ev, r.converged)):
                    lines.append(",".join([model, case, str(seed), str(step), _f(float(s)),
                                           _f(float(e)), _f(bool(c))]))
    return "\n".join(lines) + "\n"


def ensemble_csv(ens: dict[tuple[str, str], dict]) -> str:
    lines = ["model,case,strain,seeds_converged,energy_mean_ev,energy_min_ev,energy_max_ev,"
             "energy_std_ev"]
    for (model, case), e in ens.items():
        for k in range(len(e["strain"])):
            lines.append(",".join([model, case, _f(float(e["strain"][k])), str(int(e["n"][k])),
                                   _f(float(e["mean"][k])), _f(float(e["min"][k])),
                                   _f(float(e["max"][k])), _f(float(e["std"][k]))]))
    return "\n".join(lines) + "\n"


COLOURS = {"nonbridged": "tab:blue", "sp3": "tab:red", "sp3_calibrated": "tab:red",
           "sp3_paper": "tab:orange", "sp3_plain": "tab:purple", "sp3_sites": "tab:brown"}


def plot(path: Path, ens: dict[tuple[str, str], dict], seeds: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.2), dpi=130)
    for (model, case), e in ens.items():
        if not len(e["strain"]):
            continue
        col = COLOURS.get(case, "tab:gray")
        x = 100.0 * e["strain"]
        ls, marker = ("-", None) if model == "lammps" else ("--", "o")
        n = len(seeds.get((model, case), []))
        ax.plot(x, EV_TO_AJ * e["mean"], ls=ls, color=col, lw=1.6, marker=marker, ms=2.5,
                label=f"{'atomistic (LAMMPS)' if model == 'lammps' else 'multiscale (QC)'}, "
                f"{case.replace('_', ' ')} ({n} seeds)")
        ax.fill_between(x, EV_TO_AJ * e["min"], EV_TO_AJ * e["max"], color=col,
                        alpha=0.18 if model == "lammps" else 0.08,
                        hatch=None if model == "lammps" else "///", lw=0)
    ax.set_xlabel("strain (%)")
    ax.set_ylabel("deformation energy (aJ)")
    ax.set_title("Fig. 4: 6 nm (5,5)/(10,10) DWCNT under compression\n"
                 "ensemble means, bands: min-max over seeds", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    BM.savefig_atomic(fig, path)
    plt.close(fig)


# ---- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--cases", nargs="+", choices=[c.name for c in COMPARISONS],
                    default=[c.name for c in COMPARISONS])
    ap.add_argument("--jobs", default="auto", help="LAMMPS runs side by side: 1, 2 or auto "
                    "(2 only when other processes keep less than 0.3 cores busy)")
    ap.add_argument("--threads", type=int, default=1, help="cntqc threads (1: the same one core "
                    "as each LAMMPS run)")
    ap.add_argument("--no-lammps", action="store_true", help="use cached LAMMPS runs only")
    ap.add_argument("--no-qc", action="store_true", help="use cached QC runs only")
    ap.add_argument("--force-lammps", action="store_true")
    ap.add_argument("--force-qc", action="store_true")
    ap.add_argument("--no-calibrate", action="store_true",
                    help="never refit a stale bridge_params.json")
    ap.add_argument("--cntqc", help="the cntqc binary (default: the release build)")
    ap.add_argument("--out", type=Path, default=REPO / "validation" / "fig4")
    a = ap.parse_args(argv)

    comps = [c for c in COMPARISONS if c.name in a.cases]
    seeds = sorted(set(a.seeds))
    if any(k < 1 for k in seeds):
        raise SystemExit("error: seeds must be >= 1")
    try:
        binary = find_cntqc(a.cntqc)
        bin_sha = sha256_file(binary)
    except SystemExit as e:
        if not a.no_qc:
            raise
        log(str(e))
        binary, bin_sha = None, ""
    if a.jobs == "auto":
        fc = foreign_cores()
        jobs = 2 if fc is not None and fc < 0.3 else 1
        log(f"other processes keep {fc if fc is None else round(fc, 2)} cores busy: "
            f"{jobs} LAMMPS job(s) at a time")
    else:
        jobs = int(a.jobs)
    bridge_types = sorted({c.bridge_type for c in comps if c.bridge_type})
    stale = ensure_calibrated(binary, bridge_types, jobs, not a.no_calibrate) \
        if bridge_types else []

    lmp_cases = sorted({c.lammps_case for c in comps})
    lmp_runs = run_lammps(lmp_cases, seeds, jobs, a.force_lammps, a.no_lammps)
    qc_runs: dict[str, dict[int, QcResult]] = {}
    qc_status: dict[str, list[str]] = {}
    # Independent QC runs side by side, as many as LAMMPS jobs, each on a.threads threads.
    qc_jobs = {}
    with cf.ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        for c in comps:
            if binary is not None:
                for k in seeds:
                    qc_jobs[(c.name, k)] = pool.submit(run_qc, c.scene, k, binary, bin_sha,
                                                       a.threads, a.force_qc, a.no_qc)
        qc_done = {key: f.result() for key, f in qc_jobs.items()}
    for c in comps:
        qc_runs[c.name], qc_status[c.name] = {}, []
        if binary is None:
            qc_status[c.name].append("no cntqc binary")
            continue
        for k in seeds:
            r = qc_done[(c.name, k)]
            if r.ok:
                qc_runs[c.name][k] = r
                log(f"QC {c.name} seed {k}: {r.meta['wall_s']:.1f} s"
                    f"{'' if r.meta.get('complete') else ' (INCOMPLETE)'}")
            else:
                msg = r.meta.get("status", "failed")
                qc_status[c.name].append(f"seed {k}: {msg}")
                log(f"QC {c.name} seed {k}: {msg}")
                if "does not know the scene field" in msg or "cannot run scenes" in msg:
                    break  # the same for every seed

    lmp_curves = {c: {k: lammps_run_curve(r) for k, r in by.items()} for c, by in
                  lmp_runs.items()}
    qc_curves = {n: {k: qc_run_curve(r) for k, r in by.items()} for n, by in qc_runs.items()}
    ens = {}
    for c, by in lmp_curves.items():
        ens[("lammps", c)] = VM.ensemble(list(by.values()))
    for n, by in qc_curves.items():
        ens[("qc", n)] = VM.ensemble(list(by.values()))

    metrics, failures, missing = {}, [], []
    for c in comps:
        lc, qcc = lmp_curves.get(c.lammps_case, {}), qc_curves.get(c.name, {})
        m = {"lammps_case": c.lammps_case, "qc_scene": c.scene, "gate": c.gate,
             "seeds_lammps": sorted(lc), "seeds_qc": sorted(qcc),
             "lammps_wall_s": _mean([r.run["wall_s"]["total"]
                                     for r in lmp_runs.get(c.lammps_case, {}).values()]),
             "qc_wall_s": _mean([r.meta["wall_s"] for r in qc_runs.get(c.name, {}).values()]),
             "lammps_wall_s_per_seed": {str(k): r.run["wall_s"]["total"] for k, r in
                                        sorted(lmp_runs.get(c.lammps_case, {}).items())},
             "qc_wall_s_per_seed": {str(k): r.meta["wall_s"] for k, r in
                                    sorted(qc_runs.get(c.name, {}).items())},
             "qc_status": qc_status.get(c.name, [])}
        if lc and qcc:
            m.update(VM.case_metrics(lc, qcc))
            m["acceptance_failures"] = VM.acceptance(m)
            m["passes"] = not m["acceptance_failures"]
            if c.gate and not m["passes"]:
                failures += [f"{c.name}: {w}" for w in m["acceptance_failures"]]
        else:
            m["passes"] = None
            m["missing"] = ("no LAMMPS runs" if not lc else "") + (" no QC runs" if not qcc
                                                                   else "")
            if c.gate:
                missing.append(f"{c.name}: {m['missing'].strip()}"
                               + (f" ({qc_status[c.name][0]})" if qc_status.get(c.name) else ""))
        metrics[c.name] = m

    out = a.out
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "curves.csv", curves_csv(lmp_curves, qc_curves))
    write_atomic(out / "ensemble.csv", ensemble_csv(ens))
    doc = {
        "schema": SCHEMA,
        "date": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
        "command": "python validation/run_validate.py " + " ".join(
            argv if argv is not None else sys.argv[1:]),
        "seeds": seeds,
        "cntqc_binary": str(binary) if binary else None,
        "cntqc_binary_sha256": bin_sha or None,
        "qc_threads": a.threads,
        "lammps_jobs": jobs,
        "bridge_params_stale_before_run": stale,
        "limits": {"max_rms_rel_error_prebuckling": VM.MAX_RMS_REL_PRE,
                   "max_buckling_strain_difference": VM.MAX_BUCKLING_STRAIN_DIFF,
                   "gated": [c.name for c in comps if c.gate]},
        "lammps": {"nudge_a": F4.NUDGE_A, "rho": F4.DEFAULT_RHO, "nprocs": 1,
                   "runs": {c: {str(k): str(r.dir) for k, r in sorted(by.items())}
                            for c, by in lmp_runs.items()},
                   "placement": {c: next(iter(by.values())).run.get("fig4", {}).get("placement")
                                 for c, by in lmp_runs.items() if by}},
        "qc": {n: {str(k): str(r.dir) for k, r in sorted(by.items())}
               for n, by in qc_runs.items()},
        "cases": metrics,
        "failures": failures,
        "missing": missing,
        "definitions": {
            "buckling_strain": f"per seed: the first converged point s_m whose incremental "
            f"stiffness k_m = (g_m - g_(m-1)) / ((s_(m+1) - s_(m-1)) / 2) (g: secant force of "
            f"each increment, (E_(m+1) - E_m) / (s_(m+1) - s_m)) is below "
            f"{1 - VM.DROP_FRACTION:g} x k_(m-1) > 0; per model: the median over seeds (a seed "
            "that never buckles counts as +inf); the same detector for LAMMPS and QC",
            "rms_rel_error_prebuckling": "RMS of (E_qc - E_lammps) / E_lammps of the ensemble "
            "means over the common converged strains 0 < s <= min(buckling strains)",
            "max_rel_error_post": "max |E_qc - E_lammps| / |E_lammps| of the ensemble means over "
            "the common strains above max(buckling strains); spread_rel_*: (max - min) / |mean| "
            "over the seeds at that strain",
            "energy_ev": "relative to the relaxed clamped state (strain 0)",
            "lammps_wall_s": "mean over seeds of the whole LAMMPS run (free relaxation included, "
            "np 1, from run.json: the timing of the run that made the cache entry)",
            "qc_wall_s": "mean over seeds of the whole `cntqc run` process",
        },
    }
    write_atomic(out / "metrics.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    try:
        plot(out / "fig4.png", ens, {("lammps", c): sorted(by) for c, by in lmp_curves.items()}
             | {("qc", n): sorted(by) for n, by in qc_curves.items()})
    except ImportError:
        log("matplotlib missing: no fig4.png")
    for c in comps:
        m = metrics[c.name]
        if m.get("passes") is None:
            log(f"{c.name}: not evaluated ({m['missing'].strip()})")
            continue
        log(f"{c.name}: buckling LAMMPS {m['buckling_strain_lammps']} QC "
            f"{m['buckling_strain_qc']}, pre-buckling RMS {_pct(m['rms_rel_error_prebuckling'])}, "
            f"post max {_pct(m['max_rel_error_post'])}: "
            f"{'pass' if m['passes'] else 'FAIL'}{'' if c.gate else ' (not gated)'}")
    log(f"wrote {out}/curves.csv, ensemble.csv, metrics.json, fig4.png")
    for f in failures:
        print(f"FAIL {f}", file=sys.stderr)
    for mi in missing:
        print(f"NOT EVALUATED {mi}", file=sys.stderr)
    return 1 if failures else (2 if missing else 0)


def _mean(v):
    v = [x for x in v if x is not None]
    return sum(v) / len(v) if v else None


def _pct(x):
    return "n/a" if x is None else f"{x:.2%}"


if __name__ == "__main__":
    sys.exit(main())
