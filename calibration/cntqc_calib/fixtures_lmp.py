"""Running the fixture decks (`lammps_inputs/fixture_*.lmp`) with the `lmp` executable and
reading back what they write: a `key value` results file (`run_deck`) or `CNTQC_*` log lines
(`run_logged_deck`). One LAMMPS process at a time, serial."""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .decks import check_variables
from .lammps_log import LogResult, parse_log

REPO_ROOT = Path(__file__).resolve().parents[2]
DECKS_DIR = REPO_ROOT / "lammps_inputs"


class DeckFailed(RuntimeError):
    pass


@dataclass
class DeckResult:
    out: Path  # the results file the deck wrote
    minimisations: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    log: Path | None = None

    @property
    def values(self) -> dict[str, float]:
        """The results file read as `key value` lines."""
        return read_key_values(self.out)

    def table(self) -> np.ndarray:
        """The results file read as a whitespace table (`#` lines are comments)."""
        return np.atleast_2d(np.loadtxt(self.out, comments="#"))


_STOP = re.compile(r"Stopping criterion = (.+)")
_ITERS = re.compile(r"Iterations, force evaluations = (\d+) (\d+)")


def parse_minimisations(log_text: str) -> list[dict]:
    """The stopping criterion and iteration counts of every `minimize` in a LAMMPS log."""
    stops = _STOP.findall(log_text)
    iters = _ITERS.findall(log_text)
    return [
        {"stopping_criterion": s.strip(), "iterations": int(i), "force_evaluations": int(e)}
        for s, (i, e) in zip(stops, iters)
    ]


def read_key_values(path: Path) -> dict[str, float]:
    out = {}
    for line in Path(path).read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            k, v = line.split(None, 1)
            out[k] = float(v)
    return out


def run_deck(
    lmp: Path, deck: str, variables: dict, workdir: Path, tag: str, out_key: str = "out"
) -> DeckResult:
    """Run `lammps_inputs/<deck>` in `workdir` with `-var` overrides; `variables[out_key]` is
    the results file the deck writes (`key value` lines)."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    log = workdir / f"{tag}.log"
    out = workdir / f"{tag}.out"
    out.unlink(missing_ok=True)
    variables = {out_key: out, **variables}
    cmd = [str(lmp), "-in", str(DECKS_DIR / deck), "-log", str(log), "-screen", "none", "-nocite"]
    for k, v in variables.items():
        cmd += ["-var", k, str(v)]
    proc = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, check=False)
    log_text = log.read_text() if log.is_file() else ""
    if proc.returncode != 0 or not out.is_file():
        tail = "\n".join((log_text or proc.stdout + proc.stderr).splitlines()[-25:])
        raise DeckFailed(f"LAMMPS failed on {deck} (rc={proc.returncode}); log {log}:\n{tail}")
    warnings = sorted({l.strip() for l in log_text.splitlines() if l.startswith("WARNING")})
    return DeckResult(out, parse_minimisations(log_text), warnings, log)


#: What a failed fixture log tells the user to run again.
FIXTURES_RERUN = "make fixtures, or python -m cntqc_calib.fixtures --only NAME --out DIR"


@dataclass
class LoggedDeckResult:
    """A deck that reports through `CNTQC_*` lines in its LAMMPS log."""

    log: Path
    parsed: LogResult
    minimisations: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def one(self, tag: str) -> dict:
        """The fields of the single `tag` line (e.g. "CNTQC_RESULT")."""
        lines = self.parsed.tagged(tag)
        if len(lines) != 1:
            raise DeckFailed(f"{self.log}: expected one {tag} line, found {len(lines)}")
        return lines[0].fields

    def all(self, tag: str) -> list[dict]:
        return [l.fields for l in self.parsed.tagged(tag)]


def read_logged_deck(log: Path) -> LoggedDeckResult:
    """Parse a finished log; raises `lammps_log.TruncatedLog` naming the file if the final
    `CNTQC_DONE` line is missing, `LammpsErrorInLog` if LAMMPS stopped with an error."""
    log = Path(log)
    parsed = parse_log(log, rerun=FIXTURES_RERUN)
    text = log.read_text(errors="replace")
    warnings = sorted({l.strip() for l in text.splitlines() if l.startswith("WARNING")})
    return LoggedDeckResult(log, parsed, parse_minimisations(text), warnings)


def run_logged_deck(lmp: Path, deck: str, variables: dict, workdir: Path, tag: str) -> LoggedDeckResult:
    """Run `lammps_inputs/<deck>` in `workdir` with `-var` overrides (each must be one of the
    deck's `variable ... index` tunables) and parse `<tag>.log`."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    check_variables(DECKS_DIR / deck, variables)
    log = workdir / f"{tag}.log"
    log.unlink(missing_ok=True)
    cmd = [str(lmp), "-in", str(DECKS_DIR / deck), "-log", str(log), "-screen", "none", "-nocite"]
    for k, v in variables.items():
        cmd += ["-var", k, str(v)]
    proc = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, check=False)
    try:
        result = read_logged_deck(log)
    except Exception as e:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-10:])
        raise DeckFailed(f"LAMMPS failed on {deck} (rc={proc.returncode}): {e}"
                         + (f"\n{tail}" if tail else "")) from e
    if proc.returncode != 0:
        raise DeckFailed(f"LAMMPS exited with rc={proc.returncode} on {deck}; log {log}")
    return result
