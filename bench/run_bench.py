#!/usr/bin/env python3
"""`make bench`: run time against error of the quasi-continuum (QC) solver, on the Fig. 4 DWCNT
and on a 6 nm piece of the 10-wall MWCNT, against a refined QC reference and against LAMMPS on
the same cores.

    python bench/run_bench.py [--quick] [--only NAME ...] [--force] [--force-lammps]
                              [--threads 2] [--settings bench/settings.json] [--out bench]

The settings (scene variants) are in bench/settings.json. For each enabled setting and seed it
runs `cntqc run SCENE --out DIR --force --quiet` (DIR = $CNTQC_CACHE/bench/qc/<name>/seed<k>),
timing the whole process (free relaxation included) and its peak memory, and for each tube the
LAMMPS reference (`cntqc_calib.bench_lammps`, MPI on as many processes as cntqc has threads).
Both are cached: QC by the scene, the binary's sha256 and the thread count; LAMMPS by its input
hash. The report always covers every enabled setting whose run for the current binary is in the
cache, so `--only NAME` adds one setting to what is known. Outputs (in --out): results.csv (one
row per setting and seed), summary.json, pareto.png. Definitions: bench/README.md and
calibration/cntqc_calib/bench_metrics.py.
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "calibration"))

from cntqc_calib import bench_lammps as BL  # noqa: E402
from cntqc_calib import bench_metrics as M  # noqa: E402

SCHEMA = "cntqc.bench.v1"


def log(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def cache_root() -> Path:
    return Path(os.environ.get("CNTQC_CACHE", Path.home() / ".cache" / "cntqc"))


def find_cntqc(explicit: str | None) -> Path:
    cands = [explicit, os.environ.get("CNTQC_BIN")]
    target = os.environ.get("CARGO_TARGET_DIR")
    if target:
        cands.append(str(Path(target) / "release" / "cntqc"))
    cands.append(str(cache_root() / "target" / "release" / "cntqc"))
    for c in cands:
        if c and Path(c).is_file() and os.access(c, os.X_OK):
            return Path(c)
    raise SystemExit("error: the cntqc binary was not found (--cntqc, $CNTQC_BIN, "
                     "$CARGO_TARGET_DIR/release/cntqc, $CNTQC_CACHE/target/release/cntqc). "
                     "Fix: `make build`")


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _stat(path: Path) -> tuple:
    st = os.stat(path)
    return (st.st_ino, st.st_size, st.st_mtime_ns)


def write_atomic(path: Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


# ---- settings


@dataclass
class Setting:
    name: str
    tube: str
    override: dict
    seeds: list[int]
    enabled: bool = True
    quick: bool = False


@dataclass
class Config:
    path: Path
    max_err: float
    common_override: dict
    tubes: dict
    quick_override: dict
    settings: list[Setting]
    scene_runs: list[dict] = field(default_factory=list)

    def by_name(self, name: str) -> Setting:
        for s in self.settings:
            if s.name == name:
                return s
        raise SystemExit(f"error: no setting named {name!r} in {self.path}; known: "
                         + ", ".join(s.name for s in self.settings))


def load_config(path: Path) -> Config:
    raw = json.loads(Path(path).read_text())
    seeds = raw.get("default_seeds", [1])
    tubes = raw["tubes"]
    out, names = [], set()
    for k, s in enumerate(raw["settings"]):
        where = f"{path}: settings[{k}]"
        for key in ("name", "tube"):
            if key not in s:
                raise SystemExit(f"error: {where} lacks `{key}`")
        if s["name"] in names:
            raise SystemExit(f"error: {where}: duplicate name {s['name']!r}")
        if s["tube"] not in tubes:
            raise SystemExit(f"error: {where}: unknown tube {s['tube']!r} (tubes: "
                             f"{', '.join(tubes)})")
        if not all(c.isalnum() or c in "_-." for c in s["name"]):
            raise SystemExit(f"error: {where}: name {s['name']!r}: use letters, digits, _-. only")
        names.add(s["name"])
        out.append(Setting(s["name"], s["tube"], s.get("override", {}),
                           list(s.get("seeds", seeds)), s.get("enabled", True),
                           s.get("quick", False)))
    for t, spec in tubes.items():
        ref = spec.get("reference")
        if ref and ref not in names:
            raise SystemExit(f"error: {path}: tube {t}: reference {ref!r} is not a setting")
    scene_runs = []
    for k, r in enumerate(raw.get("scene_runs", [])):
        where = f"{path}: scene_runs[{k}]"
        for key in ("name", "scene", "budget_s", "min_load"):
            if key not in r:
                raise SystemExit(f"error: {where} lacks `{key}`")
        if not (REPO / r["scene"]).is_file():
            raise SystemExit(f"error: {where}: no scene file {r['scene']}")
        scene_runs.append(r)
    return Config(Path(path), float(raw.get("max_err_pre_rel", 0.01)),
                  raw.get("common_override", {}), tubes,
                  raw.get("quick", {}).get("override", {}), out, scene_runs)


def scene_for(cfg: Config, s: Setting, seed: int, quick: bool) -> dict:
    base = json.loads((REPO / cfg.tubes[s.tube]["base_scene"]).read_text())
    scene = M.deep_merge(base, s.override)
    scene = M.deep_merge(scene, cfg.common_override)
    if quick:
        scene = M.deep_merge(scene, cfg.quick_override)
    imp = scene.get("imperfection") or {"amplitude_a": 0.002}
    scene["imperfection"] = {**imp, "seed": int(seed)}
    scene["name"] = f"{s.name}-seed{seed}"
    return scene


def lammps_path(cfg: Config, tube: str, quick: bool) -> tuple[int, float]:
    t = cfg.tubes[tube]
    base = json.loads((REPO / t["base_scene"]).read_text())
    loading = M.deep_merge(base["loading"], cfg.quick_override.get("loading", {})) if quick \
        else {"steps": t.get("lammps_steps", base["loading"]["steps"]),
              "max_strain": t.get("lammps_max_strain", base["loading"]["max_strain"])}
    return int(loading["steps"]), float(loading["max_strain"])


# ---- QC runs


@dataclass
class QcRun:
    setting: str
    tube: str
    seed: int
    dir: Path
    meta: dict  # bench.json
    rows: list[dict] = field(default_factory=list)  # steps.csv
    provenance: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return bool(self.rows)

    @property
    def curve(self) -> M.Curve:
        return M.qc_curve(self.rows)


def qc_dir(root: Path, name: str, seed: int) -> Path:
    return root / name / f"seed{seed}"


def load_qc(root: Path, s: Setting, seed: int, key: str) -> QcRun | None:
    d = qc_dir(root, s.name, seed)
    meta_file = d / "bench.json"
    if not meta_file.is_file():
        return None
    try:
        meta = json.loads(meta_file.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if meta.get("key") != key:
        return None
    return _read_qc(s, seed, d, meta)


def _read_qc(s: Setting, seed: int, d: Path, meta: dict) -> QcRun:
    run = QcRun(s.name, s.tube, seed, d, meta)
    if (d / "steps.csv").is_file() and meta.get("output_ok"):
        run.rows = M.read_csv_rows(d / "steps.csv")
        run.provenance = json.loads((d / "provenance.json").read_text())
    return run


def run_qc(root: Path, s: Setting, seed: int, scene: dict, binary: Path, bin_sha: str,
           threads: int, key: str) -> QcRun:
    d = qc_dir(root, s.name, seed)
    scene_file = d.parent / f"seed{seed}.scene.json"
    scene_text = json.dumps(scene, indent=1) + "\n"
    write_atomic(scene_file, scene_text)
    # an older output of the same scene (another binary) must not pass for this run's
    shutil.rmtree(d, ignore_errors=True)
    st0 = _stat(binary)
    env = dict(os.environ)
    env["RAYON_NUM_THREADS"] = str(threads)
    env.setdefault("CNTQC_CACHE", str(cache_root()))
    env.setdefault("CNTQC_VENV", str(cache_root() / "venv"))
    cmd = [str(binary), "run", str(scene_file), "--out", str(d), "--force", "--quiet"]
    log_file = d.parent / f"seed{seed}.log"
    load0 = os.getloadavg()[0]
    date = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    busy0 = BL.machine_busy_s()
    t0 = time.monotonic()
    with open(log_file, "w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env, cwd=REPO)
        _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - t0
    busy1 = BL.machine_busy_s()
    proc.returncode = rc = os.waitstatus_to_exitcode(status)
    prov_file = d / "provenance.json"
    output_ok = False
    complete = False
    if prov_file.is_file():
        prov = json.loads(prov_file.read_text())
        # a run of this very scene file; cntqc exits non-zero when it stops early, and then
        # marks the output incomplete
        output_ok = prov.get("scene_sha256") == hashlib.sha256(scene_text.encode()).hexdigest()
        complete = output_ok and rc == 0 and bool(prov.get("complete"))
        output_ok = output_ok and (rc == 0 or not prov.get("complete"))
    if _stat(binary) != st0:
        log(f"  {binary} changed during the run of {s.name} seed {seed}: not cached")
        output_ok = False
    meta = {
        "schema": "cntqc.bench.qc_run.v1",
        "key": key, "setting": s.name, "tube": s.tube, "seed": seed,
        "wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime,
        "foreign_load_cores": BL.foreign_load(busy0, busy1, usage.ru_utime + usage.ru_stime,
                                              wall),
        "peak_rss_mb": usage.ru_maxrss / 1024.0,
        "returncode": rc, "output_ok": output_ok, "complete": complete,
        "threads": threads, "binary": str(binary), "binary_sha256": bin_sha,
        "command": cmd, "date": date,
        "load_average_1min": {"start": load0, "end": os.getloadavg()[0]},
        "log": str(log_file),
    }
    if output_ok:
        write_atomic(d / "bench.json", json.dumps(meta, indent=1) + "\n")
    else:
        tail = log_file.read_text(errors="replace").strip().splitlines()[-5:]
        log(f"  {s.name} seed {seed}: cntqc failed (rc={rc}) without output:\n    "
            + "\n    ".join(tail))
        if any("built without" in line for line in tail):
            raise SystemExit(f"error: {binary} cannot run scenes: " + " ".join(tail))
    return _read_qc(s, seed, d, meta)


def scene_run(root: Path, spec: dict, binary: Path, bin_sha: str, threads: int,
              force: bool) -> dict:
    """Time a committed scene as a user runs it (`cntqc run SCENE`, its own output settings),
    cached like the settings' runs; what it reached against `min_load` and `budget_s`."""
    scene = json.loads((REPO / spec["scene"]).read_text())
    key = M.qc_cache_key(scene, bin_sha, threads)
    s = Setting(spec["name"], "scene", {}, [1])
    run = None if force else load_qc(root / "scenes", s, 1, key)
    if run is None:
        log(f"scene {spec['scene']}: running (budget {spec['budget_s']} s) ...")
        run = run_qc(root / "scenes", s, 1, scene, binary, bin_sha, threads, key)
    else:
        log(f"scene {spec['scene']}: cached ({run.meta['wall_s']:.1f} s)")
    conv = [r for r in run.rows if str(r.get("converged")).lower() == "true"]
    max_load = max((float(r["load"]) for r in conv), default=None)
    evals = [int(r["evaluations"]) for r in run.rows if int(r.get("step", 0)) > 0]
    wall = run.meta.get("wall_s")
    reached = max_load is not None and max_load >= float(spec["min_load"]) - 1e-12
    return {
        "scene": spec["scene"], "wall_s": wall, "budget_s": spec["budget_s"],
        "min_load": spec["min_load"], "max_load": max_load,
        "complete": bool(run.meta.get("complete")),
        "within_budget": bool(reached and wall is not None and wall <= spec["budget_s"]),
        "evaluations_max_per_step": max(evals, default=None),
        "foreign_load_cores": run.meta.get("foreign_load_cores"),
        "dofs": (run.provenance.get("summary") or {}).get("dofs"),
    }


