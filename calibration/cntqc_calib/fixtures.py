"""LAMMPS reference fixtures of the constitutive core (REBO-II by the exponential Cauchy-Born
rule): relaxed flat sheet, homogeneous finite strains, small-strain moduli, relaxed periodic
(n, m) tubes and uniaxial tension to failure, for the MTB-G2 and the stock C-C cutoff; and of
the shell solver, MTB-G2 only: the relaxed periodic DWCNT with the inter-wall LJ and the axial
compression of an open-ended SWCNT.

    python -m cntqc_calib.fixtures --out tests/fixtures/lammps [--only sheet,strains,...]
                                   [--cutoff mtb-g2,stock] [--workdir DIR]

Each fixture is one JSON file written through a temporary file and a rename; progress goes to
stderr. The conventions the Rust tests rely on are in `tests/fixtures/lammps/README.md` and
in `fixtures_geometry`.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
from pathlib import Path

from .fixtures_common import Context, git_revision, log, write_json_atomic
from .lammps import lammps_info
from .potential import CUTOFFS

FIXTURES = ("sheet", "strains", "moduli", "tubes", "tension", "tube_strain", "dwcnt_vdw",
            "swcnt_compression")
#: Fixtures made for some cutoffs only (the others are made for every cutoff asked for).
ONLY_CUTOFFS = {"tube_strain": ("mtb-g2",), "dwcnt_vdw": ("mtb-g2",),
                "swcnt_compression": ("mtb-g2",)}


def _csv(value: str, allowed: tuple[str, ...], what: str) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in allowed]
    if bad or not items:
        raise argparse.ArgumentTypeError(
            f"unknown {what} {', '.join(bad) or '(none)'}; choose from {', '.join(allowed)}"
        )
    return items


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m cntqc_calib.fixtures",
        description="Generate the LAMMPS reference fixtures of the cntqc constitutive core.",
    )
    p.add_argument("--out", type=Path, required=True, help="output directory for the JSON files")
    p.add_argument(
        "--only", type=lambda v: _csv(v, FIXTURES, "fixture"), default=list(FIXTURES),
        help=f"comma-separated subset of {','.join(FIXTURES)} (default: all)",
    )
    p.add_argument(
        "--cutoff", type=lambda v: _csv(v, CUTOFFS, "cutoff"), default=list(CUTOFFS),
        help="comma-separated cutoffs: mtb-g2 (rcmin_CC = 2.0, derived at run time), stock "
        "(default: both)",
    )
    p.add_argument(
        "--workdir", type=Path, default=None,
        help="scratch directory for LAMMPS inputs, logs and dumps (default: a temporary "
        "directory, removed afterwards)",
    )
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    argv = sys.argv[1:] if argv is None else argv
    command = "python -m cntqc_calib.fixtures " + " ".join(shlex.quote(a) for a in argv)
    from . import (fixtures_compression, fixtures_multiwall, fixtures_sheet, fixtures_tension,
                   fixtures_tube_strain, fixtures_tubes)

    generators = {
        "sheet": fixtures_sheet.sheet_fixture,
        "strains": fixtures_sheet.strains_fixture,
        "moduli": fixtures_sheet.moduli_fixture,
        "tubes": fixtures_tubes.tubes_fixture,
        "tension": fixtures_tension.tension_fixture,
        "tube_strain": fixtures_tube_strain.tube_strain_fixture,
        "dwcnt_vdw": fixtures_multiwall.dwcnt_vdw_fixture,
        "swcnt_compression": fixtures_compression.swcnt_compression_fixture,
    }
    names = {
        "sheet": "sheet_relaxed", "strains": "sheet_strains", "moduli": "moduli",
        "tubes": "tubes", "tension": "tension", "tube_strain": "tube_strain",
        "dwcnt_vdw": "dwcnt_vdw", "swcnt_compression": "swcnt_compression",
    }
    t_start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="cntqc-fixtures-") as tmp:
        workdir = args.workdir or Path(tmp)
        ctx = Context(lammps_info(), Path(workdir).resolve(), command, git_revision())
        log(f"LAMMPS {ctx.lmp_info.version} ({ctx.lmp_info.executable}); work in {ctx.workdir}")
        for cutoff in args.cutoff:
            for fixture in FIXTURES:
                if fixture not in args.only or cutoff not in ONLY_CUTOFFS.get(fixture, (cutoff,)):
                    continue
                if cutoff not in ONLY_CUTOFFS.get(fixture, (cutoff,)):
                    log(f"{fixture} [{cutoff}] skipped: generated for "
                        f"{', '.join(ONLY_CUTOFFS[fixture])} only")
                    continue
                t0 = time.monotonic()
                log(f"{fixture} [{cutoff}] ...")
                obj = generators[fixture](ctx, cutoff)
                obj["provenance"]["generation_seconds"] = round(time.monotonic() - t0, 2)
                path = args.out / f"{names[fixture]}_{cutoff}.json"
                write_json_atomic(path, obj)
                log(f"{fixture} [{cutoff}] -> {path} ({time.monotonic() - t0:.1f} s)")
    log(f"done in {time.monotonic() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
