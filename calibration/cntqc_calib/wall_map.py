"""Unrolled maps of a wall's ripple field from the VTU snapshots of `cntqc run`.

    python -m cntqc_calib.wall_map RUN_DIR [--wall -1] [--steps 0,10,20] [--out FILE.png]

A snapshot (`RUN_DIR/morphology/step_NNNN.vtu`) samples every wall on a grid: `na` points
around, `nb` rows along, point `base + j na + i` (row j, column i; `src/output/vtu.rs`). Its
`radial_deviation_a` is measured from one straight axis through the wall's centroid, so on a
bent tube it is dominated by the bend. The map here measures each row about its own centre
and the local axis instead (the ripple of PHYSICS.md section 6, global bending removed):

- c_j = the mean of row j, t_j = the unit tangent of the centre line (central differences);
- r_ij = |(p_ij - c_j) projected normal to t_j|, deviation d_ij = r_ij - mean_i r_ij (the
  centre is the mean of the points, so it follows half of an m = 1 part of the radius: a
  sideways shift of the section is not ripple);
- s_j = the arc length of the centre line (A), so that wavelengths near the turned ends of
  a bent tube are not foreshortened;
- theta_ij = the angle (-180 to 180 degrees) of that projection from the +x direction
  (projected normal to t_j): the four-point scenes press from +x and the bending scenes
  compress +x, so theta = 0, the middle of each panel, is the compressed side and +-180
  degrees the stretched one.

The PNG shows d (A, a diverging colour scale symmetric about zero) against s (nm) and
theta (degrees), one panel per recorded step; `--csv` writes the same field as a long table
(step, s_a, theta_deg, deviation_a) for pandas or polars. d holds the ovalisation too;
`src/morphology.rs` classifies the phase from d without its axially smooth part, and its
analysis skips the clamped end rows, which the map shows.
"""

from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bench_metrics import savefig_atomic
from .cache import write_text_atomic


class WallMapError(Exception):
    """A snapshot that cannot be read or mapped, with the file and the fix named."""


@dataclass
class Snapshot:
    points: np.ndarray  # (n, 3) A
    wall: np.ndarray  # (n,) int
    quads: np.ndarray  # (m, 4) int


def _array(text: str, name: str, path: Path) -> str:
    m = re.search(r"<DataArray[^>]*" + name + r"[^>]*>(.*?)</DataArray>", text, re.S)
    if m is None:
        raise WallMapError(
            f"{path}: no DataArray {name!r}; the file is truncated or not a `cntqc run` "
            "snapshot (rerun the scene with output.vtu_every > 0)"
        )
    return m.group(1)


