"""Four-point bending runs read off their snapshots: the curvature of the central span and
the morphology of the compressed side along the whole tube, loading rollers included.

    python -m cntqc_calib.four_point RUN_DIR --scene SCENE.json [--log RUN.log] [--out PNG]

RUN_DIR is a `cntqc run --out` directory or its `.partial` staging directory (an unfinished
run leaves its snapshots and its step tables, rewritten after every step, there). The run's own
summary analyses the middle 80 % of the central span, away from the rollers' contacts; this
tool looks at the rest too, because a pattern that forms under a loading roller, where the
moment is largest and the contact dents the wall, is not in that window.

Geometry (the scene's `length_a`, `loading.support_span_a`, `loading.load_span_a`): the tube
lies along z from 0 to L, the rollers press from +x, so +x is the compressed side; the
loading rollers sit at z = L/2 -+ load_span/2. Per snapshot:

- `curvature_per_nm`: of the outer wall's centre line, c_j = the mean of row j, from the
  least-squares parabola x(u) = a + b u + c u^2 (u = z - L/2) through the rows within
  `--window` (default 0.8) of the half load span, kappa = 2 c / (1 + b^2)^(3/2), in nm^-1
  (the run's `load_mid` uses the rows' centroids of all walls in 80 % of the loading span);
- per wall and region, on the compressed side (|theta| <= `--half-angle`, default 45
  degrees, theta from +x about the local axis, `wall_map.ripple_field`), the deviation d
  (radius - row mean, A): `inward_a` = -min d (a dent or the inward dimples), `outward_a` =
  max d, and `periodic_a`, the half peak-to-peak of d after removing, per angle, the
  least-squares quadratic in s over the region (the smooth part: the Brazier flattening and
  the tail of a contact dent); regions: `central` (|u| <= window * load_span / 2), `contact`
  (within `--core` A, default 12, of a loading roller: the dent its contact presses in, whose
  depth is `inward_a`), `flanks` (from there to `--roller-zone` A, default 60, of a loading
  roller: where a pattern beside the dent forms), `support` (within the zone of a support
  roller), `rest` (the outer spans between and beyond them);
- `wavelength_a`: in each region, the axial period of the periodic part along the compressed
  line (theta = 0), from the strongest discrete Fourier mode with at least two waves in the
  region (None if the region is shorter than two rows per wave).

Each step's deflection, energy, moment and phase come from the run's `steps.csv` (`load`,
`energy_ev`, `moment_nn_nm`, `phase`), or, with `--log` (runs whose staging directory holds no
step table), from the progress lines of `cntqc run` (stderr; moment in eV, 1 eV = 0.1602177
nN nm). Writes `RUN_DIR/four_point.csv` (long table:
step, wall, region, ...), `RUN_DIR/four_point_steps.csv` (step, curvature, moment) and a PNG
(the outer wall's compressed line per step with the rollers marked; moment against
curvature when the moments are known). Units: A, eV, nm^-1 and nN nm as the columns say.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bench_metrics import read_csv_rows, savefig_atomic
from .cache import write_text_atomic
from .wall_map import WallMapError, read_vtu, ripple_field, snapshots, wall_grid

EV_TO_NN_NM = 0.1602176634
REGIONS = ("central", "contact", "flanks", "support", "rest")


@dataclass(frozen=True)
class Geometry:
    length_a: float
    support_span_a: float
    load_span_a: float

    @classmethod
    def of_scene(cls, path: Path) -> "Geometry":
        try:
            scene = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise WallMapError(f"{path}: cannot read the scene ({e})") from e
        loading = scene.get("loading", {})
        if loading.get("kind") != "four_point_bending":
            raise WallMapError(
                f"{path}: loading.kind is {loading.get('kind')!r}, not 'four_point_bending'; "
                "give the scene of the run"
            )
        try:
            return cls(float(scene["length_a"]), float(loading["support_span_a"]),
                       float(loading["load_span_a"]))
        except (KeyError, TypeError, ValueError) as e:
            raise WallMapError(f"{path}: missing or bad field {e}; fix the scene") from e

    def rollers(self) -> dict[str, list[float]]:
        m = self.length_a / 2
        return {
            "loading": [m - self.load_span_a / 2, m + self.load_span_a / 2],
            "support": [m - self.support_span_a / 2, m + self.support_span_a / 2],
        }


def central_curvature(grid: np.ndarray, geom: Geometry, window: float = 0.8) -> float:
    """Curvature (1/A) of the central span's centre line: a parabola x(u) through the
    centres of the rows within `window` of the half load span."""
    c = grid.mean(axis=1)
    u = c[:, 2] - geom.length_a / 2
    keep = np.abs(u) <= window * geom.load_span_a / 2
    if keep.sum() < 3:
        raise WallMapError("fewer than three rows in the central window; widen --window")
    cc, b, _ = np.polyfit(u[keep], c[keep, 0], 2)
    return float(2 * cc / (1 + b * b) ** 1.5)


def region_masks(z: np.ndarray, geom: Geometry, window: float, zone: float,
                 core: float = 12.0) -> dict:
    """Rows by axial position: `central` (the run's own morphology window), `contact` (within
    `core` of a loading roller: its dent), `flanks` (from `core` to `zone` of a loading roller,
    where patterns beside the dent form), `support` (within `zone` of a support roller) and
    `rest`."""
    m = geom.length_a / 2
    r = geom.rollers()
    central = np.abs(z - m) <= window * geom.load_span_a / 2
    dist = {k: np.min(np.abs(z[:, None] - np.array(v)[None, :]), axis=1) for k, v in r.items()}
    contact = (dist["loading"] <= core) & ~central
    flanks = (dist["loading"] <= zone) & ~central & ~contact
    support = (dist["support"] <= zone) & ~central & ~contact & ~flanks
    rest = ~(central | contact | flanks | support)
    return {"central": central, "contact": contact, "flanks": flanks, "support": support,
            "rest": rest}


def dominant_wavelength(s: np.ndarray, line: np.ndarray) -> float | None:
    """The period (A) of the strongest Fourier mode with two or more waves over s (Hann
    window; None if too few samples)."""
    n = len(s)
    if n < 8:
        return None
    p = np.abs(np.fft.rfft((line - line.mean()) * np.hanning(n))) ** 2
    if len(p) <= 2:
        return None
    q = 2 + int(np.argmax(p[2:]))
    return float((s[-1] - s[0]) * n / (n - 1) / q)


def region_stats(s, theta, dev, mask, half_angle):
    """inward, outward, periodic amplitude and wavelength of one wall in one region: per
    contiguous run of rows (the two loading rollers are two runs), the largest of each, the
    wavelength of the run with the largest periodic amplitude."""
    idx = np.flatnonzero(mask)
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if len(idx) else []
    got = [st for r in runs if (st := _segment_stats(s, theta, dev, r, half_angle))]
    if not got:
        return None
    best = max(got, key=lambda st: st["periodic_a"])
    return {"inward_a": max(st["inward_a"] for st in got),
            "outward_a": max(st["outward_a"] for st in got),
            "periodic_a": best["periodic_a"], "wavelength_a": best["wavelength_a"]}


def _segment_stats(s, theta, dev, mask, half_angle):
    if len(mask) < 4:
        return None
    ss, th, dv = s[mask], theta[mask], dev[mask]
    side = np.abs(th) <= half_angle
    if not side.any():
        return None
    inward = float(-np.min(np.where(side, dv, np.inf)))
    outward = float(np.max(np.where(side, dv, -np.inf)))
    # Per column (one angle for each column up to the row's rotation), the quadratic in s.
    u = (ss - ss.mean()) / max(np.ptp(ss), 1e-12)
    basis = np.stack([np.ones_like(u), u, u * u], axis=1)
    coef, *_ = np.linalg.lstsq(basis, dv, rcond=None)
    per = dv - basis @ coef
    vals = per[side]
    periodic = float(0.5 * (vals.max() - vals.min()))
    # The compressed line: for each row the column nearest theta = 0.
    col = np.argmin(np.abs(th), axis=1)
    line = per[np.arange(len(ss)), col]
    return {"inward_a": inward, "outward_a": outward, "periodic_a": periodic,
            "wavelength_a": dominant_wavelength(ss, line)}


STEP_LINE = re.compile(
    r"\]\s+(\d+)/(\d+)\s+load\s+(\S+)\s+E\s+(\S+)\s+eV\s+F\s+(\S+)\s+eV\s+phase\s+(\S+)"
)


def read_log(path: Path) -> dict[int, dict]:
    """Step -> deflection (A), energy (eV), moment (nN nm), phase, from `cntqc run` stderr."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise WallMapError(f"{path}: cannot read the log ({e})") from e
    out = {}
    for m in STEP_LINE.finditer(text):
        out[int(m.group(1))] = {"deflection_a": float(m.group(3)), "energy_ev": float(m.group(4)),
                                "moment_nn_nm": float(m.group(5)) * EV_TO_NN_NM,
                                "phase": m.group(6)}
    if not out:
        raise WallMapError(f"{path}: no step lines; give the stderr of `cntqc run` (not --quiet)")
    return out


