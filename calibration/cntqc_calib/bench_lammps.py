"""Atomistic reference of `make bench`: axial compression of an open-ended coaxial tube in
LAMMPS, timed, on N MPI processes (the cores cntqc uses), cached by input hash.

Model (PHYSICS.md section 2): REBO-II with the MTB-G2 cutoff within each wall (CH.rebo derived at
run time from the installed LAMMPS, `potential.py`), the shell solver's tapered Girifalco
Lennard-Jones (8-10 A, `vdw_table.py`, a pair table) between every pair of different walls,
nothing within a wall. Protocol (deck `lammps_inputs/fixture_compression.lmp`, PHYSICS.md
section 7): relax with free ends; hold the atoms within 1.5 A of either end; move the top slab
down in `steps` equal strain increments to `max_strain` (affine first guess of the free atoms),
minimising every step (CG with `min_modify norm max line quadratic`, FIRE if CG stopped
short of ftol). The minimiser settings are those of the atomistic reference, stated in
run.json and never tightened here.

Cases: `dwcnt` ((5,5)/(10,10), 25 armchair periods, about 6 nm, the QC scene
scenes/dwcnt_compression.json) and `mwcnt10` ((5,5)..(50,50), 25 periods, 27,500 atoms, the QC
scene scenes/mwcnt10_piece_compression.json). Each run lives in
`$CNTQC_CACHE/bench/lammps/<hash>/` (hash of deck text, data file, potential and table sha256,
every deck variable, the number of processes and the LAMMPS version) with

- `curve.csv`: step, strain, energy_ev (relative to the clamped relaxed state = the free-ended
  relaxed tube), force_ev_per_a (compressive force on the top slab), converged, iterations,
  then fmax_ev_per_a and wall_s (seconds since the previous record);
- `run.json`: case, walls, atoms, length_a, nprocs, wall_s (free relaxation, loading, total),
  LAMMPS version, minimiser settings, input hash, date, load average, CPU seconds;
- the LAMMPS log, the inputs and the dump (one frame per step).

The run is made in a sibling `<hash>.partial-<pid>` directory and renamed when complete, so a
directory named by its hash is always a finished run. `--force` re-runs (a fresh timing).

    python -m cntqc_calib.bench_lammps dwcnt [--steps 32] [--max-strain 0.08] [--np 2] [--force]
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import hashlib
import io
import json
import os
import resource
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .decks import DECK_DIR, check_variables
from .fixtures.compression import COMPRESSION_DECK, _check_slabs
from .fixtures.lmp import DeckFailed, read_logged_deck
from .fixtures.multiwall import coaxial_tube
from .lammps import find_lmp, first_executable, lammps_info, sha256
from .potential import potential_file
from .vdw_table import TaperedLJ, write_table

#: Relaxed bond length of the flat MTB-G2 (and stock) REBO-II sheet (README: cntqc and LAMMPS
#: agree to 1e-14). The tube is built at this bond length and then relaxed with free ends, so
#: the value only sets the starting point.
A0_A = 1.42039011
SLAB_A = 1.5
TABLE_POINTS = 20000
TABLE_R_MIN_A = 2.0

#: The atomistic reference's minimiser settings (eV/A, max force component). Not tightened.
FTOL_EV_PER_A = 1.0e-4
ETOL = 0.0
MAX_ITER = 10000
POST_DROP_MAX_ITER = 2000
FIRE_DT_PS = 0.001
NEIGHBOR_SKIN_A = 1.0
#: The deck's force-drop detector (only used to cap iterations after the first drop).
DROP_FRACTION = 0.05
DROP_MIN_FORCE_EV_PER_A = 0.1

CURVE_COLUMNS = ["step", "strain", "energy_ev", "force_ev_per_a", "converged", "iterations",
                 "fmax_ev_per_a", "wall_s"]


@dataclass(frozen=True)
class Case:
    name: str
    walls: tuple[tuple[int, int], ...]
    periods: int
    steps: int
    max_strain: float
    scene: str  # the QC scene of the same tube (repo-relative)


def _armchair(ns) -> tuple[tuple[int, int], ...]:
    return tuple((n, n) for n in ns)


#: 25 periods of 2.4602 A: the atoms span 60.27 A as built (24 periods: 57.81 A), the
#: closest to the QC scenes' length_a = 60 A.
CASES = {
    "dwcnt": Case("dwcnt", _armchair((5, 10)), 25, 32, 0.08, "scenes/dwcnt_compression.json"),
    "mwcnt10": Case("mwcnt10", _armchair(range(5, 55, 5)), 25, 16, 0.04,
                    "scenes/mwcnt10_piece_compression.json"),
}


def machine_busy_s() -> float | None:
    """CPU seconds the whole machine has spent busy (all cores, /proc/stat), or None."""
    try:
        f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    idle = f[3] + (f[4] if len(f) > 4 else 0)
    return (sum(f[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def foreign_load(busy_start: float | None, busy_end: float | None, own_cpu_s: float,
                 wall_s: float) -> float | None:
    """Mean number of cores that other processes kept busy during a run: the machine's busy
    CPU time over the run minus the run's own, over its wall time. Timings with this above
    about 0.2 were taken on a shared machine."""
    if busy_start is None or busy_end is None or wall_s <= 0:
        return None
    return max(0.0, (busy_end - busy_start - own_cpu_s) / wall_s)


def cache_root() -> Path:
    return Path(os.environ.get("CNTQC_CACHE", Path.home() / ".cache" / "cntqc"))


def find_mpirun(lmp: Path) -> Path:
    """$CNTQC_MPIRUN, else `mpirun` next to `lmp` (the PyPI wheel's mpich), else on PATH."""
    env = os.environ.get("CNTQC_MPIRUN")
    cands = [Path(env)] if env else []
    cands.append(Path(lmp).parent / "mpirun")
    found = first_executable(cands, "mpirun")
    if found:
        return found
    raise FileNotFoundError(f"mpirun not found (looked at $CNTQC_MPIRUN, next to {lmp}, on "
                            "PATH). Fix: `make venv` installs lammps[mpi] with mpich's mpirun")


@dataclass
class Settings:
    """Everything that decides a run besides the tube."""

    steps: int
    max_strain: float
    nprocs: int = 2
    ftol_ev_per_a: float = FTOL_EV_PER_A
    ftol_free_ev_per_a: float = FTOL_EV_PER_A
    etol: float = ETOL
    max_iter: int = MAX_ITER
    post_drop_max_iter: int = POST_DROP_MAX_ITER
    perturbation_a: float = 0.0
    slab_a: float = SLAB_A
    #: Seeded random nudge of the free atoms at every step (A per component; 0: none).
    nudge_a: float = 0.0
    nudge_seed: int = 1

    @property
    def strain_step(self) -> float:
        return self.max_strain / self.steps

    def minimiser(self) -> dict:
        return {
            "style": "cg with min_modify norm max line quadratic (re-issued after every "
            "min_style); fire (min_modify norm max, dt = 0.001 ps) from where cg stopped if cg "
            "ended above ftol",
            "ftol_ev_per_a": self.ftol_ev_per_a,
            "ftol_free_ev_per_a": self.ftol_free_ev_per_a,
            "ftol_norm": "max force component over the free atoms",
            "etol": self.etol,
            "max_iterations_per_minimize": self.max_iter,
            "max_force_evaluations_per_minimize": 10 * self.max_iter,
            "post_drop_max_iterations": self.post_drop_max_iter,
            "post_drop_note": f"after the first force drop (compressive force below "
            f"{1 - DROP_FRACTION:g} x the previous step's) each minimize is capped at "
            "post_drop_max_iterations; such steps may end unconverged (MTB-G2's step cutoff)",
            "affine_guess": True,
            "perturbation_a": self.perturbation_a,
            "nudge_a": self.nudge_a,
            "nudge_seed": self.nudge_seed,
            "nudge_note": "every loading step, after the affine guess: each free atom moved by "
            "a uniform random amount in [-nudge_a, nudge_a] per component (displace_atoms random, "
            "seed nudge_seed * 1000 + step, independent of the process count)",
            "neighbor_skin_a": NEIGHBOR_SKIN_A,
        }


def deck_variables(case: Case, s: Settings, n_walls: int, extra_types: int = 0) -> dict:
    """The deck's -var values; file names are relative to the run directory. `extra_types`:
    atom types after the walls with REBO-II only (the sp3 bridge atoms of `fig4_lammps`)."""
    return {
        "data": "tube.data", "potential": "CH.mtb-g2.rebo", "n_walls": n_walls,
        "extra_types": extra_types, "nudge_a": s.nudge_a, "nudge_seed": s.nudge_seed,
        "vdw": int(n_walls > 1), "table_file": "vdw.table", "table_points": TABLE_POINTS,
        "vdw_cut": repr(TaperedLJ().r_cut_a), "slab_a": s.slab_a,
        "strain_step": repr(s.strain_step), "max_strain": repr(s.max_strain),
        "post_drop_strain": 0.0, "hard_max_strain": repr(s.max_strain),
        "drop_fraction": DROP_FRACTION, "drop_min_force": DROP_MIN_FORCE_EV_PER_A,
        "affine_guess": 1, "perturbation_a": s.perturbation_a, "etol": s.etol,
        "ftol": s.ftol_ev_per_a, "ftol_free": s.ftol_free_ev_per_a, "cg_max_iter": s.max_iter,
        "fire_max_iter": s.max_iter, "post_drop_max_iter": s.post_drop_max_iter,
        "fire_dt": FIRE_DT_PS, "neighbor_skin": NEIGHBOR_SKIN_A, "dump": "compression.dump",
    }


def input_hash(deck_text: str, files: dict[str, bytes], variables: dict, nprocs: int,
               lammps_version: str) -> str:
    """sha256 over the deck text, the sha256 of each input file (by its name in the run
    directory), the deck variables, the number of processes and the LAMMPS version."""
    m = {
        "deck_sha256": hashlib.sha256(deck_text.encode()).hexdigest(),
        "files": {k: hashlib.sha256(v).hexdigest() for k, v in sorted(files.items())},
        "variables": {k: str(v) for k, v in sorted(variables.items())},
        "nprocs": int(nprocs),
        "lammps_version": lammps_version,
    }
    return hashlib.sha256(json.dumps(m, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


@dataclass
class Prepared:
    case: Case
    settings: Settings
    variables: dict
    files: dict[str, bytes]  # name in the run directory -> content
    hash: str
    atoms: int
    lammps_version: str
    lmp: Path
    potential_sha256: str


def prepare(case: Case, s: Settings, scratch: Path, structure=None) -> Prepared:
    """Build the inputs in memory (data file, MTB-G2 potential, pair table) and hash them.

    `structure` replaces the plain open coaxial tube of `case`: anything with `positions`,
    `n_walls`, `extra_types` (REBO-only atom types after the walls) and `write_data(path)`,
    e.g. the bridged tube of `fig4_lammps`."""
    info = lammps_info(find_lmp())
    scratch = Path(scratch)
    scratch.mkdir(parents=True, exist_ok=True)
    tube = structure if structure is not None else coaxial_tube(case.walls, case.periods, A0_A,
                                                                periodic=False)
    data = tube.write_data(scratch / "tube.data")
    pot = potential_file("mtb-g2", scratch)
    files = {"tube.data": data.read_bytes(), "CH.mtb-g2.rebo": pot.path.read_bytes()}
    if tube.n_walls > 1:
        table = write_table(scratch / "vdw.table", TaperedLJ(), TABLE_POINTS, TABLE_R_MIN_A)
        files["vdw.table"] = table.path.read_bytes()
    variables = deck_variables(case, s, tube.n_walls, getattr(tube, "extra_types", 0))
    deck_text = (DECK_DIR / COMPRESSION_DECK).read_text()
    h = input_hash(deck_text, files, variables, s.nprocs, info.version)
    return Prepared(case, s, variables, files, h, len(tube.positions), info.version,
                    info.executable, pot.sha256)


@dataclass
class BenchRun:
    dir: Path
    run: dict
    curve: list[dict] = field(default_factory=list)
    cached: bool = False


def read_run(d: Path) -> BenchRun:
    d = Path(d)
    run = json.loads((d / "run.json").read_text())
    with open(d / "curve.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    curve = [{"step": int(r["step"]), "strain": float(r["strain"]),
              "energy_ev": float(r["energy_ev"]), "force_ev_per_a": float(r["force_ev_per_a"]),
              "converged": r["converged"] in ("true", "True", "1"),
              "iterations": int(r["iterations"]), "fmax_ev_per_a": float(r["fmax_ev_per_a"]),
              "wall_s": float(r["wall_s"])} for r in rows]
    return BenchRun(d, run, curve, cached=True)


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def _progress(msg: str) -> None:
    print(f"[bench-lammps] {msg}", file=sys.stderr, flush=True)


def run_case(case: Case, s: Settings, *, force: bool = False, root: Path | None = None,
             quiet: bool = False, structure=None, extra: dict | None = None,
             post_check=None) -> BenchRun:
    """The cached run of `case` under `s`, made now if missing or if `force`.

    `structure`: see `prepare`. `extra`: more run.json fields (e.g. the seeds and bridge sites;
    they must follow from the hashed inputs). `post_check(work_dir, run) -> dict`: called on
    the finished run before it is renamed into place; its dict goes into run.json as `checks`
    and an exception leaves the run partial (not cached)."""
    root = Path(root) if root else cache_root() / "bench" / "lammps"
    root.mkdir(parents=True, exist_ok=True)
    scratch = root / f".prepare-{os.getpid()}-{threading.get_ident()}"
    try:
        p = prepare(case, s, scratch, structure)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    final = root / p.hash
    if (final / "run.json").is_file() and not force:
        if not quiet:
            _progress(f"{case.name}: cached {final}")
        return read_run(final)
    work = root / f"{p.hash}.partial-{os.getpid()}-{threading.get_ident()}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    for name, content in p.files.items():
        (work / name).write_bytes(content)
    try:
        run, curve = _execute(p, work, quiet)
        run.update(extra or {})
        if post_check is not None:
            run["checks"] = post_check(work, run)
        _write_atomic(work / "curve.csv", _curve_csv(curve))
        _write_atomic(work / "run.json", json.dumps(run, indent=1, allow_nan=False) + "\n")
    except BaseException:
        if not quiet:
            _progress(f"{case.name}: failed; partial run left in {work}")
        raise
    if final.exists():
        trash = root / f"{p.hash}.old-{os.getpid()}"
        os.replace(final, trash)
        shutil.rmtree(trash, ignore_errors=True)
    os.replace(work, final)
    return BenchRun(final, run, curve, cached=False)


def _curve_csv(curve: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CURVE_COLUMNS)
    for r in curve:
        w.writerow([r["step"], repr(r["strain"]), repr(r["energy_ev"]), repr(r["force_ev_per_a"]),
                    "true" if r["converged"] else "false", r["iterations"],
                    repr(r["fmax_ev_per_a"]), f"{r['wall_s']:.3f}"])
    return buf.getvalue()


def _execute(p: Prepared, work: Path, quiet: bool) -> tuple[dict, list[dict]]:
    s = p.settings
    mpirun = find_mpirun(p.lmp)
    check_variables(DECK_DIR / COMPRESSION_DECK, p.variables)
    cmd = [str(mpirun), "-np", str(s.nprocs), str(p.lmp), "-in",
           str(DECK_DIR / COMPRESSION_DECK), "-log", "compression.log", "-nocite", "-nonbuf"]
    for k, v in p.variables.items():
        cmd += ["-var", k, str(v)]
    (work / "command.txt").write_text(" ".join(cmd) + "\n")
    if not quiet:
        _progress(f"{p.case.name}: {p.atoms} atoms, {s.steps} steps to {s.max_strain:g}, "
                  f"np {s.nprocs} -> {work.name}")
    load_start = os.getloadavg()
    date = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    stamps: dict[str, float] = {}
    record_times: list[float] = []
    busy0 = machine_busy_s()
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, bufsize=1)
    tail: list[str] = []
    with open(work / "screen.txt", "w") as screen:
        for line in proc.stdout:  # rank 0's screen output, line by line as it comes
            now = time.monotonic() - t0  # -nonbuf: lines come as LAMMPS prints them
            screen.write(line)
            tail = (tail + [line.rstrip()])[-15:]
            tag = line.split(" ", 1)[0]
            if tag in ("CNTQC_SETUP", "CNTQC_FREE", "CNTQC_SLABS", "CNTQC_DONE"):
                stamps.setdefault(tag, now)
                if tag == "CNTQC_FREE" and not quiet:
                    _progress(f"{p.case.name}: free relaxation {now:.1f} s")
            elif tag == "CNTQC_RECORD":
                record_times.append(now)
                if not quiet:
                    _progress(f"{p.case.name}: {line.split(' ', 3)[1]} {line.split(' ', 3)[2]} "
                              f"at {now:.1f} s")
    _, status, usage = os.wait4(proc.pid, 0)
    total = time.monotonic() - t0
    busy1 = machine_busy_s()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise DeckFailed(f"mpirun -np {s.nprocs} lmp failed (rc={proc.returncode}) in {work}:\n"
                         + "\n".join(tail))
    res = read_logged_deck(work / "compression.log")
    free, slabs = res.one("CNTQC_FREE"), res.one("CNTQC_SLABS")
    _check_slabs(free, slabs, s.slab_a, res.log)
    records = res.all("CNTQC_RECORD")
    if len(records) != s.steps + 1 or len(record_times) != len(records):
        raise DeckFailed(f"{res.log}: {len(records)} CNTQC_RECORD lines ({len(record_times)} "
                         f"seen on screen), expected {s.steps + 1}")
    curve, prev = [], stamps["CNTQC_SLABS"]
    for rec, t in zip(records, record_times):
        curve.append({"step": int(rec["step"]), "strain": float(rec["strain"]),
                      "energy_ev": float(rec["energy_ev"]),
                      "force_ev_per_a": float(rec["force_top_ev_per_a"]),
                      "converged": bool(rec["converged"]), "iterations": int(rec["iterations"]),
                      "fmax_ev_per_a": float(rec["fmax_ev_per_a"]), "wall_s": t - prev})
        prev = t
    t_free = stamps["CNTQC_FREE"]
    mins = res.minimisations
    loops = [float(l.split()[3]) for l in (work / "compression.log").read_text().splitlines()
             if l.startswith("Loop time of")]
    run = {
        "schema": "cntqc.bench.lammps.v1",
        "case": p.case.name,
        "walls": [list(w) for w in p.case.walls],
        "periods": p.case.periods,
        "atoms": p.atoms,
        "free_atoms": slabs["free_atoms"],
        "held_atoms": slabs["bottom_atoms"] + slabs["top_atoms"],
        "length_a": free["length_a"],
        "built_length_a": p.case.periods * 3 ** 0.5 * A0_A - 0.5 * 3 ** 0.5 * A0_A,
        "free_energy_ev": free["energy_ev"],
        "qc_scene": p.case.scene,
        "nprocs": s.nprocs,
        "wall_s": {"free_relaxation": t_free, "loading": total - t_free, "total": total},
        "wall_s_note": "wall clock of the mpirun process, measured from its start: "
        "free_relaxation up to the CNTQC_FREE line (LAMMPS start-up, reading, the free "
        "relaxation), loading the rest (clamping, all strain steps, dumps, exit)",
        "cpu_s": usage.ru_utime + usage.ru_stime,
        "foreign_load_cores": foreign_load(busy0, busy1, usage.ru_utime + usage.ru_stime, total),
        "foreign_load_note": "mean number of cores other processes kept busy during the run "
        "(/proc/stat); above about 0.2 the timing was taken on a shared machine",
        "peak_rss_mb_largest_process": usage.ru_maxrss / 1024.0,
        "lammps_loop_time_s": sum(loops),
        "load_average_1min": {"start": load_start[0], "end": os.getloadavg()[0]},
        "cpus": os.cpu_count(),
        "lammps_version": p.lammps_version,
        "lammps_executable": str(p.lmp),
        "mpirun": str(mpirun),
        "deck": COMPRESSION_DECK,
        "deck_sha256": sha256(DECK_DIR / COMPRESSION_DECK),
        "potential": {"file": "CH.mtb-g2.rebo", "cutoff": "mtb-g2",
                      "sha256": p.potential_sha256,
                      "source": "CH.rebo of the installed LAMMPS, rcmin_CC raised to 2.0"},
        "vdw": {**TaperedLJ().params(), "table_points": TABLE_POINTS,
                "table_r_min_a": TABLE_R_MIN_A,
                "pairs": "all pairs of different walls" if len(p.case.walls) > 1 else "none"},
        "protocol": {"steps": s.steps, "max_strain": s.max_strain,
                     "strain_step": s.strain_step, "slab_a": s.slab_a,
                     "bond_length_built_a": A0_A,
                     "strain": "top slab displacement / length_a (max z - min z of the relaxed "
                     "free-ended tube, slabs included)",
                     "energy_ev": "potential energy minus that of the free-ended relaxed tube "
                     "(= the clamped state at strain 0)",
                     "force_ev_per_a": "z force of the potential on the held top slab, "
                     "positive in compression"},
        "minimiser": {**s.minimiser(), "minimize_calls": len(mins),
                      "iterations_total": sum(m["iterations"] for m in mins),
                      "force_evaluations_total": sum(m["force_evaluations"] for m in mins)},
        "free_relaxation": {"iterations": next((m["iterations"] for m in mins), None),
                            "fmax_ev_per_a": free["fmax_ev_per_a"]},
        "steps_unconverged": sum(not c["converged"] for c in curve),
        "done": res.parsed.done.fields,
        "warnings": res.warnings,
        "input_hash": p.hash,
        "variables": {k: str(v) for k, v in p.variables.items()},
        "date": date,
        "command": "python -m cntqc_calib.bench_lammps " + " ".join(sys.argv[1:]),
    }
    if not quiet:
        _progress(f"{p.case.name}: done in {total:.1f} s (free relaxation {t_free:.1f} s, "
                  f"loading {total - t_free:.1f} s, {run['steps_unconverged']} steps unconverged)")
    return run, curve


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cntqc_calib.bench_lammps", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case", choices=sorted(CASES))
    ap.add_argument("--steps", type=int, help="strain steps (default: the case's)")
    ap.add_argument("--max-strain", type=float, help="last strain (default: the case's)")
    ap.add_argument("--np", type=int, default=2, dest="nprocs", help="MPI processes (2)")
    ap.add_argument("--periods", type=int, help="armchair periods (default 25, about 6 nm)")
    ap.add_argument("--perturbation-a", type=float, default=0.0,
                    help="lateral Euler-mode probe added to every step's guess (A, default 0)")
    ap.add_argument("--max-iter", type=int, default=MAX_ITER)
    ap.add_argument("--post-drop-max-iter", type=int, default=POST_DROP_MAX_ITER)
    ap.add_argument("--force", action="store_true", help="run again even if cached")
    ap.add_argument("--cache", type=Path, help="run root (default $CNTQC_CACHE/bench/lammps)")
    a = ap.parse_args(argv)
    case = CASES[a.case]
    if a.periods:
        case = Case(case.name, case.walls, a.periods, case.steps, case.max_strain, case.scene)
    s = Settings(steps=a.steps or case.steps, max_strain=a.max_strain or case.max_strain,
                 nprocs=a.nprocs, perturbation_a=a.perturbation_a, max_iter=a.max_iter,
                 post_drop_max_iter=a.post_drop_max_iter)
    r = run_case(case, s, force=a.force, root=a.cache)
    w = r.run["wall_s"]
    print(json.dumps({"dir": str(r.dir), "cached": r.cached, "atoms": r.run["atoms"],
                      "nprocs": r.run["nprocs"], "wall_s": w,
                      "steps_unconverged": r.run["steps_unconverged"]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