# ---- analysis


def _num(x):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else x


def qc_stats(run: QcRun) -> dict:
    rows = run.rows
    prov = run.provenance
    summ = prov.get("summary", {}) or {}
    relax = prov.get("relaxation", {}) or {}
    ev = [int(r["evaluations"]) for r in rows] if rows else []
    it = [int(r["iterations"]) for r in rows] if rows else []
    conv = [M._bool(r["converged"]) for r in rows] if rows else []
    loads = [float(r["load"]) for r in rows] if rows else []
    relax_ev = relax.get("evaluations")
    return {
        "complete": bool(run.meta.get("complete")),
        "returncode": run.meta.get("returncode"),
        "wall_s": run.meta.get("wall_s"),
        "cpu_s": run.meta.get("cpu_s"),
        "foreign_load_cores": run.meta.get("foreign_load_cores"),
        "peak_rss_mb": run.meta.get("peak_rss_mb"),
        "threads": prov.get("threads", run.meta.get("threads")),
        "dofs": summ.get("dofs", (prov.get("mesh") or {}).get("dofs")),
        "steps_recorded": len(rows),
        "steps_converged": sum(conv),
        "max_load": max(loads) if loads else None,
        "relax_evaluations": relax_ev,
        "relax_s": summ.get("relax_seconds"),
        "evaluations_total": (sum(ev) + (relax_ev or 0)) if rows else None,
        "evaluations_max_per_step": max(ev) if ev else None,
        "iterations_total": (sum(it) + (relax.get("iterations") or 0)) if rows else None,
        "relaxed_length_a": summ.get("relaxed_length_a"),
        "buckling_strain_cntqc": summ.get("buckling_load"),
    }


