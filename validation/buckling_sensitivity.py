#!/usr/bin/env python3
"""How the QC buckling strain of the non-bridged Fig. 4 tube moves with the imperfection
amplitude and the number of clamped rows (issue 9's known gap: LAMMPS buckles earlier).

    python validation/buckling_sensitivity.py [--seeds 1 2 3] [--amplitudes 0.002 0.02 0.1]
        [--clamped-rows 1 2 3] [--threads 2] [--cntqc PATH]

Each variant is scenes/fig4_nonbridged.json with one override, run by run_validate's cached
QC runner; the buckling strain is validate_metrics' detector (per seed and the median).
Prints one JSON object (also written to validation/fig4/buckling_sensitivity.json).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "validation"))
sys.path.insert(0, str(REPO / "calibration"))

import run_validate as RV  # noqa: E402
from cntqc_calib import bench_metrics as BM  # noqa: E402
from cntqc_calib import validate_metrics as VM  # noqa: E402

SCENE = "scenes/fig4_nonbridged.json"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--amplitudes", type=float, nargs="+", default=[0.002, 0.02, 0.1])
    ap.add_argument("--clamped-rows", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cntqc")
    a = ap.parse_args(argv)
    binary = RV.find_cntqc(a.cntqc)
    sha = RV.sha256_file(binary)
    variants = [("imperfection.amplitude_a", x, {"imperfection": {"amplitude_a": x}})
                for x in a.amplitudes]
    variants += [("boundary.clamped_rows", x, {"boundary": {"clamped_rows": x}})
                 for x in a.clamped_rows]
    out = []
    base = json.loads((REPO / SCENE).read_text())
    for knob, value, override in variants:
        per_seed, walls = {}, {}
        for k in a.seeds:
            scene = BM.deep_merge(base, override)
            scene["name"] = f"fig4_nonbridged_{knob.split('.')[-1]}{value}"
            path = RV.BL.cache_root() / "validate" / "variants" / f"{scene['name']}.json"
            RV.write_atomic(path, json.dumps(scene, indent=1) + "\n")
            r = RV.run_qc(str(path), k, binary, sha, a.threads, False, False)
            if not r.ok:
                per_seed[str(k)] = r.meta.get("status")
                continue
            per_seed[str(k)] = VM.buckling_strain(RV.qc_run_curve(r))
            walls[str(k)] = r.meta["wall_s"]
        vals = [v for v in per_seed.values() if not isinstance(v, str)]
        row = {"knob": knob, "value": value, "buckling_strain_per_seed": per_seed,
               "buckling_strain_median": VM.ensemble_buckling_strain(vals) if vals else None,
               "wall_s_per_seed": walls}
        RV.log(f"{knob} = {value}: buckling {row['buckling_strain_median']} {per_seed}")
        out.append(row)
    doc = {"scene": SCENE, "cntqc_binary_sha256": sha, "threads": a.threads, "variants": out}
    RV.write_atomic(REPO / "validation" / "fig4" / "buckling_sensitivity.json",
                    json.dumps(doc, indent=1) + "\n")
    print(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
