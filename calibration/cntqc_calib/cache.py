"""Run cache: a LAMMPS run is identified by the hash of everything that determines its output.

The hash covers the bytes of the deck and of every input file, the sha256 of each potential
file (not its path, so moving the cache or the potentials does not invalidate runs), the
LAMMPS version and the `-var` variables. A run directory `runs/<hash>/` is complete when its
`done.json` exists; it is written (atomically) only after LAMMPS finished and its log parsed
cleanly, so an interrupted or failed run is never mistaken for a finished one.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

DONE_FILE = "done.json"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def manifest(deck: Path, inputs: dict[str, Path], potentials: dict[str, str],
             lammps_version: str, variables: dict[str, str]) -> dict:
    """The canonical description of a run that the hash is taken over.

    `inputs` maps the name a file gets in the run directory to its source; `potentials` maps
    deck variable names to potential sha256 sums.
    """
    return {
        "deck": {"name": Path(deck).name, "sha256": sha256_bytes(Path(deck).read_bytes())},
        "inputs": {name: sha256_bytes(Path(p).read_bytes()) for name, p in sorted(inputs.items())},
        "potentials": dict(sorted(potentials.items())),
        "lammps_version": lammps_version,
        "variables": {k: str(v) for k, v in sorted(variables.items())},
    }


def manifest_hash(m: dict) -> str:
    return sha256_bytes(json.dumps(m, sort_keys=True, separators=(",", ":")).encode())


@dataclass(frozen=True)
class RunDir:
    path: Path

    @property
    def done_file(self) -> Path:
        return self.path / DONE_FILE

    def is_complete(self, expected_hash: str) -> bool:
        if not self.done_file.is_file():
            return False
        try:
            done = json.loads(self.done_file.read_text())
        except (OSError, json.JSONDecodeError):
            return False
        return done.get("input_hash") == expected_hash

    def done(self) -> dict:
        return json.loads(self.done_file.read_text())

    def reset(self) -> None:
        """Remove any previous (failed or stale) content and create the directory empty."""
        if self.path.exists():
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True)

    def mark_done(self, info: dict) -> None:
        write_text_atomic(self.done_file, json.dumps(info, indent=2, sort_keys=True) + "\n")


def write_text_atomic(path: Path, text: str) -> None:
    """Write to a temporary file next to `path`, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    tmp.replace(path)