def analyse(cfg: Config, runs: dict[tuple[str, int], QcRun], lammps: dict[str, dict],
            settings: list[Setting]) -> tuple[list[dict], list[dict], dict]:
    """Rows (setting x seed), per-setting aggregates, per-tube summaries."""
    rows, aggs, tubes = [], [], {}
    for tube, spec in cfg.tubes.items():
        ref_name = spec.get("reference")
        ref_runs = {seed: r for (n, seed), r in runs.items() if n == ref_name and r.ok}
        lmp = lammps.get(tube)
        lmp_curve = lmp["curve"] if lmp else None
        lmp_buck = M.buckling_strain(lmp_curve) if lmp_curve is not None else None
        lmp_wall = lmp["run"]["wall_s"]["total"] if lmp else None
        # the pre-buckling part of the path: up to the LAMMPS buckling strain (all of it if
        # LAMMPS does not buckle)
        s_pre = lmp_buck if lmp_buck is not None else (lmp_curve.max_strain if lmp else None)
        lmp_wall_pre = lammps_wall_to(lmp, s_pre)
        for s in [x for x in settings if x.tube == tube]:
            mine = [runs[(s.name, k)] for k in s.seeds if (s.name, k) in runs]
            if not mine:
                continue
            good = [r for r in mine if r.ok]
            # post-buckling: the last strain all seeds of this setting and of the reference reached
            post_curves = [r.curve for r in good] + [r.curve for r in ref_runs.values()]
            post_strain = M.last_common_strain(post_curves) if good else None
            ref_post = M.spread([M.energy_at(r.curve, post_strain)
                                 for r in ref_runs.values()]) if post_strain else M.spread([])
            mine_post = M.spread([M.energy_at(r.curve, post_strain)
                                  for r in good]) if post_strain else M.spread([])
            lmp_post = M.energy_at(lmp_curve, post_strain) if (lmp_curve is not None
                                                               and post_strain) else None
            srows = []
            for r in mine:
                st = qc_stats(r)
                row = {"setting": s.name, "tube": tube, "seed": r.seed,
                       "is_reference": s.name == ref_name, **st}
                if r.ok:
                    c = r.curve
                    ref = ref_runs.get(r.seed) or (next(iter(ref_runs.values()))
                                                   if ref_runs else None)
                    ref_curve = ref.curve if ref else None
                    ref_buck = M.buckling_strain(ref_curve) if ref_curve is not None else None
                    own_buck = M.buckling(c)
                    e_ref = M.err_pre_rel(c, ref_curve, ref_buck) if ref_curve is not None \
                        else {"err": None, "points": 0, "window_end": None, "max_pointwise": None}
                    if lmp_curve is not None:
                        e_lmp = M.err_pre_rel(c, lmp_curve, lmp_buck)
                        ends = [x for x in (lmp_buck, own_buck and own_buck["strain"])
                                if x is not None]
                        e_lmp_c = M.err_pre_rel(c, lmp_curve, min(ends) if ends else None)
                    else:
                        e_lmp = e_lmp_c = {"err": None, "points": 0, "window_end": None}
                    row.update({
                        "err_pre_rel": e_ref["err"],
                        "err_pre_max_pointwise": e_ref["max_pointwise"],
                        "err_pre_points": e_ref["points"],
                        "err_pre_window_end_strain": e_ref["window_end"],
                        "err_pre_rel_lammps": e_lmp["err"],
                        "err_pre_lammps_window_end_strain": e_lmp["window_end"],
                        "err_pre_rel_lammps_common": e_lmp_c["err"],
                        "err_pre_lammps_common_window_end_strain": e_lmp_c["window_end"],
                        "initial_stiffness_ev_per_a": M.initial_stiffness(c),
                        "buckling_strain": own_buck and own_buck["strain"],
                        "buckling_kind": own_buck and own_buck["kind"],
                        "buckling_strain_ref": ref_buck,
                        "buckling_strain_lammps": lmp_buck,
                        "post_strain": post_strain,
                        "post_energy_ev": M.energy_at(c, post_strain) if post_strain else None,
                    })
                row.update({
                    "post_energy_setting_mean_ev": mine_post["mean"],
                    "post_energy_setting_std_ev": mine_post["std"],
                    "post_energy_ref_mean_ev": ref_post["mean"],
                    "post_energy_ref_std_ev": ref_post["std"],
                    "post_energy_ref_min_ev": ref_post["min"],
                    "post_energy_ref_max_ev": ref_post["max"],
                    "post_energy_ref_seeds": ref_post["n"],
                    "post_energy_lammps_ev": lmp_post,
                    "lammps_wall_s": lmp_wall,
                    "speedup_vs_lammps": (lmp_wall / st["wall_s"]) if (lmp_wall and st["wall_s"])
                    else None,
                    "wall_s_pre_buckling": qc_wall_to(r, s_pre),
                    "lammps_wall_s_pre_buckling": lmp_wall_pre,
                })
                row["speedup_pre_buckling"] = (
                    lmp_wall_pre / row["wall_s_pre_buckling"]
                    if (lmp_wall_pre and row["wall_s_pre_buckling"]) else None)
                srows.append(row)
            rows += srows
            ok_rows = [x for x in srows if x.get("err_pre_rel") is not None or x["is_reference"]]
            walls = [x["wall_s"] for x in srows if x["wall_s"] is not None]
            errs = [x.get("err_pre_rel") for x in srows if x.get("err_pre_rel") is not None]
            errs_pw = [x.get("err_pre_max_pointwise") for x in srows
                       if x.get("err_pre_max_pointwise") is not None]
            errs_l = [x.get("err_pre_rel_lammps") for x in srows
                      if x.get("err_pre_rel_lammps") is not None]
            bucks = [x.get("buckling_strain") for x in srows if x.get("buckling_strain")]
            agg = {
                "setting": s.name, "tube": tube, "override": s.override, "seeds": s.seeds,
                "seeds_run": [x["seed"] for x in srows],
                "is_reference": s.name == ref_name,
                "complete": all(x["complete"] for x in srows) and len(srows) == len(s.seeds),
                "wall_s": sum(walls) / len(walls) if walls else None,
                "wall_s_min": min(walls) if walls else None,
                "wall_s_max": max(walls) if walls else None,
                "peak_rss_mb": max((x["peak_rss_mb"] or 0) for x in srows),
                "dofs": srows[0]["dofs"],
                "evaluations_total_mean": _mean([x["evaluations_total"] for x in srows]),
                "evaluations_max_per_step": max((x["evaluations_max_per_step"] or 0)
                                                for x in srows),
                "err_pre_rel": max(errs) if errs else None,
                "err_pre_max_pointwise": max(errs_pw) if errs_pw else None,
                "err_pre_rel_lammps": max(errs_l) if errs_l else None,
                "buckling_strain_mean": _mean(bucks),
                "buckling_strain_min": min(bucks) if bucks else None,
                "buckling_strain_max": max(bucks) if bucks else None,
                "post_strain": post_strain,
                "post_energy_ev": mine_post,
                "post_energy_ref_ev": ref_post,
                "post_energy_lammps_ev": lmp_post,
                "post_mean_within_ref_range": (ref_post["n"] > 0 and mine_post["n"] > 0
                                               and ref_post["min"] <= mine_post["mean"]
                                               <= ref_post["max"]),
                "post_mean_rel_diff_to_ref": ((mine_post["mean"] - ref_post["mean"])
                                              / abs(ref_post["mean"])
                                              if ref_post["n"] and mine_post["n"]
                                              and ref_post["mean"] else None),
                "speedup_vs_lammps": (lmp_wall / (sum(walls) / len(walls)))
                if (lmp_wall and walls) else None,
                "speedup_pre_buckling": _mean([x.get("speedup_pre_buckling") for x in srows]),
                "eligible": not (s.name == ref_name) and bool(ok_rows)
                and all(x["complete"] for x in srows) and len(srows) == len(s.seeds),
            }
            aggs.append(agg)
        tube_aggs = [a for a in aggs if a["tube"] == tube]
        # at most max_err both as the RMS err_pre_rel and pointwise at every step
        pointwise_ok = [a for a in tube_aggs if a.get("err_pre_max_pointwise") is not None
                        and a["err_pre_max_pointwise"] <= cfg.max_err]
        chosen = M.choose_fastest(pointwise_ok, cfg.max_err)
        tubes[tube] = {
            "reference_setting": ref_name,
            "reference_available": bool(ref_runs),
            "reference_seeds": sorted(ref_runs),
            "reference_buckling_strains": {str(k): M.buckling_strain(r.curve)
                                           for k, r in sorted(ref_runs.items())},
            "lammps": _lammps_summary(lmp, lmp_buck) if lmp else None,
            "chosen_setting": chosen["setting"] if chosen else None,
            "chosen_rule": f"fastest (mean wall_s over seeds) complete setting other than the "
            f"reference with err_pre_rel and err_pre_max_pointwise (max over seeds) <= "
            f"{cfg.max_err}",
            "qc_wall_s": chosen["wall_s"] if chosen else None,
            "qc_rel_error": chosen["err_pre_rel"] if chosen else None,
            "qc_rel_error_pointwise": chosen["err_pre_max_pointwise"] if chosen else None,
            "qc_rel_error_lammps": chosen["err_pre_rel_lammps"] if chosen else None,
            "speedup": (lmp_wall / chosen["wall_s"]) if (chosen and lmp_wall) else None,
            "speedup_pre_buckling": chosen["speedup_pre_buckling"] if chosen else None,
            "lammps_wall_s_pre_buckling": lmp_wall_pre,
            "settings_missing": [s.name for s in settings if s.tube == tube
                                 and not any(a["setting"] == s.name for a in tube_aggs)],
        }
        if chosen is None:
            tubes[tube]["why_no_choice"] = (
                "no reference results" if not ref_runs else
                f"no complete non-reference setting reached err_pre_rel and "
                f"err_pre_max_pointwise <= {cfg.max_err}")
    return rows, aggs, tubes


