//! Morphology snapshots for ParaView: one VTK XML UnstructuredGrid (`.vtu`, ASCII) per
//! recorded state with every wall as a quad surface, and a `.pvd` collection whose time
//! value is the load (strain), so ParaView plays the run as an animation.
//!
//! Point data: `wall` (0 = innermost), `radius_a` (distance from the z axis through the
//! wall's centroid, A) and `radial_deviation_a` (radius minus the wall's mean radius at that
//! state: the ripple amplitude field of PHYSICS.md section 6).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::OutputError;
use crate::math::Vec3;
use crate::shell::tube::radii_about_centroid;
use crate::shell::Tube;

/// The surface samples of every wall at `dofs`.
pub struct Snapshot {
    pub points: Vec<Vec3>,
    pub wall: Vec<i32>,
    pub radius: Vec<f64>,
    pub deviation: Vec<f64>,
    pub quads: Vec<[usize; 4]>,
}

impl Snapshot {
    pub fn of(tube: &Tube, dofs: &[f64], per_span: usize) -> Result<Self, OutputError> {
        let mut s = Snapshot {
            points: Vec::new(),
            wall: Vec::new(),
            radius: Vec::new(),
            deviation: Vec::new(),
            quads: Vec::new(),
        };
        for (w, wall) in tube.walls().iter().enumerate() {
            let (pts, [na, nb]) = wall
                .surface_grid(&tube.wall_dofs(w, dofs), per_span)
                .map_err(|e| OutputError::Morphology(format!("wall {w}: {e}")))?;
            let r = radii_about_centroid(&pts);
            let mean = r.iter().sum::<f64>() / r.len() as f64;
            let base = s.points.len();
            for j in 0..nb.saturating_sub(1) {
                for i in 0..na {
                    let i1 = (i + 1) % na;
                    s.quads.push([
                        base + j * na + i,
                        base + j * na + i1,
                        base + (j + 1) * na + i1,
                        base + (j + 1) * na + i,
                    ]);
                }
            }
            s.deviation.extend(r.iter().map(|r| r - mean));
            s.radius.extend(r);
            s.wall.extend(std::iter::repeat_n(w as i32, pts.len()));
            s.points.extend(pts);
        }
        Ok(s)
    }

    pub fn to_vtu(&self) -> String {
        let mut x = String::new();
        let n = self.points.len();
        let _ = writeln!(x, "<?xml version=\"1.0\"?>");
        let _ = writeln!(
            x,
            "<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">"
        );
        let _ = writeln!(x, "<UnstructuredGrid>");
        let _ = writeln!(
            x,
            "<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{}\">",
            self.quads.len()
        );
        let _ = writeln!(x, "<PointData Scalars=\"radial_deviation_a\">");
        let _ = writeln!(
            x,
            "<DataArray type=\"Int32\" Name=\"wall\" format=\"ascii\">"
        );
        for w in &self.wall {
            let _ = write!(x, "{w} ");
        }
        let _ = writeln!(x, "\n</DataArray>");
        for (name, v) in [
            ("radius_a", &self.radius),
            ("radial_deviation_a", &self.deviation),
        ] {
            let _ = writeln!(
                x,
                "<DataArray type=\"Float64\" Name=\"{name}\" format=\"ascii\">"
            );
            for r in v {
                let _ = write!(x, "{r:.9e} ");
            }
            let _ = writeln!(x, "\n</DataArray>");
        }
        let _ = writeln!(x, "</PointData>");
        let _ = writeln!(
            x,
            "<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">"
        );
        for p in &self.points {
            let _ = writeln!(x, "{:.9e} {:.9e} {:.9e}", p.x, p.y, p.z);
        }
        let _ = writeln!(x, "</DataArray>\n</Points>");
        let _ = writeln!(
            x,
            "<Cells>\n<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">"
        );
        for q in &self.quads {
            let _ = writeln!(x, "{} {} {} {}", q[0], q[1], q[2], q[3]);
        }
        let _ = writeln!(
            x,
            "</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">"
        );
        for i in 0..self.quads.len() {
            let _ = write!(x, "{} ", 4 * (i + 1));
        }
        let _ = writeln!(
            x,
            "\n</DataArray>\n<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">"
        );
        for _ in &self.quads {
            x.push_str("9 ");
        }
        let _ = writeln!(
            x,
            "\n</DataArray>\n</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>"
        );
        x
    }
}

/// Write one snapshot to `path`.
pub fn write_vtu(path: &Path, snapshot: &Snapshot) -> Result<(), OutputError> {
    std::fs::write(path, snapshot.to_vtu()).map_err(|cause| OutputError::Write {
        path: path.to_owned(),
        cause,
    })
}

/// The ParaView collection of `(time, file relative to the .pvd)` entries.
pub fn write_pvd(path: &Path, entries: &[(f64, PathBuf)]) -> Result<(), OutputError> {
    let mut x = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n<Collection>\n",
    );
    for (t, f) in entries {
        let _ = writeln!(
            x,
            "<DataSet timestep=\"{t:.9e}\" group=\"\" part=\"0\" file=\"{}\"/>",
            f.display()
        );
    }
    x.push_str("</Collection>\n</VTKFile>\n");
    std::fs::write(path, x).map_err(|cause| OutputError::Write {
        path: path.to_owned(),
        cause,
    })
}