def read_steps(run_dir: Path) -> dict[int, dict] | None:
    """The same from the run's own `steps.csv` (None if the directory has none)."""
    path = Path(run_dir) / "steps.csv"
    if not path.is_file():
        return None
    out = {}
    for r in read_csv_rows(path):
        try:
            out[int(r["step"])] = {"deflection_a": float(r["load"]),
                                   "energy_ev": float(r["energy_ev"]),
                                   "moment_nn_nm": float(r["moment_nn_nm"]), "phase": r["phase"]}
        except (KeyError, ValueError) as e:
            raise WallMapError(f"{path}: bad or missing column {e}; is it a four-point run?") from e
    return out


def analyse(run_dir: Path, geom: Geometry, window=0.8, zone=60.0, half_angle=45.0, core=12.0):
    """(per-step rows, per-step-wall-region rows, outer wall compressed lines)."""
    steps, rows, lines = [], [], {}
    for step, path in sorted(snapshots(run_dir).items()):
        snap = read_vtu(path)
        walls = sorted(int(w) for w in np.unique(snap.wall))
        outer = wall_grid(snap, walls[-1], path)
        steps.append({"step": step, "curvature_per_nm": 10.0 * central_curvature(outer, geom, window)})
        for w in walls:
            grid = wall_grid(snap, w, path)
            s, theta, dev = ripple_field(grid)
            z = grid.mean(axis=1)[:, 2]
            for name, mask in region_masks(z, geom, window, zone, core).items():
                st = region_stats(s, theta, dev, mask, half_angle)
                if st is not None:
                    rows.append({"step": step, "wall": w, "region": name, **st})
            if w == walls[-1]:
                col = np.argmin(np.abs(theta), axis=1)
                lines[step] = (z, dev[np.arange(len(z)), col])
    return steps, rows, lines


