"""Running the fixture decks (`lammps_inputs/fixture_*.lmp`) with the `lmp` executable and
reading back what they write. One LAMMPS process at a time, serial."""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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