def qc_wall_to(run: QcRun, strain: float | None) -> float | None:
    """cntqc's own time to the last step with load <= strain: the free relaxation
    (summary.relax_seconds) plus the steps' wall_time_s."""
    if strain is None or not run.rows:
        return None
    relax = (run.provenance.get("summary") or {}).get("relax_seconds")
    if relax is None or "wall_time_s" not in run.rows[0]:
        return None
    return relax + sum(float(r["wall_time_s"]) for r in run.rows
                       if float(r["load"]) <= strain + M.STRAIN_TOL)


def lammps_wall_to(lmp: dict, strain: float | None) -> float | None:
    """LAMMPS time to the last step with strain <= strain (free relaxation included)."""
    if strain is None or not lmp:
        return None
    rows = M.read_csv_rows(Path(lmp["dir"]) / "curve.csv")
    return lmp["run"]["wall_s"]["free_relaxation"] + sum(
        float(r["wall_s"]) for r in rows if float(r["strain"]) <= strain + M.STRAIN_TOL)


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return sum(xs) / len(xs) if xs else None


def _lammps_summary(lmp: dict, buck) -> dict:
    run = lmp["run"]
    return {"dir": str(lmp["dir"]), "atoms": run["atoms"], "nprocs": run["nprocs"],
            "length_a": run["length_a"], "wall_s": run["wall_s"], "cpu_s": run.get("cpu_s"),
            "steps": run["protocol"]["steps"], "max_strain": run["protocol"]["max_strain"],
            "steps_unconverged": run["steps_unconverged"], "buckling_strain": buck,
            "minimiser": run["minimiser"], "lammps_version": run["lammps_version"],
            "input_hash": run["input_hash"], "date": run["date"],
            "load_average_1min": run.get("load_average_1min"),
            "foreign_load_cores": run.get("foreign_load_cores")}


