"""Locating the LAMMPS executable and the potential files of the installed LAMMPS package;
one synchronous LAMMPS run (`run_once`)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from .decks import check_variables, lmp_command


class LammpsNotFound(RuntimeError):
    pass


def first_executable(candidates: list[Path], name: str) -> Path | None:
    """The first of `candidates`, then `name` on PATH, that is an executable file."""
    which = shutil.which(name)
    for c in [*candidates, *([Path(which)] if which else [])]:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    return None


def find_lmp() -> Path:
    """The `lmp` executable: $CNTQC_LMP, else `lmp` next to this Python, else on PATH."""
    env = os.environ.get("CNTQC_LMP")
    candidates = [Path(env)] if env else []
    candidates.append(Path(os.sys.executable).parent / "lmp")
    found = first_executable(candidates, "lmp")
    if found:
        return found
    raise LammpsNotFound(
        "LAMMPS executable `lmp` not found (looked at $CNTQC_LMP, next to "
        f"{os.sys.executable}, and on PATH). Fix: run `make venv`, which installs the pinned "
        "PyPI `lammps[mpi]` wheel, or set CNTQC_LMP=/path/to/lmp."
    )


@dataclass(frozen=True)
class LammpsInfo:
    executable: Path
    version: str
    potentials_dir: Path


def lammps_info(lmp: Path | None = None) -> LammpsInfo:
    lmp = lmp or find_lmp()
    out = subprocess.run([str(lmp), "-h"], capture_output=True, text=True, check=False).stdout
    version = "unknown"
    for line in out.splitlines():
        if "Large-scale Atomic/Molecular Massively Parallel Simulator" in line:
            version = line.split(" - ", 1)[-1].strip()
            break
    if " rebo " not in out.replace("\n", " "):
        raise LammpsNotFound(
            f"{lmp} has no `pair_style rebo`: it was built without the MANYBODY package. "
            "Fix: use the PyPI `lammps[mpi]` wheel (`make venv`)."
        )
    return LammpsInfo(executable=lmp, version=version, potentials_dir=potentials_dir())


def potentials_dir() -> Path:
    """`share/lammps/potentials` of the installed `lammps` Python package."""
    import lammps  # the PyPI package ships its potential files

    d = Path(lammps.__file__).parent / "share" / "lammps" / "potentials"
    if not (d / "CH.rebo").is_file():
        raise LammpsNotFound(
            f"CH.rebo not found in {d}. Fix: reinstall the pinned `lammps[mpi]` (`make venv`)."
        )
    return d


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def run_once(lmp: Path, deck: Path, variables: dict[str, object], workdir: Path,
             log: Path) -> subprocess.CompletedProcess:
    """Run `deck` once in `workdir` and wait for it, serial and without a time limit: the
    command of `decks.lmp_command` (log buffered: nothing follows it), each `-var` first
    checked against the deck's `variable ... index` tunables (DeckError). Returns the finished
    process (stdout and stderr as text); the caller reports a failure, with the log."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    check_variables(deck, variables)
    cmd = lmp_command(lmp, str(deck), variables, str(log), nonbuf=False)
    return subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, check=False)
