"""`python -m cntqc_calib run ...`: stage one of the calibration (see runner.py)."""

from __future__ import annotations

import argparse
import os
import sys

from .build import BRIDGES
from .lammps import LammpsNotFound
from .potential import CUTOFFS


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m cntqc_calib",
                                description="cntqc stage one: ASE structures and LAMMPS runs.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="build, relax, pull and shear every bridge; write "
                       "calibration/records/<bridge>_<mode>.csv|json")
    r.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="LAMMPS processes side by side (default: number of cores)")
    r.add_argument("--bridges", nargs="+", choices=BRIDGES, default=list(BRIDGES))
    r.add_argument("--modes", nargs="+", choices=("pull", "shear"), default=["pull", "shear"])
    r.add_argument("--length-a", type=float, default=None,
                   help="tube length in Angstrom, rounded to whole axial periods "
                   "(default: 24 periods = 59.03 A)")
    r.add_argument("--cutoff", choices=CUTOFFS, default="mtb-g2",
                   help="REBO-II C-C cutoff: MTB-G2 step at 2.0 A (default) or stock switching")
    r.add_argument("--records-dir", default=None, help="default: calibration/records")
    r.add_argument("--force", action="store_true", help="ignore the run cache")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from .runner import RECORDS_DIR, Options, display_path, run_calibration, summary_table

    if args.jobs < 1:
        print("error: --jobs must be at least 1", file=sys.stderr)
        return 2
    opts = Options(bridges=tuple(args.bridges), modes=tuple(args.modes), jobs=args.jobs,
                   length_a=args.length_a, cutoff=args.cutoff, force=args.force,
                   records_dir=args.records_dir or RECORDS_DIR)
    try:
        report = run_calibration(opts)
    except LammpsNotFound as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted: the LAMMPS runs started by this command were stopped", file=sys.stderr)
        return 130
    print(summary_table(report), file=sys.stderr)
    for w in report.warnings:
        print(f"warning: {w}", file=sys.stderr)
    for e in report.errors:
        print(f"error: {e}", file=sys.stderr)
    written = [f"{b}_{m}" for b, o in report.outcomes.items() for m, ch in o.records_changed.items()
               if ch]
    print(f"records in {display_path(opts.records_dir)}: "
          f"{', '.join(written) if written else 'unchanged'}; {report.seconds:.1f} s",
          file=sys.stderr)
    return 1 if report.errors else 0


if __name__ == "__main__":
    sys.exit(main())
