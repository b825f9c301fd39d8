//! Synthetic calibration records (calibration/RECORDS.md format) generated from known bridge
//! laws, and a self-cleaning temporary directory. Shared by the integration tests.
#![allow(dead_code)]

use cntqc::calibration::law::BridgeLaw;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// A temporary directory removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(name: &str) -> Self {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .subsec_nanos();
        let dir = std::env::temp_dir().join(format!(
            "cntqc-test-{name}-{}-{n}-{nanos}",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub const GAP_A: f64 = 3.39;
pub const E0_EV: f64 = -10_654.321_987;

/// A synthetic bridge: its true law, its loading grid and its defects.
#[derive(Clone, Debug)]
pub struct Synthetic {
    pub bridge: &'static str,
    pub law: BridgeLaw,
    /// Pulling increments: 0.05 A steps to `s_fine_from`, then 0.01 A steps.
    pub s_fine_from: f64,
    /// Index of the first pulling increment after the bridge bond broke.
    pub pull_break: usize,
    /// An earlier force drop from a tearing wall bond (sp2), as an increment index.
    pub wall_tear: Option<usize>,
    /// Shearing increments: 0.05 A steps; index of the first after the break.
    pub shear_break: usize,
    /// Increments flagged unconverged (with a wrong energy) in both curves.
    pub unconverged: Vec<usize>,
    pub cutoff: &'static str,
}

impl Synthetic {
    pub fn sp3() -> Self {
        let law = BridgeLaw {
            r0_a: 2.81,
            k_r_ev_per_a2: 2.70,
            k_theta_ev_per_rad2: 13.7,
            r_cut_a: 0.0, // set from the grid below
        };
        let mut s = Self {
            bridge: "sp3",
            law,
            s_fine_from: 1.5,
            pull_break: 50,
            wall_tear: None,
            shear_break: 30,
            unconverged: vec![7, 13],
            cutoff: "mtb-g2",
        };
        s.law.r_cut_a = s.expected_r_cut();
        s
    }

    pub fn sp2(bridge: &'static str) -> Self {
        // The two orientations get different laws so that no result can be swapped unnoticed.
        let perpendicular = bridge == "sp2_perpendicular";
        let law = BridgeLaw {
            r0_a: if perpendicular { 2.76 } else { 2.78 },
            k_r_ev_per_a2: if perpendicular { 2.05 } else { 2.16 },
            k_theta_ev_per_rad2: if perpendicular { 16.4 } else { 15.85 },
            r_cut_a: 0.0,
        };
        let mut s = Self {
            bridge,
            law,
            s_fine_from: 1.2,
            pull_break: 60,
            wall_tear: Some(45),
            shear_break: 25,
            unconverged: vec![5],
            cutoff: "mtb-g2",
        };
        s.law.r_cut_a = s.expected_r_cut();
        s
    }

    pub fn e_pre_ev(&self) -> f64 {
        self.law.pre_strain_energy(GAP_A)
    }

    pub fn pull_s(&self, i: usize) -> f64 {
        let coarse = (self.s_fine_from / 0.05).round() as usize;
        if i <= coarse {
            0.05 * i as f64
        } else {
            self.s_fine_from + 0.01 * (i - coarse) as f64
        }
    }

    pub fn shear_u(&self, i: usize) -> f64 {
        0.05 * i as f64
    }

    /// r_cut implied by the grid: d + midpoint of the increment over which the bond breaks.
    pub fn expected_r_cut(&self) -> f64 {
        GAP_A + 0.5 * (self.pull_s(self.pull_break - 1) + self.pull_s(self.pull_break))
    }

    pub fn pull_rows(&self) -> Vec<Row> {
        let n = self.pull_break + 5;
        let fit_end = self.wall_tear.unwrap_or(self.pull_break);
        (0..n)
            .map(|i| {
                let s = self.pull_s(i);
                let v = self.law.pull_energy(GAP_A, s);
                let (mut energy, mut force, mut bond) = (v.value, v.derivative, 1.6 + 0.1 * s);
                if i >= fit_end && i < self.pull_break {
                    // A wall bond has torn: energy off the law, force down to 40 %.
                    energy -= 0.7;
                    force *= 0.4;
                    bond -= 0.02;
                }
                if i >= self.pull_break {
                    energy = self.e_pre_ev() + 3.0;
                    force = 0.01;
                    bond = 3.4;
                }
                if self.unconverged.contains(&i) {
                    energy += 0.25;
                }
                Row {
                    increment: i,
                    displacement_a: s,
                    energy_ev: E0_EV + energy,
                    force_ev_per_a: force,
                    bond_max_a: bond,
                    bond_min_a: 1.5,
                    converged: !self.unconverged.contains(&i),
                    broken: i >= self.pull_break,
                }
            })
            .collect()
    }

    pub fn shear_rows(&self) -> Vec<Row> {
        let n = self.shear_break + 4;
        (0..n)
            .map(|i| {
                let u = self.shear_u(i);
                let v = self.law.shear_energy(GAP_A, u);
                let (mut energy, mut force, mut bond) = (v.value, v.derivative, 1.6 + 0.05 * u);
                if i >= self.shear_break {
                    energy = 4.0;
                    force = 0.0;
                    bond = 3.2;
                }
                if self.unconverged.contains(&i) {
                    energy -= 0.4;
                }
                Row {
                    increment: i,
                    displacement_a: u,
                    energy_ev: E0_EV + energy,
                    force_ev_per_a: force,
                    bond_max_a: bond,
                    bond_min_a: 1.5,
                    converged: !self.unconverged.contains(&i),
                    broken: i >= self.shear_break,
                }
            })
            .collect()
    }

    pub fn metadata(&self, mode: &str, rows: &[Row]) -> Value {
        let break_increment = rows.iter().position(|r| r.broken);
        let drops: Vec<f64> = rows
            .windows(2)
            .filter(|w| {
                w[0].force_ev_per_a > 0.0 && w[1].force_ev_per_a < 0.5 * w[0].force_ev_per_a
            })
            .map(|w| w[1].displacement_a)
            .collect();
        json!({
            "bridge": self.bridge,
            "mode": mode,
            "cutoff": self.cutoff,
            "gap_a": GAP_A,
            "length_a": 59.03,
            "chiralities": [[5, 5], [10, 10]],
            "n_atoms": 1441,
            "e_relaxed_ev": E0_EV,
            "e_walls_frozen_ev": E0_EV + self.e_pre_ev(),
            "break_increment": break_increment,
            "force_drops": drops,
            "lammps_version": "29 Aug 2024 - Update 1",
            "potential_file": "/tmp/run/CH.rebo.mtb-g2",
            "potential_sha256": "ab".repeat(32),
            "potential_source_sha256": "cd".repeat(32),
            "ase_version": "3.23.0",
            "input_hash": "ef".repeat(32),
            "git_revision": "0123456789abcdef",
            "date": "2025-01-02T03:04:05Z",
        })
    }

    /// Write `<bridge>_pull.csv/json` and `<bridge>_shear.csv/json` into `dir`.
    pub fn write(&self, dir: &Path) {
        for (mode, rows) in [("pull", self.pull_rows()), ("shear", self.shear_rows())] {
            let stem = format!("{}_{mode}", self.bridge);
            std::fs::write(dir.join(format!("{stem}.csv")), to_csv(&rows)).unwrap();
            let meta = serde_json::to_string_pretty(&self.metadata(mode, &rows)).unwrap();
            std::fs::write(dir.join(format!("{stem}.json")), meta).unwrap();
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct Row {
    pub increment: usize,
    pub displacement_a: f64,
    pub energy_ev: f64,
    pub force_ev_per_a: f64,
    pub bond_max_a: f64,
    pub bond_min_a: f64,
    pub converged: bool,
    pub broken: bool,
}

pub const HEADER: &str = "increment,displacement_a,energy_ev,force_ev_per_a,bridge_bond_max_a,bridge_bond_min_a,iterations,converged,broken";

pub fn to_csv(rows: &[Row]) -> String {
    let mut s = format!("{HEADER}\n");
    for r in rows {
        s.push_str(&format!(
            "{},{:?},{:?},{:?},{:?},{:?},{},{},{}\n",
            r.increment,
            r.displacement_a,
            r.energy_ev,
            r.force_ev_per_a,
            r.bond_max_a,
            r.bond_min_a,
            if r.converged { 40 } else { 5000 },
            r.converged,
            r.broken
        ));
    }
    s
}

/// All three bridge types, written into `dir`.
pub fn write_all(dir: &Path) -> Vec<Synthetic> {
    let all = vec![
        Synthetic::sp3(),
        Synthetic::sp2("sp2_parallel"),
        Synthetic::sp2("sp2_perpendicular"),
    ];
    for s in &all {
        s.write(dir);
    }
    all
}

/// |a / b - 1|.
pub fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

// ---- constitutive-core helpers ----

use cntqc::potential::{default_rebo_path, Cutoff, Rebo};

/// The installed LAMMPS's CH.rebo (the tests need it: `make test` installs it first).
pub fn rebo(cutoff: Cutoff) -> Rebo {
    let path = default_rebo_path().unwrap_or_else(|e| panic!("{e}"));
    Rebo::load(&path, cutoff).unwrap_or_else(|e| panic!("{e}"))
}

/// A small deterministic generator (xorshift64*), so tests need no `rand`.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed.max(1))
    }
    /// Uniform in [-1, 1).
    pub fn sym(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (v >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

pub fn rel_close(a: f64, b: f64, rel: f64, scale: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(scale)
}

/// Largest |a - b| over the largest |a|.
pub fn relative_deviation(a: &[f64], b: &[f64]) -> f64 {
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let dev = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    dev / scale
}

/// A committed LAMMPS fixture of `tests/fixtures/lammps` as JSON.
pub fn lammps_fixture(file: &str) -> Value {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/lammps")
        .join(file);
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}. Fix: run `make fixtures`", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A number field of a fixture object.
pub fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("fixture field `{key}` missing or not a number in {v}"))
}

/// The MTB-G2 potential and its relaxed sheet bond length, loaded once per test binary.
pub fn mtb_g2_material() -> &'static (Rebo, f64) {
    static M: std::sync::OnceLock<(Rebo, f64)> = std::sync::OnceLock::new();
    M.get_or_init(|| {
        let r = rebo(Cutoff::MtbG2);
        let a0 = cntqc::material::sheet::relaxed_bond_length(&r).unwrap();
        (r, a0)
    })
}

/// The tube of scene `s` (MTB-G2) and its walls as coaxial exact-tube cylinders, the state
/// a run starts its free relaxation from.
pub fn scene_tube(s: &cntqc::scene::Scene) -> (cntqc::shell::Tube, Vec<f64>) {
    let (rebo, a0) = mtb_g2_material();
    let tube = s.build(rebo, *a0, Path::new("test")).unwrap();
    let (_, refs) = cntqc::scene::run::wall_references(rebo, *a0, &s.walls).unwrap();
    let x = cntqc::scene::run::reference_cylinders(&tube, &refs);
    (tube, x)
}

/// An armchair (n,n) wall of the MTB-G2 relaxed-sheet lattice with 2 x 2 Gauss points.
pub fn armchair_wall(
    n: u32,
    columns: usize,
    spans: usize,
    ends: cntqc::shell::AxialEnds,
    length: f64,
) -> cntqc::shell::Wall {
    let (rebo, a0) = mtb_g2_material();
    let lattice = cntqc::lattice::ReferenceLattice::new(*a0, cntqc::lattice::Chirality::new(n, n));
    let mesh = cntqc::shell::WallMesh {
        columns,
        axial_spans: spans,
        ends,
        length_a: length,
        quadrature: [2, 2],
        grading: None,
    };
    cntqc::shell::Wall::new(
        cntqc::material::EnergyDensity::new(rebo.clone(), lattice),
        mesh,
    )
    .unwrap()
}