def read_vtu(path: Path) -> Snapshot:
    """The points, wall ids and quads of one ASCII snapshot."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise WallMapError(f"{path}: cannot read ({e})") from e
    try:
        wall = np.array(_array(text, 'Name="wall"', path).split(), dtype=int)
        pts = np.array(
            _array(text, 'NumberOfComponents="3"', path).split(), dtype=float
        ).reshape(-1, 3)
        conn = np.array(_array(text, 'Name="connectivity"', path).split(), dtype=int)
    except ValueError as e:
        raise WallMapError(f"{path}: malformed data ({e}); rerun the scene") from e
    if len(pts) != len(wall) or conn.size % 4:
        raise WallMapError(
            f"{path}: {len(pts)} points, {len(wall)} wall ids, {conn.size} connectivity "
            "entries; the file is truncated, rerun the scene"
        )
    return Snapshot(points=pts, wall=wall, quads=conn.reshape(-1, 4))


def wall_grid(snap: Snapshot, wall: int, path: Path = Path("?")) -> np.ndarray:
    """Wall `wall` (negative: from the outside) as an (nb, na, 3) grid of points."""
    walls = np.unique(snap.wall)
    if wall < 0:
        wall = int(walls.max()) + 1 + wall
    if wall not in walls:
        raise WallMapError(f"{path}: no wall {wall} (walls 0 to {walls.max()}); fix --wall")
    idx = np.flatnonzero(snap.wall == wall)
    base, count = int(idx[0]), len(idx)
    first = snap.quads[np.flatnonzero(snap.quads[:, 0] == base)]
    if len(first) == 0:
        raise WallMapError(f"{path}: wall {wall} has no quads")
    na = int(first[0, 3] - first[0, 0])
    if na < 3 or count % na:
        raise WallMapError(f"{path}: wall {wall}: {count} points do not form rows of {na}")
    return snap.points[base : base + count].reshape(count // na, na, 3)


def ripple_field(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(arc length s of each row along the centre line (A), theta (nb, na) in degrees from +x
    in (-180, 180], deviation (nb, na) in A)."""
    c = grid.mean(axis=1)
    t = np.gradient(c, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    rel = grid - c[:, None, :]
    rel -= np.einsum("jik,jk->ji", rel, t)[:, :, None] * t[:, None, :]
    r = np.linalg.norm(rel, axis=2)
    ex = np.array([1.0, 0.0, 0.0])
    e1 = ex[None, :] - (t @ ex)[:, None] * t
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(t, e1)
    theta = np.degrees(
        np.arctan2(np.einsum("jik,jk->ji", rel, e2), np.einsum("jik,jk->ji", rel, e1))
    )
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    return s, theta, r - r.mean(axis=1, keepdims=True)


def regular_theta(theta: np.ndarray, dev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The field on one regular angle grid for every row (periodic linear interpolation):
    (angles (na,), deviation (nb, na))."""
    na = theta.shape[1]
    grid = (np.arange(na) + 0.5) * 360.0 / na - 180.0
    out = np.empty_like(dev)
    for j in range(len(dev)):
        out[j] = np.interp(grid, theta[j], dev[j], period=360.0)
    return grid, out


def snapshots(run_dir: Path) -> dict[int, Path]:
    """Recorded steps -> snapshot path."""
    d = Path(run_dir) / "morphology"
    found = {
        int(m.group(1)): p
        for p in sorted(d.glob("step_*.vtu"))
        if (m := re.fullmatch(r"step_(\d+)\.vtu", p.name))
    }
    if not found:
        raise WallMapError(
            f"{d}: no step_NNNN.vtu snapshots; run the scene with output.vtu_every > 0"
        )
    return found


def plot(fields, title: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vmax = max(float(np.abs(d).max()) for _, _, _, d in fields) or 1.0
    fig, axes = plt.subplots(
        len(fields), 1, figsize=(11, 1.2 + 1.9 * len(fields)), dpi=110, squeeze=False,
        sharex=True,
    )
    for ax, (label, s, theta, dev) in zip(axes[:, 0], fields):
        th, dv = regular_theta(theta, dev)
        m = ax.pcolormesh(s / 10.0, th, dv.T, cmap="RdBu_r", vmin=-vmax, vmax=vmax,
                          shading="nearest")
        ax.set_ylabel("theta (deg)")
        ax.set_yticks([-180, -90, 0, 90, 180])
        ax.set_title(label, fontsize=10, loc="left")
    axes[-1, 0].set_xlabel("s: arc length along the centre line (nm)")
    fig.colorbar(m, ax=axes[:, 0], label="deviation: radius - row mean (A)", shrink=0.9)
    fig.suptitle(title, fontsize=11)
    out.parent.mkdir(parents=True, exist_ok=True)
    savefig_atomic(fig, out)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cntqc_calib.wall_map", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path, help="a `cntqc run --out` directory")
    ap.add_argument("--wall", type=int, default=-1, help="wall index (0 innermost; -1 outer)")
    ap.add_argument("--steps", default=None,
                    help="comma-separated recorded steps (default: the first, middle and last)")
    ap.add_argument("--out", type=Path, default=None, help="PNG (default RUN_DIR/wall_map.png)")
    ap.add_argument("--csv", type=Path, default=None, help="also write the field as a table")
    a = ap.parse_args(argv)
    try:
        snaps = snapshots(a.run_dir)
        keys = sorted(snaps)
        if a.steps:
            try:
                steps = [int(s) for s in a.steps.split(",")]
            except ValueError:
                raise WallMapError(f"--steps {a.steps!r}: give step numbers, e.g. 0,10,20")
            missing = [s for s in steps if s not in snaps]
            if missing:
                raise WallMapError(f"--steps: no snapshot for {missing}; recorded: {keys}")
        else:
            steps = sorted({keys[0], keys[len(keys) // 2], keys[-1]})
        fields = []
        rows = ["step,s_a,theta_deg,deviation_a\n"]
        for s in steps:
            snap = read_vtu(snaps[s])
            arc, theta, dev = ripple_field(wall_grid(snap, a.wall, snaps[s]))
            amp = float(np.abs(dev).max())
            fields.append((f"step {s}: max |deviation| {amp:.3f} A", arc, theta, dev))
            if a.csv:
                for j in range(len(arc)):
                    for i in range(theta.shape[1]):
                        rows.append(f"{s},{arc[j]:.6f},{theta[j, i]:.4f},{dev[j, i]:.6e}\n")
        out = a.out or a.run_dir / "wall_map.png"
        wall = "outer wall" if a.wall == -1 else f"wall {a.wall}"
        plot(fields, f"{a.run_dir.name}: {wall}, unrolled (theta = 0 at +x)", out)
        if a.csv:
            write_text_atomic(a.csv, "".join(rows))
        print(f"wrote {out}" + (f" and {a.csv}" if a.csv else ""))
    except WallMapError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