# ---- outputs

ROW_COLUMNS = [
    "setting", "tube", "seed", "is_reference", "complete", "returncode", "threads", "dofs",
    "wall_s", "cpu_s", "foreign_load_cores", "peak_rss_mb", "relax_s", "relax_evaluations", "evaluations_total",
    "evaluations_max_per_step", "iterations_total", "steps_recorded", "steps_converged",
    "max_load", "err_pre_rel", "err_pre_max_pointwise", "err_pre_points",
    "err_pre_window_end_strain",
    "err_pre_rel_lammps", "err_pre_lammps_window_end_strain", "err_pre_rel_lammps_common",
    "err_pre_lammps_common_window_end_strain", "initial_stiffness_ev_per_a", "buckling_strain",
    "buckling_kind", "buckling_strain_cntqc", "buckling_strain_ref", "buckling_strain_lammps",
    "post_strain", "post_energy_ev", "post_energy_setting_mean_ev", "post_energy_setting_std_ev",
    "post_energy_ref_mean_ev", "post_energy_ref_std_ev", "post_energy_ref_min_ev",
    "post_energy_ref_max_ev", "post_energy_ref_seeds", "post_energy_lammps_ev",
    "relaxed_length_a", "lammps_wall_s", "speedup_vs_lammps", "wall_s_pre_buckling",
    "lammps_wall_s_pre_buckling", "speedup_pre_buckling",
]


