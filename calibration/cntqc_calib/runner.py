"""Stage one runner: build, relax, load, parse, write the calibration records.

Per bridge type five LAMMPS runs (all relax.lmp but the loads): `relax` (the built structure,
free), `pristine` (each wall relaxed on its own, bridge atoms held: the undeformed walls),
`frozen` (from the pristine walls, only the bridge and the atoms within 3 A of it relaxed:
e_walls_frozen_ev, so e_walls_frozen_ev - e_relaxed_ev is the pre-strain energy the walls
release around the bridge), and one loading run per mode from the relaxed structure
(pull.lmp, shear.lmp). Independent runs go
side by side (one `lmp` process each: two single-rank runs beat one `mpirun -np 2`), and every
run is cached under `calibration/runs/<hash>/` (see cache.py).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import ase

from .analysis import LoadAnalysis, analyse_load
from .build import BRIDGES, BridgeTopology, TubeSpec, build, write_structure
from .cache import RunDir, manifest, manifest_hash
from .decks import REPO_ROOT, check_variables, deck_path, index_variables, lmp_command
from .lammps import LammpsInfo, lammps_info
from .lammps_log import LammpsRunError, LogResult, parse_log
from .potential import PotentialFile, potential_file
from .records import write_records
from .topology import BridgeNotFormed, check_bridge, read_data, read_dump_frames

MODES = ("pull", "shear")
RUNS_DIR = REPO_ROOT / "calibration" / "runs"
RECORDS_DIR = REPO_ROOT / "calibration" / "records"
LOG_NAME = "log.lammps"
DUMP_NAME = "increments.dump"
JOB_TIMEOUT_S = 3600


def display_path(path: Path) -> str:
    """`path` relative to the repository when it lies inside it (for messages)."""
    try:
        return str(Path(path).resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)


def git_revision() -> str:
    """HEAD of the repository, `-dirty` appended when a tracked file differs from it;
    "unknown" without git or a checkout."""
    def git(*args: str) -> str:
        try:
            out = subprocess.run(["git", "-C", str(REPO_ROOT), *args], capture_output=True,
                                 text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return ""
        return out.stdout.strip() if out.returncode == 0 else ""

    rev = git("rev-parse", "HEAD")
    if not rev:
        return "unknown"
    return rev + ("-dirty" if git("status", "--porcelain", "--untracked-files=no") else "")


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


# ----------------------------------------------------------------------------------------------
# jobs


@dataclass
class Job:
    bridge: str
    kind: str  # relax | pristine | frozen | pull | shear
    inputs: dict[str, Path]  # name in the run directory -> source file
    variables: dict[str, str]
    potentials: dict[str, PotentialFile] = field(default_factory=dict)  # -var name -> file
    deck_dir: Path | None = None

    @property
    def name(self) -> str:
        return f"{self.bridge}/{self.kind}"

    @property
    def deck(self) -> Path:
        return deck_path(self.kind, self.deck_dir) if self.deck_dir else deck_path(self.kind)

    def all_variables(self) -> dict[str, str]:
        v = dict(self.variables)
        v.update({k: str(p.path) for k, p in self.potentials.items()})
        return v

    def manifest(self, lammps_version: str) -> dict:
        return manifest(self.deck, self.inputs, {k: p.sha256 for k, p in self.potentials.items()},
                        lammps_version, self.variables)

    def input_hash(self, lammps_version: str) -> str:
        return manifest_hash(self.manifest(lammps_version))


@dataclass
class JobResult:
    job: Job
    run_dir: Path
    input_hash: str
    cached: bool
    seconds: float
    log: LogResult


class JobFailed(RuntimeError):
    def __init__(self, job: Job, cause: Exception):
        super().__init__(f"{job.name}: {cause}")
        self.job, self.cause = job, cause


# ----------------------------------------------------------------------------------------------
# progress display


@dataclass
class _Status:
    state: str = "queued"
    increments: int = 0
    displacement_a: float = 0.0
    max_disp_a: float | None = None
    started: float | None = None
    seconds: float | None = None


class Progress:
    """Increments done per job, on stderr: redrawn in place on a terminal, else one line per
    job start and finish."""

    def __init__(self, stream=None, interval_s: float = 0.5):
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.jobs: dict[str, _Status] = {}
        self.lock = threading.Lock()
        self.interval_s = interval_s
        self._drawn = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self):
        if self.tty:
            self._thread = threading.Thread(target=self._loop, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread:
            self._thread.join()
        self.render()

    def add(self, name: str, max_disp_a: float | None) -> None:
        with self.lock:
            self.jobs[name] = _Status(max_disp_a=max_disp_a)

    def update(self, name: str, **kw) -> None:
        with self.lock:
            st = self.jobs[name]
            for k, v in kw.items():
                setattr(st, k, v)
            if kw.get("state") == "running":
                st.started = time.monotonic()
            line = self._line(name, st) if not self.tty and "state" in kw else None
        if line:
            print(line, file=self.stream, flush=True)

    def _line(self, name: str, st: _Status) -> str:
        width = 20
        if st.max_disp_a:
            frac = min(1.0, st.displacement_a / st.max_disp_a)
        else:
            frac = 1.0 if st.state in ("done", "cached") else 0.0
        bar = "#" * int(round(frac * width))
        secs = st.seconds if st.seconds is not None else (
            time.monotonic() - st.started if st.started else 0.0)
        extra = (f"{st.increments:4d} increments, {st.displacement_a:5.2f} A"
                 if st.max_disp_a else "")
        return f"  {name:26s} [{bar:<{width}s}] {st.state:8s} {extra:28s} {secs:6.1f} s"

    def render(self) -> None:
        if not self.tty:
            return
        with self.lock:
            lines = [self._line(n, s) for n, s in self.jobs.items()]
        out = ("\x1b[F" * self._drawn) + "".join("\x1b[2K" + l + "\n" for l in lines)
        self.stream.write(out)
        self.stream.flush()
        self._drawn = len(lines)

    def _loop(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.render()


# ----------------------------------------------------------------------------------------------
# one LAMMPS run


class _LogFollower:
    """Counts CNTQC_RECORD lines of a growing log file."""

    def __init__(self, path: Path):
        self.path, self.pos, self.buf = path, 0, ""
        self.records, self.displacement_a = 0, 0.0

    def poll(self) -> None:
        try:
            with open(self.path, "r", errors="replace") as f:
                f.seek(self.pos)
                chunk = f.read()
                self.pos = f.tell()
        except FileNotFoundError:
            return
        self.buf += chunk
        *lines, self.buf = self.buf.split("\n")
        for line in lines:
            if line.startswith("CNTQC_RECORD"):
                self.records += 1
                for item in line.split():
                    if item.startswith("displacement_a="):
                        self.displacement_a = float(item.split("=", 1)[1])


class Executor:
    def __init__(self, lmp: LammpsInfo, runs_dir: Path = RUNS_DIR, force: bool = False,
                 progress: Progress | None = None, timeout_s: float = JOB_TIMEOUT_S):
        self.lmp, self.runs_dir, self.force = lmp, Path(runs_dir), force
        self.progress = progress
        self.timeout_s = timeout_s
        self._procs: dict[int, subprocess.Popen] = {}
        self._lock = threading.Lock()

    def _update(self, job: Job, **kw) -> None:
        if self.progress:
            self.progress.update(job.name, **kw)

    def run(self, job: Job) -> JobResult:
        try:
            return self._run(job)
        except Exception as e:  # noqa: BLE001 - reported per job
            self._update(job, state="failed")
            raise JobFailed(job, e) from e

    def _run(self, job: Job) -> JobResult:
        h = job.input_hash(self.lmp.version)
        rd = RunDir(self.runs_dir / h)
        log_path = rd.path / LOG_NAME
        shown = display_path(log_path)
        if not self.force and rd.is_complete(h):
            done = rd.done()
            log = parse_log(log_path, shown)
            self._update(job, state="cached", seconds=0.0,
                         increments=len(log.records),
                         displacement_a=log.records[-1].fields.get("displacement_a", 0.0)
                         if log.records else 0.0)
            return JobResult(job, rd.path, h, True, float(done.get("seconds", 0.0)), log)
        check_variables(job.deck, job.all_variables())
        rd.reset()
        shutil.copyfile(job.deck, rd.path / job.deck.name)
        for name, src in job.inputs.items():
            shutil.copyfile(src, rd.path / name)
        (rd.path / "manifest.json").write_text(
            json.dumps(job.manifest(self.lmp.version), indent=2) + "\n")
        cmd = lmp_command(self.lmp.executable, job.deck.name, job.all_variables(), LOG_NAME)
        (rd.path / "command.txt").write_text(" ".join(cmd) + "\n")
        env = dict(os.environ, OMP_NUM_THREADS="1")
        self._update(job, state="running")
        t0 = time.monotonic()
        follower = _LogFollower(log_path)
        with open(rd.path / "lmp.stdout", "w") as out, open(rd.path / "lmp.stderr", "w") as err:
            proc = subprocess.Popen(cmd, cwd=rd.path, stdout=out, stderr=err, env=env)
            with self._lock:
                self._procs[proc.pid] = proc
            try:
                while proc.poll() is None:
                    if time.monotonic() - t0 > self.timeout_s:
                        proc.kill()
                        proc.wait()
                        raise LammpsRunError(
                            f"{job.name} exceeded {self.timeout_s:.0f} s and was stopped; see "
                            f"{shown}. Fix: lower the deck's iteration caps or max_disp_a.")
                    time.sleep(0.25)
                    follower.poll()
                    self._update(job, increments=follower.records,
                                 displacement_a=follower.displacement_a)
            finally:
                with self._lock:
                    self._procs.pop(proc.pid, None)
        seconds = time.monotonic() - t0
        log = parse_log(log_path, shown)  # raises on ERROR or a missing final line
        if proc.returncode != 0:
            raise LammpsRunError(f"lmp exited with status {proc.returncode} although {shown} "
                                 f"looks complete; see {display_path(rd.path / 'lmp.stderr')}")
        rd.mark_done({"input_hash": h, "job": job.name, "seconds": round(seconds, 3),
                      "lammps_version": self.lmp.version, "git_revision": git_revision(),
                      "date": utc_now()})
        self._update(job, state="done", seconds=seconds, increments=len(log.records))
        return JobResult(job, rd.path, h, False, seconds, log)

    def terminate_all(self) -> None:
        """Stop the LAMMPS processes this executor started (by their pid, nothing else)."""
        with self._lock:
            procs = list(self._procs.values())
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


# ----------------------------------------------------------------------------------------------
# the calibration


@dataclass
class Options:
    bridges: tuple[str, ...] = BRIDGES
    modes: tuple[str, ...] = MODES
    jobs: int = os.cpu_count() or 1
    length_a: float | None = None
    cutoff: str = "mtb-g2"
    force: bool = False
    runs_dir: Path = RUNS_DIR
    records_dir: Path = RECORDS_DIR
    deck_dir: Path | None = None


@dataclass
class BridgeOutcome:
    bridge: str
    topology: BridgeTopology
    results: dict[str, JobResult] = field(default_factory=dict)
    analyses: dict[str, LoadAnalysis] = field(default_factory=dict)
    records_changed: dict[str, bool] = field(default_factory=dict)


@dataclass
class Report:
    outcomes: dict[str, BridgeOutcome]
    errors: list[str]
    warnings: list[str]
    seconds: float


def _relax_variables(bridge: str, kind: str) -> dict[str, str]:
    """relax: the free bridged tube. pristine: each wall relaxed on its own (no interaction
    across molecules, bridge atoms held), the undeformed-walls reference. frozen: from the
    pristine walls, only the bridge atoms and the atoms within mobile_radius of them relaxed
    with every interaction on: e_walls_frozen_ev."""
    data_in = "pristine.data" if kind == "frozen" else "structure.data"
    v = {"data_file": data_in, "out_data": f"{'relaxed' if kind == 'relax' else kind}.data"}
    # sp2: the stock-REBO pre-relaxation forms the reconstructed vacancies. Not in the frozen
    # run: from the pristine walls its switching zone would let the pre-placed cross bond
    # (below 2.0 A) go before MTB-G2 takes over.
    if bridge.startswith("sp2") and kind != "frozen":
        v["prerelax"] = "1"
    if kind == "pristine":
        # Isolated walls feel nothing of each other: both centres of mass stay on the axis.
        v["isolate_walls"] = "1"
        v["hold_bridge"] = "1"
        v["center_walls"] = "2"
    if kind == "frozen":
        v["freeze_walls"] = "1"
    return v


def _max_disp(kind: str, deck_dir: Path | None) -> float | None:
    if kind not in MODES:
        return None
    d = deck_path(kind, deck_dir) if deck_dir else deck_path(kind)
    return float(index_variables(d.read_text())["max_disp_a"])


def run_calibration(opts: Options, progress_stream=None) -> Report:
    """Run (or fetch from the cache) every job and write the records. Never raises for a
    failed job: failures are collected in the report so the other bridges still finish."""
    t_start = time.monotonic()
    for b in opts.bridges:
        if b not in BRIDGES:
            raise ValueError(f"unknown bridge {b!r}; use one of {', '.join(BRIDGES)}")
    for m in opts.modes:
        if m not in MODES:
            raise ValueError(f"unknown mode {m!r}; use one of {', '.join(MODES)}")
    lmp = lammps_info()  # LammpsNotFound if there is none
    runs_dir = Path(opts.runs_dir)
    pot = potential_file(opts.cutoff, runs_dir / "potentials")
    stock = potential_file("stock", runs_dir / "potentials")
    tube = TubeSpec(length_a=opts.length_a) if opts.length_a else TubeSpec()

    outcomes: dict[str, BridgeOutcome] = {}
    errors: list[str] = []
    warnings: list[str] = []
    structures: dict[str, Path] = {}
    for b in opts.bridges:
        built = build(b, tube)
        data, _meta = write_structure(built, runs_dir / "structures" / f"{b}.data")
        structures[b] = data
        outcomes[b] = BridgeOutcome(b, built.topology)

    def relax_job(b: str, kind: str, pristine: Path | None = None) -> Job:
        pots = {"potential": pot}
        if b.startswith("sp2") and kind != "frozen":
            pots["prerelax_potential"] = stock
        inputs = {"pristine.data": pristine} if kind == "frozen" else \
            {"structure.data": structures[b]}
        return Job(b, kind, inputs, _relax_variables(b, kind), pots, opts.deck_dir)

    def load_job(b: str, mode: str, relaxed: Path) -> Job:
        return Job(b, mode, {"relaxed.data": relaxed},
                   {"data_file": "relaxed.data", "dump_file": DUMP_NAME},
                   {"potential": pot}, opts.deck_dir)

    progress = Progress(progress_stream)
    for b in opts.bridges:
        for kind in ("relax", "pristine", "frozen", *opts.modes):
            progress.add(f"{b}/{kind}", _max_disp(kind, opts.deck_dir))
    executor = Executor(lmp, runs_dir, opts.force, progress)
    futures: dict[Future, Job] = {}
    failed_bridges: set[str] = set()

    with progress, ThreadPoolExecutor(max_workers=max(1, opts.jobs)) as pool:
        def submit(job: Job) -> None:
            futures[pool.submit(executor.run, job)] = job

        for b in opts.bridges:
            submit(relax_job(b, "relax"))
        for b in opts.bridges:
            submit(relax_job(b, "pristine"))
        try:
            while futures:
                done, _ = wait(list(futures), return_when=FIRST_COMPLETED)
                for fut in done:
                    job = futures.pop(fut)
                    out = outcomes[job.bridge]
                    try:
                        res = fut.result()
                    except JobFailed as e:
                        errors.append(str(e))
                        failed_bridges.add(job.bridge)
                        _skip_dependants(job, opts, progress)
                        continue
                    out.results[job.kind] = res
                    if job.kind == "pristine":
                        submit(relax_job(job.bridge, "frozen", res.run_dir / "pristine.data"))
                        continue
                    if job.kind in ("relax", "frozen"):
                        name = "relaxed.data" if job.kind == "relax" else "frozen.data"
                        data = res.run_dir / name
                        frame = read_data(data)
                        try:
                            check_bridge(frame, out.topology, where=display_path(data),
                                         require_reconstruction=job.kind == "relax")
                        except BridgeNotFormed as e:
                            errors.append(f"{job.name}: {e}")
                            failed_bridges.add(job.bridge)
                            _skip_dependants(job, opts, progress)
                            continue
                        far = [frame.distance(p, q) for p, q in out.topology.reconstruction_bonds]
                        if job.kind == "frozen" and any(d > 2.0 for d in far):
                            lengths = ", ".join(f"{d:.2f}" for d in far)
                            warnings.append(
                                f"{job.name}: with the walls held at their pristine positions the "
                                f"vacancies do not reconstruct (reconstruction pairs at {lengths}"
                                " A); e_walls_frozen_ev includes that.")
                        if job.kind == "relax":
                            for m in opts.modes:
                                submit(load_job(job.bridge, m, data))
        except KeyboardInterrupt:
            executor.terminate_all()
            for f in futures:
                f.cancel()
            raise

    # records
    git_rev = git_revision()
    for b, out in outcomes.items():
        if b in failed_bridges:
            continue
        for m in opts.modes:
            res = out.results.get(m)
            if res is None:
                continue
            where = display_path(res.run_dir / LOG_NAME)
            try:
                frames = read_dump_frames(res.run_dir / DUMP_NAME)
                an = analyse_load(res.log, frames, out.topology, where=where)
            except (LammpsRunError, BridgeNotFormed, ValueError) as e:
                errors.append(f"{b}/{m}: {e}")
                continue
            out.analyses[m] = an
            if an.non_converged:
                limit = an.elastic_limit_increment
                early = [(i, l) for i, l in an.non_converged if limit is None or i < limit]
                listed = ", ".join(f"{i} (line {l})" for i, l in an.non_converged[:4])
                more = f" and {len(an.non_converged) - 4} more" if len(an.non_converged) > 4 else ""
                if early:
                    hint = (f"{len(early)} of them before the elastic limit (increment {limit}), "
                            "in the range the fit uses. Fix: raise cg_max_iter and fire_max_iter "
                            f"(lmp -var, or their defaults in lammps_inputs/{m}.lmp)")
                else:
                    hint = (f"all at or after the elastic limit (increment {limit}): the "
                            "post-event rearrangement under the MTB-G2 step cutoff; flagged "
                            "`converged=false` in the records, outside the fitted range")
                warnings.append(f"{b}/{m}: {len(an.non_converged)} increments hit the iteration "
                                f"cap: {listed}{more} in {where}; {hint}.")
            if an.break_increment is not None and \
                    an.rows[an.break_increment].displacement_a not in an.force_drops_a:
                warnings.append(f"{b}/{m}: the bridge broke at increment {an.break_increment} "
                                "without a force drop there; inspect the curve.")
            meta = _metadata(b, m, out, an, tube, opts, lmp, pot, git_rev)
            out.records_changed[m] = write_records(opts.records_dir, b, m, an.rows, meta)
    return Report(outcomes, errors, warnings, time.monotonic() - t_start)


def _skip_dependants(job: Job, opts: Options, progress: Progress) -> None:
    if job.kind == "relax":  # loads start only from a checked relaxed structure
        for m in opts.modes:
            if progress.jobs.get(f"{job.bridge}/{m}", _Status()).state == "queued":
                progress.update(f"{job.bridge}/{m}", state="skipped")


def _metadata(bridge: str, mode: str, out: BridgeOutcome, an: LoadAnalysis, tube: TubeSpec,
              opts: Options, lmp: LammpsInfo, pot: PotentialFile, git_rev: str) -> dict:
    topo = out.topology
    frozen = out.results["frozen"].log.done.fields["energy_ev"]
    combined = manifest_hash({k: out.results[k].input_hash
                              for k in ("relax", "pristine", "frozen", mode)})
    return {
        "bridge": bridge,
        "mode": mode,
        "cutoff": opts.cutoff,
        "gap_a": round(topo.gap_a, 6),
        "length_a": round(topo.length_a, 6),
        "chiralities": topo.chiralities,
        "n_atoms": topo.n_atoms,
        "e_relaxed_ev": an.rows[0].energy_ev,
        "e_walls_frozen_ev": float(frozen),
        "break_increment": an.break_increment,
        "force_drops": an.force_drops_a,
        "elastic_limit_increment": an.elastic_limit_increment,
        "non_converged_increments": [inc for inc, _ in an.non_converged],
        "lammps_version": lmp.version,
        "potential_file": display_path(pot.path),
        "potential_sha256": pot.sha256,
        "potential_source_sha256": pot.source_sha256,
        "ase_version": ase.__version__,
        "input_hash": combined,
        "git_revision": git_rev,
        "date": utc_now(),
    }


def summary_table(report: Report) -> str:
    head = (f"{'job':24s} {'time_s':>7s} {'cache':>5s} {'incr':>4s} {'peak_F_eV/A':>11s} "
            f"{'break_disp_A':>12s} {'elastic_lim_A':>13s} {'force_drops_A':>16s} {'unconv':>6s}")
    lines = [head]
    for b, out in report.outcomes.items():
        for kind in ("relax", "pristine", "frozen", "pull", "shear"):
            res = out.results.get(kind)
            if res is None:
                continue
            row = f"{b + '/' + kind:24s} {res.seconds:7.1f} {'hit' if res.cached else '':>5s}"
            an = out.analyses.get(kind)
            if an:
                brk = (f"{an.rows[an.break_increment].displacement_a:.2f}"
                       if an.break_increment is not None else "none")
                el = (f"{an.rows[an.elastic_limit_increment].displacement_a:.2f}"
                      if an.elastic_limit_increment is not None else "none")
                drops = ",".join(f"{d:.2f}" for d in an.force_drops_a) or "none"
                row += (f" {len(an.rows):4d} {an.peak_force_ev_per_a:11.3f} {brk:>12s} {el:>13s} "
                        f"{drops:>16s} {len(an.non_converged):6d}")
            else:
                e = res.log.done.fields.get("energy_ev")
                row += f"   E = {e} eV" if e is not None else ""
            lines.append(row)
    return "\n".join(lines)
