"""What the fixture generators share: the run context (LAMMPS, potentials, the relaxed
reference sheet of each cutoff), provenance, unit conversions and atomic JSON output."""

from __future__ import annotations

import datetime as _dt
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from .fixtures_geometry import Sheet
from .fixtures_lmp import DECKS_DIR, REPO_ROOT, DeckResult
from .lammps import LammpsInfo, sha256
from .potential import PotentialFile, potential_file

#: Minimiser settings shared by every deck (max force component, eV/A).
FTOL_EV_PER_A = 1.0e-10
ETOL = 0.0

#: 1 bar * 1 A = 1e5 Pa * 1e-10 m = 1e-5 N/m: a LAMMPS pressure component p (bar) of a
#: sheet in a periodic box of height lz (A) is the 2D stress -p * lz * 1e-5 N/m.
BAR_A_TO_N_PER_M = 1.0e-5
#: 1 eV/A^2 in N/m.
EV_PER_A2_TO_N_PER_M = 16.02176634


def log(msg: str) -> None:
    print(f"[fixtures] {msg}", file=sys.stderr, flush=True)


def stress_2d(p_bar: float, lz_a: float) -> float:
    """2D (membrane) stress in N/m from a LAMMPS pressure component and the box height."""
    return -p_bar * lz_a * BAR_A_TO_N_PER_M


@dataclass
class SheetReference:
    """The relaxed flat sheet of one cutoff: what every sheet fixture starts from."""

    sheet: Sheet  # ideal lattice at the relaxed bond length
    energy_per_atom_ev: float
    data_file: Path  # LAMMPS data of `sheet`, orthogonal box, origin 0, lz below
    lz_a: float
    relax: DeckResult


@dataclass
class Context:
    lmp_info: LammpsInfo
    workdir: Path
    command: str
    git_revision: str
    nx: int = 6
    ny: int = 4
    lz_a: float = 20.0
    _potentials: dict = field(default_factory=dict)
    _sheets: dict = field(default_factory=dict)

    def potential(self, cutoff: str) -> PotentialFile:
        if cutoff not in self._potentials:
            self._potentials[cutoff] = potential_file(cutoff, self.workdir / "potentials")
        return self._potentials[cutoff]

    def sheet_reference(self, cutoff: str) -> SheetReference:
        if cutoff not in self._sheets:
            from .fixtures_sheet import relax_sheet

            self._sheets[cutoff] = relax_sheet(self, cutoff)
        return self._sheets[cutoff]

    def run_dir(self, *parts: str) -> Path:
        d = self.workdir.joinpath(*parts)
        d.mkdir(parents=True, exist_ok=True)
        return d

    def provenance(
        self, cutoff: str, decks: list[str], results: list[DeckResult], fmax_reached: float,
        *, pair_style: str = "rebo", minimiser: dict | None = None,
    ) -> dict:
        """`fmax_reached`: the largest final force component (eV/A) over the fixture's records.
        `results`: anything with the `minimisations` of its LAMMPS log. `minimiser`: entries
        that replace the shared settings (style, tolerances) in the record."""
        pot = self.potential(cutoff)
        mins = [m for r in results for m in r.minimisations]
        criteria: dict[str, int] = {}
        for m in mins:
            criteria[m["stopping_criterion"]] = criteria.get(m["stopping_criterion"], 0) + 1
        import ase
        import numpy

        return {
            "lammps_version": self.lmp_info.version,
            "lammps_executable": str(self.lmp_info.executable),
            "pair_style": pair_style,
            "cutoff": cutoff,
            "potential_file": pot.path.name,
            "potential_sha256": pot.sha256,
            "potential_source": "CH.rebo of the installed LAMMPS package",
            "potential_source_sha256": pot.source_sha256,
            "ase_version": ase.__version__,
            "numpy_version": numpy.__version__,
            "date": _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat(),
            "generator": "cntqc_calib.fixtures",
            "generator_command": self.command,
            "git_revision": self.git_revision,
            "decks": {d: sha256(DECKS_DIR / d) for d in decks},
            "minimiser": {
                "style": "cg, min_modify norm max line quadratic",
                "etol": ETOL,
                "ftol_ev_per_a": FTOL_EV_PER_A,
                "minimize_calls": len(mins),
                "stopping_criteria": criteria,
                "max_iterations_in_one_call": max((m["iterations"] for m in mins), default=0),
                "fmax_reached_ev_per_a": fmax_reached,
                **(minimiser or {}),
            },
        }


def git_revision() -> str:
    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(REPO_ROOT), *args], capture_output=True, text=True, check=False
        ).stdout.strip()

    rev = git("rev-parse", "HEAD") or "unknown"
    return rev + ("-dirty" if git("status", "--porcelain", "--untracked-files=no") else "")


def write_json_atomic(path: Path, obj: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=1, allow_nan=False)
            f.write("\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