def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


def write_results(path: Path, rows: list[dict]) -> None:
    lines = [",".join(ROW_COLUMNS)]
    for r in rows:
        lines.append(",".join(_fmt(r.get(c)) for c in ROW_COLUMNS))
    write_atomic(path, "\n".join(lines) + "\n")


def write_pareto(path: Path, aggs: list[dict], tubes: dict, max_err: float) -> None:
    """Two panels over the same wall-time axis: err_pre_rel against the QC reference (left) and
    against LAMMPS (right); one marker per setting, LAMMPS time as a vertical line per tube."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log("matplotlib missing: no pareto.png (it is pinned in calibration/requirements.txt)")
        return
    floor = 1e-5
    colours = {"dwcnt": "tab:blue", "mwcnt10": "tab:red"}
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5), dpi=120, sharex=True)
    panels = [("err_pre_rel", "against the refined QC reference"),
              ("err_pre_rel_lammps", "against LAMMPS (window: LAMMPS buckling strain)")]
    for ax, (key, what) in zip(axes, panels):
        missing = False
        for tube, info in tubes.items():
            col = colours.get(tube, "tab:gray")
            pts = [a for a in aggs if a["tube"] == tube and a["wall_s"]]
            for a in pts:
                err, ref = a[key], a["is_reference"] and key == "err_pre_rel"
                none = err is None
                missing |= none and not ref
                y = floor if (ref or none or err < floor) else err
                marker = "*" if ref else ("s" if none else ("o" if a["complete"] else "x"))
                ax.scatter(a["wall_s"], y, s=70 if ref else 30, zorder=3, marker=marker,
                           color="none" if none and not ref else col,
                           edgecolors=col)
                tag = " (ref)" if ref else (" (no error)" if none else "")
                ax.annotate(a["setting"].removeprefix(tube + "_") + tag, (a["wall_s"], y),
                            fontsize=6, xytext=(3, 3), textcoords="offset points", color=col)
            lmp = info.get("lammps")
            if lmp:
                x = lmp["wall_s"]["total"]
                ax.axvline(x, color=col, ls="--", lw=1)
                ax.annotate(f"LAMMPS {tube} ({lmp['atoms']} atoms, np {lmp['nprocs']}): {x:.0f} s",
                            (x, 0.5), xycoords=("data", "axes fraction"), rotation=90,
                            fontsize=7, color=col, ha="right", va="center")
            ch = info.get("chosen_setting")
            if ch:
                a = next(x for x in pts if x["setting"] == ch)
                y = max(a[key], floor) if a[key] is not None else floor
                ax.scatter(a["wall_s"], y, s=170, facecolors="none", edgecolors=col, lw=1.5,
                           zorder=4)
                sp = info.get("speedup")
                ax.annotate(f"{ch}\n{a['wall_s']:.1f} s"
                            + (f", {a[key]:.2%}" if a[key] is not None else "")
                            + (f", {sp:.0f}x LAMMPS" if sp else ""), (a["wall_s"], y),
                            fontsize=8, xytext=(8, -24), textcoords="offset points", color=col,
                            weight="bold", arrowprops={"arrowstyle": "-", "color": col})
            if pts:
                ax.scatter([], [], color=col, marker="o", label=tube)
        ax.axhline(max_err, color="k", lw=0.8, ls=":")
        ax.annotate(f"{max_err:.0%}", (0.01, max_err), fontsize=7,
                    xycoords=("axes fraction", "data"), va="bottom")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time of the whole run, free relaxation included (s)")
        ax.set_ylabel(f"{key} (RMS, pre-buckling)")
        ax.set_title(f"{key}: {what}" + (f"\n(reference and settings without an error drawn "
                                          f"at {floor:g})" if missing or key == "err_pre_rel"
                                          else ""), fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="upper right")
    fig.suptitle("cntqc bench: run time against pre-buckling energy error "
                 "(o complete, x incomplete, * reference, open square: no error available)",
                 fontsize=9)
    fig.tight_layout()
    M.savefig_atomic(fig, path)
    plt.close(fig)


# ---- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--settings", type=Path, default=REPO / "bench" / "settings.json")
    ap.add_argument("--out", type=Path, help="results directory (default bench/; with --quick "
                    "$CNTQC_CACHE/bench/quick)")
    ap.add_argument("--quick", action="store_true", help="smoke test: the settings marked "
                    "quick, their first seed, the quick loading")
    ap.add_argument("--only", action="append", metavar="NAME", help="run only this setting "
                    "(repeatable; enabled or not); the report still uses every cached setting")
    ap.add_argument("--tube", action="append", help="run only the settings of this tube")
    ap.add_argument("--force", action="store_true", help="re-run the QC runs even if cached")
    ap.add_argument("--force-lammps", action="store_true", help="re-run LAMMPS (fresh timing)")
    ap.add_argument("--no-lammps", action="store_true", help="no LAMMPS run (use the cache)")
    ap.add_argument("--threads", type=int, default=2, help="cntqc threads = LAMMPS MPI "
                    "processes (2)")
    ap.add_argument("--cntqc", help="the cntqc binary (default: the release build)")
    ap.add_argument("--no-scenes", action="store_true", help="skip the committed-scene "
                    "timings (`scene_runs`; also skipped with --quick, --only and --tube)")
    ap.add_argument("--list", action="store_true", help="list the settings and exit")
    a = ap.parse_args(argv)

    cfg = load_config(a.settings)
    if a.list:
        for s in cfg.settings:
            print(f"{s.name:40s} {s.tube:8s} {'on ' if s.enabled else 'off'} seeds {s.seeds} "
                  f"{json.dumps(s.override)}")
        return 0
    if a.only:
        selected = [cfg.by_name(n) for n in a.only]
    elif a.quick:
        selected = [s for s in cfg.settings if s.quick and s.enabled]
    else:
        selected = [s for s in cfg.settings if s.enabled]
    if a.tube:
        selected = [s for s in selected if s.tube in a.tube]
    if a.quick:
        for s in selected:
            s.seeds = s.seeds[:1]
    out = a.out or (cache_root() / "bench" / "quick" if a.quick else REPO / "bench")
    root = cache_root() / "bench" / ("qc-quick" if a.quick else "qc")
    binary = find_cntqc(a.cntqc)
    bin_sha = sha256_file(binary)
    log(f"cntqc {binary} (sha256 {bin_sha[:12]}), {a.threads} threads; "
        f"{len(selected)} settings to run; results -> {out}")

    # LAMMPS, one run per tube involved (cached by input hash)
    tubes_needed = sorted({s.tube for s in selected})
    lammps = {}
    for tube in cfg.tubes:
        steps, max_strain = lammps_path(cfg, tube, a.quick)
        case = BL.CASES[cfg.tubes[tube]["lammps_case"]]
        spec = cfg.tubes[tube]
        settings = BL.Settings(steps=steps, max_strain=max_strain, nprocs=a.threads,
                               max_iter=int(spec.get("lammps_max_iter", BL.MAX_ITER)),
                               post_drop_max_iter=int(spec.get("lammps_post_drop_max_iter",
                                                               BL.POST_DROP_MAX_ITER)))
        run_it = tube in tubes_needed and not a.no_lammps
        try:
            if run_it:
                t0 = time.monotonic()
                r = BL.run_case(case, settings, force=a.force_lammps)
                log(f"LAMMPS {tube}: {'cached' if r.cached else 'ran'} "
                    f"{r.run['wall_s']['total']:.1f} s on {r.run['nprocs']} processes "
                    f"({r.run['atoms']} atoms) [{time.monotonic() - t0:.1f} s here]")
            else:
                r = _cached_lammps(case, settings)
                if r is None:
                    continue
        except Exception as e:  # noqa: BLE001 - report and go on with the QC side
            log(f"LAMMPS {tube} failed: {e}")
            continue
        fl = r.run.get("foreign_load_cores")
        if fl is None or fl > 0.2:
            log(f"LAMMPS {tube}: timed with {'unknown' if fl is None else f'{fl:.2f}'} cores "
                "busy with other processes: for a clean timing rerun with --force-lammps on "
                "a quiet machine")
        lammps[tube] = {"dir": r.dir, "run": r.run,
                        "curve": M.lammps_curve(M.read_csv_rows(r.dir / "curve.csv"))}

    # QC runs
    runs: dict[tuple[str, int], QcRun] = {}
    todo = [(s, k) for s in selected for k in s.seeds]
    for i, (s, seed) in enumerate(todo, 1):
        scene = scene_for(cfg, s, seed, a.quick)
        key = M.qc_cache_key(scene, bin_sha, a.threads)
        cached = None if a.force else load_qc(root, s, seed, key)
        if cached is not None:
            runs[(s.name, seed)] = cached
            log(f"[{i}/{len(todo)}] {s.name} seed {seed}: cached "
                f"({cached.meta['wall_s']:.1f} s)")
            continue
        log(f"[{i}/{len(todo)}] {s.name} seed {seed}: running ...")
        r = run_qc(root, s, seed, scene, binary, bin_sha, a.threads, key)
        runs[(s.name, seed)] = r
        st = "complete" if r.meta.get("complete") else ("INCOMPLETE" if r.ok else "FAILED")
        fl = r.meta.get("foreign_load_cores")
        log(f"[{i}/{len(todo)}] {s.name} seed {seed}: {r.meta['wall_s']:.1f} s, "
            f"{r.meta['peak_rss_mb']:.0f} MB, {st}"
            + (f" (other processes kept {fl:.1f} cores busy)" if fl and fl > 0.2 else ""))

    # everything else that is cached for this binary (the report covers all enabled settings)
    report = [s for s in cfg.settings if s.enabled or s in selected]
    for s in report:
        for seed in (s.seeds if not a.quick else s.seeds[:1]):
            if (s.name, seed) in runs:
                continue
            if a.quick and not s.quick:
                continue
            key = M.qc_cache_key(scene_for(cfg, s, seed, a.quick), bin_sha, a.threads)
            c = load_qc(root, s, seed, key)
            if c is not None:
                runs[(s.name, seed)] = c

    scenes = {}
    if not (a.quick or a.no_scenes or a.only or a.tube):
        for spec in cfg.scene_runs:
            scenes[spec["name"]] = scene_run(root, spec, binary, bin_sha, a.threads, a.force)
            r = scenes[spec["name"]]
            log(f"scene {spec['scene']}: {r['wall_s']:.1f} s to load {r['max_load']} "
                f"({'within' if r['within_budget'] else 'NOT within'} {r['budget_s']} s to "
                f"{r['min_load']})")

    rows, aggs, tubes = analyse(cfg, runs, lammps, report)
    out.mkdir(parents=True, exist_ok=True)
    write_results(out / "results.csv", rows)
    summary = {
        "schema": SCHEMA,
        "date": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
        "command": "python bench/run_bench.py " + " ".join(argv if argv is not None
                                                          else sys.argv[1:]),
        "quick": a.quick,
        "threads": a.threads,
        "cpus": os.cpu_count(),
        "cntqc_binary": str(binary),
        "cntqc_binary_sha256": bin_sha,
        "max_err_pre_rel": cfg.max_err,
        "qc_vs_lammps_speedup_dwcnt": tubes.get("dwcnt", {}).get("speedup"),
        "qc_vs_lammps_speedup_mwcnt10": tubes.get("mwcnt10", {}).get("speedup"),
        "qc_rel_error": {t: v["qc_rel_error"] for t, v in tubes.items()},
        "qc_rel_error_pointwise": {t: v["qc_rel_error_pointwise"] for t, v in tubes.items()},
        "qc_rel_error_lammps": {t: v["qc_rel_error_lammps"] for t, v in tubes.items()},
        "chosen_setting": {t: v["chosen_setting"] for t, v in tubes.items()},
        "lammps_wall_s": {t: (v["lammps"] or {}).get("wall_s", {}).get("total")
                          for t, v in tubes.items()},
        "qc_wall_s": {t: v["qc_wall_s"] for t, v in tubes.items()},
        "tubes": tubes,
        "settings": aggs,
        "scene_runs": scenes,
        "definitions": {
            "wall_s": "wall clock of the whole `cntqc run` process (free relaxation, loading, "
            "output); per setting the mean over its seeds",
            "err_pre_rel": "RMS over the converged steps with 0 < load <= the reference's "
            "buckling strain of (E - E_ref) / max |E_ref| over those steps, E_ref the refined QC "
            "reference (same seed if run, else its first seed) interpolated in strain (PCHIP); "
            "per setting the max over seeds",
            "err_pre_max_pointwise": "the largest |E - E_ref| / |E_ref| over the same window "
            "(pointwise); per setting the max over seeds",
            "err_pre_rel_lammps": "the same with the LAMMPS curve as E_ref and its buckling "
            "strain as the window end; _common: window end = the smaller of the LAMMPS and the "
            "setting's own buckling strain",
            "buckling_strain": "last converged load before the first increment whose dF/dstrain "
            "is below 50 % of the initial stiffness (least squares over load <= 1 %); a force "
            "drop counts; the same detector for QC and LAMMPS",
            "post_strain": "the largest load that every seed of the setting and of the "
            "reference reached converged; post_energy_* are energies there (mean, min, max, "
            "population std over seeds)",
            "scene_runs": "committed scenes run as a user runs them (`cntqc run SCENE`, "
            "their own output settings): wall_s of the whole process, max_load the last "
            "converged load, within_budget = reached min_load within budget_s",
            "speedup": "LAMMPS wall_s (total, free relaxation included) / QC wall_s",
            "speedup_pre_buckling": "the same up to the LAMMPS buckling strain (the whole path if "
            "LAMMPS does not buckle): LAMMPS free "
            "relaxation + its steps up to that strain, over cntqc's relax_seconds + the "
            "wall_time_s of its steps up to that strain (cntqc's own timers: no process "
            "start-up or output); per setting the mean over seeds. Post-buckling LAMMPS steps "
            "that never reach ftol run into the iteration caps, which dominate its total time",
        },
    }
    write_atomic(out / "summary.json", json.dumps(summary, indent=1, allow_nan=False) + "\n")
    write_pareto(out / "pareto.png", aggs, tubes, cfg.max_err)
    for t, v in tubes.items():
        if v["chosen_setting"]:
            log(f"{t}: {v['chosen_setting']} {v['qc_wall_s']:.1f} s, err_pre_rel "
                f"{v['qc_rel_error']:.3%} (vs LAMMPS {_pct(v['qc_rel_error_lammps'])}), "
                f"speed-up {_x(v['speedup'])} over LAMMPS")
        else:
            log(f"{t}: no setting chosen ({v.get('why_no_choice')})")
    log(f"wrote {out / 'results.csv'}, {out / 'summary.json'}, {out / 'pareto.png'}")
    return 0


def _pct(x):
    return "n/a" if x is None else f"{x:.3%}"


def _x(x):
    return "n/a" if x is None else f"{x:.1f}x"


def _cached_lammps(case, settings) -> "BL.BenchRun | None":
    """The cached LAMMPS run of `case` under `settings`, or None (nothing is run)."""
    root = BL.cache_root() / "bench" / "lammps"
    scratch = root / f".prepare-{os.getpid()}"
    try:
        p = BL.prepare(case, settings, scratch)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    d = root / p.hash
    return BL.read_run(d) if (d / "run.json").is_file() else None


if __name__ == "__main__":
    sys.exit(main())