def _csv(rows, cols) -> str:
    def fmt(v):
        return "" if v is None else (f"{v:.6g}" if isinstance(v, float) else str(v))
    return ",".join(cols) + "\n" + "".join(",".join(fmt(r.get(c)) for c in cols) + "\n" for r in rows)


def plot(steps, lines, geom, title, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    two = any("moment_nn_nm" in r for r in steps)
    fig, axes = plt.subplots(1, 2 if two else 1, figsize=(13 if two else 9, 5.5), dpi=110,
                             squeeze=False, gridspec_kw={"width_ratios": [2, 1]} if two else None)
    ax = axes[0, 0]
    keys = sorted(lines)
    amp = max((float(np.abs(d).max()) for _, d in lines.values()), default=1.0) or 1.0
    for k, step in enumerate(keys):
        z, d = lines[step]
        ax.plot(z / 10, d + 1.2 * amp * k, lw=0.9)
        ax.text(geom.length_a / 10 * 1.005, 1.2 * amp * k, f"step {step}", fontsize=7, va="center")
    for name, zs in geom.rollers().items():
        for zr in zs:
            ax.axvline(zr / 10, color="k" if name == "loading" else "0.6", lw=0.8, ls="--")
    ax.set_xlabel("z (nm); dashed: loading (black) and support (grey) rollers")
    ax.set_ylabel("outer wall, compressed line: deviation (A), offset per step")
    ax.set_title("compressed side (theta = 0) of the outer wall", fontsize=10, loc="left")
    if two:
        ax2 = axes[0, 1]
        pts = sorted((r["curvature_per_nm"], r["moment_nn_nm"]) for r in steps
                     if "moment_nn_nm" in r)
        if pts:
            x, y = zip(*pts)
            ax2.plot(x, y, "o-", ms=4)
        ax2.set_xlabel("central curvature (1/nm)")
        ax2.set_ylabel("moment P a / 2 (nN nm)")
        ax2.grid(alpha=0.3)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    savefig_atomic(fig, out)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cntqc_calib.four_point", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path, help="a `cntqc run --out` directory (or its .partial)")
    ap.add_argument("--scene", type=Path, required=True, help="the run's scene file")
    ap.add_argument("--log", type=Path, default=None,
                    help="the run's stderr, for moments where RUN_DIR has no steps.csv")
    ap.add_argument("--window", type=float, default=0.8)
    ap.add_argument("--roller-zone", type=float, default=60.0, help="A about each roller")
    ap.add_argument("--core", type=float, default=12.0, help="A about a loading roller: its dent")
    ap.add_argument("--half-angle", type=float, default=45.0, help="degrees about +x")
    ap.add_argument("--out", type=Path, default=None, help="PNG (default RUN_DIR/four_point.png)")
    a = ap.parse_args(argv)
    try:
        if not 0 < a.window <= 1:
            raise WallMapError(f"--window {a.window}: give a fraction in (0, 1]")
        if not 0 <= a.core < a.roller_zone:
            raise WallMapError(f"--core {a.core} must lie in [0, --roller-zone {a.roller_zone})")
        geom = Geometry.of_scene(a.scene)
        table = read_log(a.log) if a.log else read_steps(a.run_dir)
        steps, rows, lines = analyse(a.run_dir, geom, a.window, a.roller_zone, a.half_angle, a.core)
        for r in steps:
            r.update((table or {}).get(r["step"], {}))
        write_text_atomic(a.run_dir / "four_point_steps.csv", _csv(
            steps, ["step", "deflection_a", "curvature_per_nm", "moment_nn_nm", "energy_ev", "phase"]))
        write_text_atomic(a.run_dir / "four_point.csv", _csv(
            rows, ["step", "wall", "region", "inward_a", "outward_a", "periodic_a", "wavelength_a"]))
        out = a.out or a.run_dir / "four_point.png"
        plot(steps, lines, geom, f"{a.run_dir.name}: four-point bending", out)
        for r in steps:
            at = [x for x in rows if x["step"] == r["step"]]
            best = {g: max((x["periodic_a"] for x in at if x["region"] == g),
                           default=float("nan")) for g in REGIONS if g != "contact"}
            dent = max((x["inward_a"] for x in at if x["region"] == "contact"),
                       default=float("nan"))
            extra = f" M {r['moment_nn_nm']:.0f} nN nm" if "moment_nn_nm" in r else ""
            print(f"step {r['step']}: kappa {r['curvature_per_nm']:.5f} 1/nm{extra}; contact dent "
                  f"{dent:.2f} A; largest periodic amplitude on the compressed side (A): "
                  + ", ".join(f"{g} {v:.3f}" for g, v in best.items()))
        print(f"wrote {out}, {a.run_dir / 'four_point.csv'}, {a.run_dir / 'four_point_steps.csv'}")
    except WallMapError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
