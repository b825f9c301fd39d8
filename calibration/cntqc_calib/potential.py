"""REBO-II potential files: the stock CH.rebo of the installed LAMMPS and the MTB-G2 variant.

MTB-G2 is REBO-II with the C-C switching function removed: rcmin_CC is raised to
rcmax_CC = 2.0 A, so f_c is a step at 2.0 A and no bond is spuriously stiffened between
1.7 and 2.0 A. The file is derived at run time from the installed CH.rebo; LAMMPS's files are
never committed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .lammps import potentials_dir, sha256

CUTOFFS = ("mtb-g2", "stock")
MTB_G2_RCMIN_CC = 2.0


@dataclass(frozen=True)
class PotentialFile:
    path: Path
    cutoff: str  # "mtb-g2" or "stock"
    sha256: str
    source: Path  # the stock CH.rebo it was derived from
    source_sha256: str

    def provenance(self) -> dict:
        return {
            "potential_file": str(self.path),
            "potential_cutoff": self.cutoff,
            "potential_sha256": self.sha256,
            "potential_source": str(self.source),
            "potential_source_sha256": self.source_sha256,
        }


def derive_mtb_g2(stock_text: str) -> str:
    """CH.rebo text with rcmin_CC set to 2.0; exactly one line changes."""
    lines = stock_text.splitlines(keepends=True)
    hits = [i for i, l in enumerate(lines) if l.split()[1:2] == ["rcmin_CC"]]
    if len(hits) != 1:
        raise ValueError(f"expected exactly one `rcmin_CC` line in CH.rebo, found {len(hits)}")
    i = hits[0]
    lines[i] = f"{MTB_G2_RCMIN_CC:.1f}\t     rcmin_CC \n"
    hdr = [k for k, l in enumerate(lines) if "REBO2" in l and l.startswith("#")]
    if not hdr:
        raise ValueError("CH.rebo header has no `# REBO2` line: not a REBO-II file")
    lines.insert(hdr[0] + 1, "# cntqc MTB-G2: rcmin_CC raised to rcmax_CC (switching function removed)\n")
    return "".join(lines)


def potential_file(cutoff: str, workdir: Path) -> PotentialFile:
    """Path of the CH.rebo for `cutoff`, writing the MTB-G2 variant into `workdir` if needed."""
    if cutoff not in CUTOFFS:
        raise ValueError(f"unknown cutoff {cutoff!r}; use one of {CUTOFFS}")
    stock = potentials_dir() / "CH.rebo"
    stock_sha = sha256(stock)
    if cutoff == "stock":
        return PotentialFile(stock, cutoff, stock_sha, stock, stock_sha)
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    out = workdir / "CH.mtb-g2.rebo"
    text = derive_mtb_g2(stock.read_text())
    if not out.is_file() or out.read_text() != text:
        tmp = out.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(out)
    return PotentialFile(out, cutoff, sha256(out), stock, stock_sha)
