"""Writing `calibration/records/<bridge>_<mode>.csv|json` (the contract in RECORDS.md)."""

from __future__ import annotations

import json
from pathlib import Path

from .analysis import IncrementRow
from .cache import write_text_atomic

CSV_COLUMNS = ("increment", "displacement_a", "energy_ev", "force_ev_per_a", "bridge_bond_max_a",
               "bridge_bond_min_a", "iterations", "converged", "broken")
# Provenance fields that change on every write; a record whose other content is unchanged is
# left as it is, so re-running with nothing changed leaves the work tree clean.
VOLATILE = ("git_revision", "date")


def _bool(v: bool) -> str:
    return "true" if v else "false"


def csv_text(rows: list[IncrementRow]) -> str:
    out = [",".join(CSV_COLUMNS)]
    for r in rows:
        out.append(",".join([
            str(r.increment), f"{r.displacement_a:.6f}", f"{r.energy_ev:.8f}",
            f"{r.force_ev_per_a:.8f}", f"{r.bridge_bond_max_a:.5f}", f"{r.bridge_bond_min_a:.5f}",
            str(r.iterations), _bool(r.converged), _bool(r.broken)]))
    return "\n".join(out) + "\n"


def record_paths(records_dir: Path, bridge: str, mode: str) -> tuple[Path, Path]:
    stem = Path(records_dir) / f"{bridge}_{mode}"
    return stem.with_suffix(".csv"), stem.with_suffix(".json")


def write_records(records_dir: Path, bridge: str, mode: str, rows: list[IncrementRow],
                  meta: dict) -> bool:
    """Write both files (temporary file + rename each); return False if nothing changed.

    The JSON is written last: a JSON that exists always describes the CSV beside it.
    """
    csv_path, json_path = record_paths(records_dir, bridge, mode)
    text = csv_text(rows)
    if csv_path.is_file() and json_path.is_file() and csv_path.read_text() == text:
        try:
            old = json.loads(json_path.read_text())
        except json.JSONDecodeError:
            old = None
        strip = lambda d: {k: v for k, v in d.items() if k not in VOLATILE}  # noqa: E731
        if old is not None and strip(old) == strip(json.loads(json.dumps(meta))):
            return False
    write_text_atomic(csv_path, text)
    write_text_atomic(json_path, json.dumps(meta, indent=2) + "\n")
    return True
