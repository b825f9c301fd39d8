//! Scene files: what a run of the shell solver is (walls, length, mesh, quadrature, vdW,
//! boundary conditions, loading, imperfection, solver settings, output), as JSON.
//!
//! Loading checks the schema (unknown fields are errors; every error names the file and the
//! field path, e.g. `loading.max_strain`) and then the physics (positive lengths, strains
//! below 50 %, ...). Units: A, eV, dimensionless strain, as everywhere inside cntqc.
//!
//! ```json
//! { "name": "dwcnt_compression",
//!   "walls": [[5, 5], [10, 10]],
//!   "length_a": 60.0,
//!   "mesh": { "span_a": 2.5, "quadrature": [2, 2] },
//!   "vdw": { "pairs": "all", "quadrature": [3, 3] },
//!   "boundary": { "clamped_rows": 2 },
//!   "loading": { "kind": "compression", "max_strain": 0.08, "steps": 32 },
//!   "bridges": { "type": "sp3", "density": 0.01, "params": "calibrated" } }
//! ```
//!
//! `bridges.params`: `calibrated` reads `calibration/bridge_params.json` (found from the
//! working directory, else next to the scene's parent directory; `CNTQC_BRIDGE_PARAMS`
//! overrides), `paper` is the seed paper's Table 1, `plain_curvature` the calibrated law
//! with r_0 = d and k_r the plain curvature of the pulling energy at zero separation, and
//! anything else a path to a bridge_params.json (relative to the scene file).

pub mod audit;
pub mod fits;
pub mod run;

use std::path::{Path, PathBuf};

use crate::calibration::law::BridgeLaw;
use crate::calibration::params::BridgeParamsFile;
use crate::calibration::BridgeType;
use crate::lattice::{Chirality, ReferenceLattice};
use crate::material::energy_density::SHELL_SHIFT_TOL;
use crate::material::EnergyDensity;
use crate::potential::{Cutoff, Rebo};
use crate::shell::loading::{Imperfection, ImperfectionShape};
use crate::shell::loads::LoadKind;
use crate::shell::vdw::{
    LennardJones, DEFAULT_R_CUT, DEFAULT_R_ON, DEFAULT_SKIN, GIRIFALCO_C12, GIRIFALCO_C6,
};
use crate::shell::{
    AxialEnds, AxialGrading, BridgeSettings, PreconditionerKind, RelaxOptions, Tube, VdwModel,
    VdwSettings, Wall, WallMesh, WallPairs,
};

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("cannot read scene {path}: {cause}")]
    Read {
        path: PathBuf,
        #[source]
        cause: std::io::Error,
    },
    #[error("scene {path}: field `{field}`: {message}")]
    Schema {
        path: PathBuf,
        field: String,
        message: String,
    },
    #[error("scene {path}: field `{field}` = {value}: {message}")]
    Value {
        path: PathBuf,
        field: String,
        value: String,
        message: String,
    },
    #[error("scene {path}: building the model failed: {message}")]
    Build { path: PathBuf, message: String },
}

/// Which REBO-II cutoff the walls use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CutoffChoice {
    MtbG2,
    Stock,
}

impl From<CutoffChoice> for Cutoff {
    fn from(c: CutoffChoice) -> Self {
        match c {
            CutoffChoice::MtbG2 => Cutoff::MtbG2,
            CutoffChoice::Stock => Cutoff::Stock,
        }
    }
}

fn default_cutoff() -> CutoffChoice {
    CutoffChoice::MtbG2
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PotentialSpec {
    #[serde(default = "default_cutoff")]
    pub cutoff: CutoffChoice,
}

impl Default for PotentialSpec {
    fn default() -> Self {
        Self {
            cutoff: default_cutoff(),
        }
    }
}

/// The refined end zone when only `mesh.end_span_a` is given (A): about three decay
/// lengths sqrt(R t_b) / (3 (1 - nu^2))^(1/4) of a clamped edge's bending boundary layer on
/// the (50,50) wall (R = 34 A, bending thickness t_b = sqrt(12 D / Y_s) = 0.9 A: 4.4 A).
pub const DEFAULT_END_ZONE_A: f64 = 15.0;

fn default_span() -> f64 {
    2.5
}
fn default_min_columns() -> usize {
    8
}
fn default_quadrature() -> [usize; 2] {
    [2, 2]
}

/// The discretisation. Columns around wall i: `columns[i]` if given, else
/// max(min_columns, round(circumference / around_span_a)), `around_span_a` defaulting to
/// `span_a`; axial spans: `axial_spans` if given,
/// else max(1, round(length / span_a)), or with `end_span_a` the count whose graded spans
/// ([`AxialGrading`]) are about `span_a` in the middle.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSpec {
    #[serde(default = "default_span")]
    pub span_a: f64,
    #[serde(default = "default_min_columns")]
    pub min_columns: usize,
    #[serde(default)]
    pub columns: Option<Vec<usize>>,
    #[serde(default)]
    pub axial_spans: Option<usize>,
    /// Span around the circumference (A) where it differs from `span_a`: an anisotropic mesh.
    /// After buckling the error of a coarse mesh lies mostly around the walls
    /// (bench/post_buckling.py). Absent: `span_a` (and absent from the serialised scene, as
    /// the grading fields).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub around_span_a: Option<f64>,
    /// Intra-wall Gauss points per span, [around, along].
    #[serde(default = "default_quadrature")]
    pub quadrature: [usize; 2],
    /// Axial spans at both ends of every wall (A), finer than `span_a`, growing to it over
    /// `end_zone_a` from each end ([`AxialGrading`]): resolves the boundary layer of a
    /// clamped edge. Absent: uniform spans (and absent from the serialised scene, so that the
    /// physics key of a sweep case without it is what it was before the field existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_span_a: Option<f64>,
    /// Distance from each end over which the spans are refined (A; with `end_span_a`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_zone_a: Option<f64>,
}

impl Default for MeshSpec {
    fn default() -> Self {
        Self {
            span_a: default_span(),
            min_columns: default_min_columns(),
            columns: None,
            axial_spans: None,
            around_span_a: None,
            quadrature: default_quadrature(),
            end_span_a: None,
            end_zone_a: None,
        }
    }
}

/// All pairs: walls two apart (6.8 A for armchair MWCNTs) are inside the 10 A cutoff and add
/// about 6 % of the vdW energy of a 10-wall tube (tests/compression.rs); pairs farther apart
/// than the cutoff cost only an empty pair list.
fn default_pairs() -> WallPairs {
    WallPairs::All
}
fn default_c6() -> f64 {
    GIRIFALCO_C6
}
fn default_c12() -> f64 {
    GIRIFALCO_C12
}
fn default_r_on() -> f64 {
    DEFAULT_R_ON
}
fn default_r_cut() -> f64 {
    DEFAULT_R_CUT
}
fn default_skin() -> f64 {
    DEFAULT_SKIN
}
fn default_vdw_model() -> VdwModel {
    VdwModel::Exact
}
fn default_vdw_quadrature() -> [usize; 2] {
    [3, 3]
}

/// Inter-wall Lennard-Jones (PHYSICS.md section 2: Girifalco C6 = eta = 15.2 eV A^6,
/// C12 = 24.1e3 eV A^12). `eta_ev_a6`, if given, replaces both through the PHYSICS.md form
/// (C6 = eta, C12 = eta (2.7 * 1.42)^6 / 2).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VdwSpec {
    #[serde(default = "default_pairs")]
    pub pairs: WallPairs,
    #[serde(default)]
    pub eta_ev_a6: Option<f64>,
    #[serde(default = "default_c6")]
    pub c6_ev_a6: f64,
    #[serde(default = "default_c12")]
    pub c12_ev_a12: f64,
    #[serde(default = "default_r_on")]
    pub r_on_a: f64,
    #[serde(default = "default_r_cut")]
    pub r_cut_a: f64,
    #[serde(default = "default_skin")]
    pub skin_a: f64,
    /// `exact` (the double integral, the reference) or `local` (a sheet of the facing wall's
    /// curvature at the local gap, symmetrised: linear cost, see `src/shell/vdw_local.rs`).
    #[serde(default = "default_vdw_model")]
    pub model: VdwModel,
    /// vdW Gauss points per span, [around, along] (exact model).
    #[serde(default = "default_vdw_quadrature")]
    pub quadrature: [usize; 2],
    /// If given, the exact model samples each wall at most this far apart (A), whatever the
    /// span length, instead of `quadrature` points per span.
    #[serde(default)]
    pub sample_spacing_a: Option<f64>,
    /// If given, every recorded state's vdW energy is evaluated a second time in this model
    /// (`energy_vdw_audit_ev` in steps.csv, one evaluation per state) and, with `relax`, the
    /// model minimised from it (`energy_audit_relaxed_ev`, a minimisation per state): the
    /// error of the cheap model along the run's own path ([`audit`]). Off by default.
    #[serde(default)]
    pub audit: Option<VdwAuditSpec>,
}

/// The vdW model an audit evaluates every recorded state in ([`VdwSpec::audit`]); the law,
/// pairs and taper are the run's.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VdwAuditSpec {
    #[serde(default = "default_vdw_model")]
    pub model: VdwModel,
    /// Gauss points per span, [around, along] (exact model).
    #[serde(default = "default_vdw_quadrature")]
    pub quadrature: [usize; 2],
    /// Samples at most this far apart (A), as `vdw.sample_spacing_a` (exact model).
    #[serde(default)]
    pub sample_spacing_a: Option<f64>,
    /// Also minimise the audit model from every recorded state (on the run's branch) and
    /// record that energy ([`audit`]); costs a minimisation per state.
    #[serde(default)]
    pub relax: bool,
    /// Stopping test of those minimisations (RMS gradient, eV/A); default the run's.
    #[serde(default)]
    pub gradient_rms_tolerance_ev_per_a: Option<f64>,
}

impl Default for VdwSpec {
    fn default() -> Self {
        Self {
            pairs: default_pairs(),
            eta_ev_a6: None,
            c6_ev_a6: default_c6(),
            c12_ev_a12: default_c12(),
            r_on_a: default_r_on(),
            r_cut_a: default_r_cut(),
            skin_a: default_skin(),
            model: default_vdw_model(),
            quadrature: default_vdw_quadrature(),
            sample_spacing_a: None,
            audit: None,
        }
    }
}

fn default_clamped_rows() -> usize {
    2
}

/// Boundary conditions: the end rows of every wall held (2 rows = clamped edge).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundarySpec {
    #[serde(default = "default_clamped_rows")]
    pub clamped_rows: usize,
}

impl Default for BoundarySpec {
    fn default() -> Self {
        Self {
            clamped_rows: default_clamped_rows(),
        }
    }
}

/// The load path ([`crate::shell::loads`]): `steps` equal steps of the load parameter up to
/// its maximum.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LoadingSpec {
    /// Axial compression to the strain `max_strain` (Delta / L0).
    Compression { max_strain: f64, steps: usize },
    /// Torsion: the top grip turned about the axis, to the twist per length
    /// `max_twist_rad_per_a` (rad/A; the paper's 0.03 nm^-1 is 0.003 rad/A).
    Torsion {
        max_twist_rad_per_a: f64,
        steps: usize,
    },
    /// Pure bending by end rotations: both grips turned about e_y and carried along the arc
    /// of the axis, to the curvature `max_curvature_per_a` (1/A).
    Bending {
        max_curvature_per_a: f64,
        steps: usize,
    },
    /// Four-point bending of the free tube by four rigid rollers (`roller` tubes, default
    /// (10,10)) across it: the support pair `support_span_a` apart below, the loading pair
    /// `load_span_a` apart above, pressed down to the deflection `max_deflection_a` (A).
    /// `boundary.clamped_rows` is not used (nothing is clamped).
    FourPointBending {
        max_deflection_a: f64,
        steps: usize,
        support_span_a: f64,
        load_span_a: f64,
        #[serde(default = "default_roller")]
        roller: [u32; 2],
    },
}

fn default_roller() -> [u32; 2] {
    [10, 10]
}

impl LoadingSpec {
    pub fn kind(&self) -> LoadKind {
        match self {
            Self::Compression { .. } => LoadKind::Compression,
            Self::Torsion { .. } => LoadKind::Torsion,
            Self::Bending { .. } => LoadKind::Bending,
            Self::FourPointBending { .. } => LoadKind::FourPointBending,
        }
    }
    /// The largest load and the number of steps.
    fn path(&self) -> (f64, usize) {
        match *self {
            Self::Compression { max_strain, steps } => (max_strain, steps),
            Self::Torsion {
                max_twist_rad_per_a,
                steps,
            } => (max_twist_rad_per_a, steps),
            Self::Bending {
                max_curvature_per_a,
                steps,
            } => (max_curvature_per_a, steps),
            Self::FourPointBending {
                max_deflection_a,
                steps,
                ..
            } => (max_deflection_a, steps),
        }
    }
}

fn default_shape() -> ImperfectionShape {
    ImperfectionShape::Random
}

/// A seeded imperfection added to the start of every load step (see
/// [`crate::shell::loading::Imperfection`]): `random` radial noise or the `euler` mode.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImperfectionSpec {
    pub amplitude_a: f64,
    #[serde(default = "default_shape")]
    pub shape: ImperfectionShape,
    #[serde(default)]
    pub seed: u64,
}

impl ImperfectionSpec {
    pub fn imperfection(&self) -> Imperfection {
        Imperfection {
            amplitude_a: self.amplitude_a,
            shape: self.shape,
            seed: self.seed,
        }
    }
}

fn default_tol() -> f64 {
    1e-4
}
fn default_relax_tol() -> f64 {
    1e-5
}
fn default_max_iter() -> u64 {
    5000
}
fn default_memory() -> usize {
    12
}
fn default_halvings() -> usize {
    4
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverSpec {
    /// Convergence of each load step: RMS gradient over the free DOFs (eV/A).
    #[serde(default = "default_tol")]
    pub gradient_rms_tolerance_ev_per_a: f64,
    /// Convergence of the initial free relaxation (eV/A).
    #[serde(default = "default_relax_tol")]
    pub relax_tolerance_ev_per_a: f64,
    #[serde(default = "default_max_iter")]
    pub max_iterations: u64,
    #[serde(default = "default_memory")]
    pub memory: usize,
    #[serde(default = "default_halvings")]
    pub max_halvings: usize,
    /// `none` (L-BFGS from a scaled identity) or `shell` (from the factored linear shell +
    /// vdW stiffness, kept across load steps until one needs many iterations, and rebuilt
    /// in place during long minimisations).
    #[serde(default)]
    pub preconditioner: PreconditionerKind,
    /// Start of each load step: `affine` (the last equilibrium mapped to the new strain)
    /// or `secant` (through the last two equilibria, if its energy is lower).
    #[serde(default)]
    pub predictor: crate::shell::loading::Predictor,
    /// With the shell preconditioner: rebuild it at the current point after this many
    /// iterations of one minimisation.
    #[serde(default = "default_refresh_after")]
    pub refresh_preconditioner_after: u64,
    /// With the shell preconditioner: the share (0 to 1) of the membrane's initial-stress
    /// (geometric) stiffness in P, which softens P along the buckling modes as compression
    /// softens the tube (halved, then dropped, where it would make P indefinite).
    #[serde(default)]
    pub preconditioner_stress: f64,
    /// With the shell preconditioner: at each rebuild during a long minimisation (and, with
    /// `at_convergence`, at every converged equilibrium: a stability check), the lowest modes
    /// of P^-1 H by Lanczos, followed downhill if their curvature is negative; absent: never.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub escape: Option<crate::shell::escape::EscapeOptions>,
}

fn default_refresh_after() -> u64 {
    RelaxOptions::default().refresh_preconditioner_after
}

impl Default for SolverSpec {
    fn default() -> Self {
        Self {
            gradient_rms_tolerance_ev_per_a: default_tol(),
            relax_tolerance_ev_per_a: default_relax_tol(),
            max_iterations: default_max_iter(),
            memory: default_memory(),
            max_halvings: default_halvings(),
            preconditioner: PreconditionerKind::None,
            predictor: crate::shell::loading::Predictor::Affine,
            refresh_preconditioner_after: default_refresh_after(),
            preconditioner_stress: 0.0,
            escape: None,
        }
    }
}

fn default_vtu_every() -> usize {
    1
}
fn default_samples() -> usize {
    2
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Write a VTU morphology every this many recorded steps (0 = none; the last step is
    /// always written when > 0).
    #[serde(default = "default_vtu_every")]
    pub vtu_every: usize,
    /// Surface samples per knot span in each direction in the VTU files.
    #[serde(default = "default_samples")]
    pub samples_per_span: usize,
}

impl Default for OutputSpec {
    fn default() -> Self {
        Self {
            vtu_every: default_vtu_every(),
            samples_per_span: default_samples(),
        }
    }
}

/// Smallest second-neighbour distance of the unrelaxed rolled wall that a scene accepts (A,
/// [`ReferenceLattice::rolled_second_neighbour_distance`]): the 2 A C-C cutoff plus a margin
/// for the relaxation, which brings second neighbours closer by about 2 % (the (3,0) tube:
/// 2.034 A unrelaxed, 1.997 A during its relaxation, which then fails).
pub const MIN_SECOND_NEIGHBOUR_A: f64 = 2.1;

/// Covalent bridges between walls.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeSpec {
    #[serde(rename = "type")]
    pub kind: BridgeType,
    /// Bridges per reference graphene cell (2 atoms) of each pair's outer (master) wall:
    /// 0.01 is the paper's 1 %.
    pub density: f64,
    /// `calibrated`, `paper`, `plain_curvature` or a path (see the module docs).
    #[serde(default = "default_bridge_params")]
    pub params: String,
    /// (inner, outer) wall indices of the bridged pairs; default every adjacent pair.
    #[serde(default)]
    pub pairs: Option<Vec<[usize; 2]>>,
    /// Gauss points per master span [around, along] (2 x 2 from the convergence study in
    /// tests/shell_bridge.rs: 2.5e-4 from the converged energy on a rippled state).
    #[serde(default = "default_bridge_quadrature")]
    pub quadrature: [usize; 2],
    /// Discrete bridges instead of the density field: one per [angle around (rad), reference
    /// axial position (A, 0..length_a)] of the outer wall of the one bridged pair (e.g. the
    /// sites of an atomistic model); `density` must then equal their number over the outer
    /// wall's reference cells (to 1 %), so that both descriptions state the same tube.
    #[serde(default)]
    pub sites: Option<Vec<[f64; 2]>>,
}

fn default_bridge_params() -> String {
    "calibrated".into()
}
fn default_bridge_quadrature() -> [usize; 2] {
    [2, 2]
}

/// The calibrated parameter file `calibrated` reads, for a scene at `scene_path`.
pub fn calibrated_params_path(scene_path: &Path) -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("CNTQC_BRIDGE_PARAMS") {
        return Some(PathBuf::from(p));
    }
    let rel = Path::new("calibration").join("bridge_params.json");
    let beside = scene_path
        .parent()
        .and_then(Path::parent)
        .map(|d| d.join(&rel));
    [Some(rel.clone()), beside]
        .into_iter()
        .flatten()
        .find(|p| p.is_file())
}

/// Deserialize JSON `text`, or say where it fails: the field path (`(top level)` for the
/// document itself) and the message.
pub fn deserialize_with_field<T: serde::de::DeserializeOwned>(
    text: &str,
) -> Result<T, (String, String)> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let field = e.path().to_string();
        (
            if field == "." {
                "(top level)".into()
            } else {
                field
            },
            e.into_inner().to_string(),
        )
    })
}

/// A parsed and validated scene.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// (n, m) of each wall, innermost first.
    pub walls: Vec<[u32; 2]>,
    /// Reference (unrolled) length of the tube (A).
    pub length_a: f64,
    #[serde(default)]
    pub potential: PotentialSpec,
    #[serde(default)]
    pub mesh: MeshSpec,
    /// Inter-wall vdW; `null` switches it off. Default: on, all wall pairs.
    #[serde(default = "default_vdw_some")]
    pub vdw: Option<VdwSpec>,
    #[serde(default)]
    pub boundary: BoundarySpec,
    pub loading: LoadingSpec,
    #[serde(default)]
    pub imperfection: Option<ImperfectionSpec>,
    #[serde(default)]
    pub solver: SolverSpec,
    #[serde(default)]
    pub output: OutputSpec,
    /// Inter-wall covalent bridges; absent: none.
    #[serde(default)]
    pub bridges: Option<BridgeSpec>,
}

fn default_vdw_some() -> Option<VdwSpec> {
    Some(VdwSpec::default())
}

impl Scene {
    /// Read, parse and validate a scene file.
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|cause| SceneError::Read {
            path: path.to_owned(),
            cause,
        })?;
        Self::parse(&text, path)
    }

    /// Parse and validate scene text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, SceneError> {
        let scene: Scene =
            deserialize_with_field(text).map_err(|(field, message)| SceneError::Schema {
                path: path.to_owned(),
                field,
                message,
            })?;
        scene.validate(path)?;
        Ok(scene)
    }

    fn validate(&self, path: &Path) -> Result<(), SceneError> {
        let bad = |field: &str, value: String, message: &str| {
            Err(SceneError::Value {
                path: path.to_owned(),
                field: field.into(),
                value,
                message: message.into(),
            })
        };
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bad(field, v.to_string(), "must be a positive finite number")
            }
        };
        // The name is the default output directory (runs/<name>): a plain file name.
        if self.name.is_empty()
            || self.name == "."
            || self.name == ".."
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c))
        {
            return bad(
                "name",
                format!("{:?}", self.name),
                "use letters, digits, '_', '-' and '.' only (it names the output directory)",
            );
        }
        if self.walls.is_empty() {
            return bad("walls", "[]".into(), "list at least one wall as [n, m]");
        }
        let mut previous = 0.0;
        for (i, [n, m]) in self.walls.iter().enumerate() {
            if *n == 0 || m > n {
                return bad(
                    &format!("walls[{i}]"),
                    format!("[{n}, {m}]"),
                    "chiral indices need n >= m >= 0 and n > 0",
                );
            }
            let lattice = ReferenceLattice::new(1.42, Chirality::new(*n, *m));
            let gap = lattice.rolled_second_neighbour_distance();
            if gap < MIN_SECOND_NEIGHBOUR_A {
                return bad(
                    &format!("walls[{i}]"),
                    format!("[{n}, {m}]"),
                    &format!(
                        "this wall is too small for the lattice: rolled to radius {:.2} A its second neighbours come {gap:.2} A apart, too close to the 2 A C-C cutoff of the three-neighbour lattice energy (at least {MIN_SECOND_NEIGHBOUR_A} A is needed: (2,2) and (4,0) are accepted, (3,0) is not)",
                        lattice.circumference() / std::f64::consts::TAU
                    ),
                );
            }
            let r = lattice.circumference();
            if r <= previous {
                return bad(
                    &format!("walls[{i}]"),
                    format!("[{n}, {m}]"),
                    "walls must be listed innermost first with increasing radius",
                );
            }
            previous = r;
        }
        positive("length_a", self.length_a)?;
        positive("mesh.span_a", self.mesh.span_a)?;
        if let Some(a) = self.mesh.around_span_a {
            positive("mesh.around_span_a", a)?;
            if self.mesh.columns.is_some() {
                return bad(
                    "mesh.around_span_a",
                    a.to_string(),
                    "give either around_span_a or columns, not both",
                );
            }
        }
        if self.mesh.min_columns < 3 {
            return bad(
                "mesh.min_columns",
                self.mesh.min_columns.to_string(),
                "a closed wall needs at least 3 columns",
            );
        }
        if let Some(c) = &self.mesh.columns {
            if c.len() != self.walls.len() {
                return bad(
                    "mesh.columns",
                    format!("{c:?}"),
                    &format!("give one entry per wall ({})", self.walls.len()),
                );
            }
            if let Some(i) = c.iter().position(|&c| c < 3) {
                return bad(
                    &format!("mesh.columns[{i}]"),
                    c[i].to_string(),
                    "a closed wall needs at least 3 columns",
                );
            }
        }
        if self.mesh.axial_spans == Some(0) {
            return bad(
                "mesh.axial_spans",
                "0".into(),
                "at least one span along the axis",
            );
        }
        if let Some(e) = self.mesh.end_span_a {
            if !(e.is_finite() && e > 0.0 && e < self.mesh.span_a) {
                return bad(
                    "mesh.end_span_a",
                    e.to_string(),
                    "the end span must be positive and finer than span_a",
                );
            }
        }
        if let Some(z) = self.mesh.end_zone_a {
            if self.mesh.end_span_a.is_none() {
                return bad(
                    "mesh.end_zone_a",
                    z.to_string(),
                    "give end_span_a too (the zone refines towards it)",
                );
            }
            if !(z.is_finite() && z > 0.0 && 2.0 * z < self.length_a) {
                return bad(
                    "mesh.end_zone_a",
                    z.to_string(),
                    "the two end zones must fit in the tube (0 < end_zone_a < length_a / 2)",
                );
            }
        }
        if let Some(g) = self.grading() {
            let m = self.mesh_of(0, 1.42);
            if let Err(e) = g.check(m.axial_spans, self.length_a) {
                return bad(
                    "mesh.end_zone_a",
                    format!("{}", self.mesh.end_zone_a.unwrap_or(DEFAULT_END_ZONE_A)),
                    &format!("{e}; or use a longer tube"),
                );
            }
        }
        // Size: refuse meshes that would not fit in memory before building anything.
        let dofs: usize = (0..self.walls.len())
            .map(|i| {
                let m = self.mesh_of(i, 1.42);
                3 * m.columns * (m.axial_spans + 3)
            })
            .sum();
        if dofs > 5_000_000 {
            return bad(
                "mesh.span_a",
                self.mesh.span_a.to_string(),
                &format!("gives about {dofs} DOFs (limit 5e6); use larger spans"),
            );
        }
        let rows = self.mesh_of(0, 1.42).axial_spans + 3;
        if 2 * self.boundary.clamped_rows >= rows {
            return bad(
                "boundary.clamped_rows",
                self.boundary.clamped_rows.to_string(),
                &format!("{rows} control rows along the axis leave none free; use fewer clamped rows or more axial spans"),
            );
        }
        let quadrature = |field: &str, q: [usize; 2]| {
            let max = crate::shell::quadrature::MAX_ORDER;
            if q.iter().all(|&q| (1..=max).contains(&q)) {
                Ok(())
            } else {
                bad(
                    field,
                    format!("{q:?}"),
                    &format!("Gauss points per span must be 1 to {max}"),
                )
            }
        };
        quadrature("mesh.quadrature", self.mesh.quadrature)?;
        let spacing = |field: &str, s: Option<f64>| {
            let Some(s) = s else { return Ok(()) };
            positive(field, s)?;
            if s < 0.1 {
                return bad(
                    field,
                    s.to_string(),
                    "below 0.1 A the vdW samples outnumber the atoms many times over; use 0.5-1.5 A",
                );
            }
            Ok(())
        };
        if let Some(v) = &self.vdw {
            quadrature("vdw.quadrature", v.quadrature)?;
            spacing("vdw.sample_spacing_a", v.sample_spacing_a)?;
            if let Some(a) = &v.audit {
                quadrature("vdw.audit.quadrature", a.quadrature)?;
                spacing("vdw.audit.sample_spacing_a", a.sample_spacing_a)?;
                if let Some(t) = a.gradient_rms_tolerance_ev_per_a {
                    positive("vdw.audit.gradient_rms_tolerance_ev_per_a", t)?;
                }
                let same_samples = v.model == VdwModel::Local
                    || (a.quadrature == v.quadrature && a.sample_spacing_a == v.sample_spacing_a);
                if a.model == v.model && same_samples && !a.relax {
                    return bad(
                        "vdw.audit.model",
                        format!("{:?}", a.model).to_lowercase(),
                        "the run's own model on the same samples repeats the run's vdW energy; audit in the other model (\"exact\" behind \"local\") or with other samples",
                    );
                }
                // The audit tube has no rollers.
                if a.relax && matches!(self.loading, LoadingSpec::FourPointBending { .. }) {
                    return bad(
                        "vdw.audit.relax",
                        "true".into(),
                        "a relaxed audit needs the grips of compression, torsion or bending; four-point bending's rollers are not in the audit tube; set vdw.audit.relax to false",
                    );
                }
            }
            if let Some(eta) = v.eta_ev_a6 {
                positive("vdw.eta_ev_a6", eta)?;
            }
            positive("vdw.c6_ev_a6", v.c6_ev_a6)?;
            positive("vdw.c12_ev_a12", v.c12_ev_a12)?;
            positive("vdw.r_on_a", v.r_on_a)?;
            positive("vdw.r_cut_a", v.r_cut_a)?;
            positive("vdw.skin_a", v.skin_a)?;
            if v.r_on_a >= v.r_cut_a {
                return bad(
                    "vdw.r_on_a",
                    v.r_on_a.to_string(),
                    &format!("the taper must start below r_cut_a = {}", v.r_cut_a),
                );
            }
        }
        let (_, steps) = self.loading.path();
        match &self.loading {
            LoadingSpec::Compression { max_strain, .. } => {
                if !(max_strain.is_finite() && *max_strain > 0.0 && *max_strain < 0.5) {
                    return bad(
                        "loading.max_strain",
                        max_strain.to_string(),
                        "compressive strain must lie in (0, 0.5)",
                    );
                }
            }
            LoadingSpec::Torsion {
                max_twist_rad_per_a,
                ..
            } => {
                // At most one full turn of the top grip.
                let limit = 2.0 * std::f64::consts::PI / self.length_a;
                if !(max_twist_rad_per_a.is_finite()
                    && *max_twist_rad_per_a > 0.0
                    && *max_twist_rad_per_a <= limit)
                {
                    return bad(
                        "loading.max_twist_rad_per_a",
                        max_twist_rad_per_a.to_string(),
                        &format!("twist per length (rad/A) must lie in (0, 2 pi / length_a = {limit:.3e}], at most one turn of the end"),
                    );
                }
            }
            LoadingSpec::Bending {
                max_curvature_per_a,
                ..
            } => {
                // End rotations of at most +-90 degrees, and the centre of curvature outside
                // the tube (the bending map needs 1 - kappa x > 0).
                let outer = self
                    .walls
                    .iter()
                    .map(|&[n, m]| {
                        // Nominal radius: a bound check, before the potential is read.
                        ReferenceLattice::new(1.42, Chirality::new(n, m)).circumference()
                            / (2.0 * std::f64::consts::PI)
                    })
                    .fold(0.0, f64::max);
                let limit = (std::f64::consts::PI / self.length_a).min(0.5 / outer);
                if !(max_curvature_per_a.is_finite()
                    && *max_curvature_per_a > 0.0
                    && *max_curvature_per_a <= limit)
                {
                    return bad(
                        "loading.max_curvature_per_a",
                        max_curvature_per_a.to_string(),
                        &format!("curvature (1/A) must lie in (0, {limit:.3e}]: end rotations of at most 90 degrees (pi / length_a) and a bend radius of at least twice the outer radius"),
                    );
                }
            }
            LoadingSpec::FourPointBending {
                max_deflection_a,
                support_span_a,
                load_span_a,
                roller: [n, m],
                ..
            } => {
                if !(support_span_a.is_finite()
                    && *support_span_a > 0.0
                    && *support_span_a < self.length_a)
                {
                    return bad(
                        "loading.support_span_a",
                        support_span_a.to_string(),
                        &format!(
                            "the supports must lie on the tube: 0 < support_span_a < length_a = {}",
                            self.length_a
                        ),
                    );
                }
                if !(load_span_a.is_finite() && *load_span_a > 0.0 && load_span_a < support_span_a)
                {
                    return bad(
                        "loading.load_span_a",
                        load_span_a.to_string(),
                        &format!("the loading rollers must lie between the supports: 0 < load_span_a < support_span_a = {support_span_a}"),
                    );
                }
                let lever = 0.5 * (support_span_a - load_span_a);
                if !(max_deflection_a.is_finite()
                    && *max_deflection_a > 0.0
                    && *max_deflection_a <= lever)
                {
                    return bad(
                        "loading.max_deflection_a",
                        max_deflection_a.to_string(),
                        &format!("the deflection (A) must lie in (0, {lever:.1}], the lever (support_span_a - load_span_a) / 2"),
                    );
                }
                if *n == 0 || m > n {
                    return bad(
                        "loading.roller",
                        format!("[{n}, {m}]"),
                        "a roller chirality (n, m) with n >= m >= 0 and n > 0, e.g. [10, 10]",
                    );
                }
            }
        }
        if steps == 0 || steps > 100_000 {
            return bad(
                "loading.steps",
                steps.to_string(),
                "between 1 and 100000 load steps",
            );
        }

        if self.boundary.clamped_rows == 0 {
            return bad(
                "boundary.clamped_rows",
                "0".into(),
                "hold at least one row at each end",
            );
        }
        if let Some(imp) = &self.imperfection {
            if !(imp.amplitude_a.is_finite() && imp.amplitude_a >= 0.0) {
                return bad(
                    "imperfection.amplitude_a",
                    imp.amplitude_a.to_string(),
                    "must be a non-negative finite length (A)",
                );
            }
        }
        positive(
            "solver.gradient_rms_tolerance_ev_per_a",
            self.solver.gradient_rms_tolerance_ev_per_a,
        )?;
        positive(
            "solver.relax_tolerance_ev_per_a",
            self.solver.relax_tolerance_ev_per_a,
        )?;
        if self.solver.memory == 0 {
            return bad(
                "solver.memory",
                "0".into(),
                "L-BFGS needs a history of at least 1",
            );
        }
        if self.solver.refresh_preconditioner_after == 0 {
            return bad(
                "solver.refresh_preconditioner_after",
                "0".into(),
                "rebuild the preconditioner after at least 1 iteration (40 is the default)",
            );
        }
        let share = self.solver.preconditioner_stress;
        if !(share.is_finite() && (0.0..=1.0).contains(&share)) {
            return bad(
                "solver.preconditioner_stress",
                format!("{share}"),
                "a share of the initial-stress stiffness between 0 (none) and 1 (all of it)",
            );
        }
        if let Some(escape) = &self.solver.escape {
            if let Err((field, value, fix)) = escape.check() {
                return bad(&format!("solver.escape.{field}"), value, fix);
            }
            if self.solver.preconditioner != PreconditionerKind::Shell {
                return bad(
                    "solver.escape",
                    "set".into(),
                    "the escape runs at the rebuilds of the shell preconditioner: set solver.preconditioner = \"shell\" or drop solver.escape",
                );
            }
        }
        if self.solver.max_iterations == 0 {
            return bad(
                "solver.max_iterations",
                "0".into(),
                "allow at least one iteration",
            );
        }
        if let Some(b) = &self.bridges {
            if !(b.density.is_finite() && (0.0..1.0 / 3.0).contains(&b.density)) {
                return bad(
                    "bridges.density",
                    b.density.to_string(),
                    "bridges per reference cell of the outer wall: use 0 <= density < 1/3 (0.01 = 1 %)",
                );
            }
            if b.quadrature
                .iter()
                .any(|&q| q == 0 || q > crate::shell::quadrature::MAX_ORDER)
            {
                return bad(
                    "bridges.quadrature",
                    format!("{:?}", b.quadrature),
                    &format!(
                        "Gauss points per span must be 1..={}",
                        crate::shell::quadrature::MAX_ORDER
                    ),
                );
            }
            for (k, &[i, o]) in b.pairs.iter().flatten().enumerate() {
                if i >= o || o >= self.walls.len() {
                    return bad(
                        &format!("bridges.pairs[{k}]"),
                        format!("[{i}, {o}]"),
                        &format!(
                            "name [inner, outer] wall indices with inner < outer < {}",
                            self.walls.len()
                        ),
                    );
                }
            }
            if let Some(sites) = &b.sites {
                if let Some(k) = sites.iter().position(|&[phi, z]| {
                    !(phi.is_finite() && z.is_finite() && (0.0..=self.length_a).contains(&z))
                }) {
                    return bad(
                        &format!("bridges.sites[{k}]"),
                        format!("{:?}", sites[k]),
                        &format!(
                            "give [angle in rad, axial position in A within 0..{}]",
                            self.length_a
                        ),
                    );
                }
                let pairs = b.pairs.as_ref().map_or(self.walls.len() - 1, Vec::len);
                if pairs != 1 {
                    return bad(
                        "bridges.sites",
                        format!("{} sites", sites.len()),
                        "sites place the bridges of ONE wall pair: name it in bridges.pairs",
                    );
                }
                let [n, m] = b
                    .pairs
                    .as_ref()
                    .map_or(self.walls[1], |p| self.walls[p[0][1]]);
                let lattice = ReferenceLattice::new(1.42, Chirality::new(n, m));
                let cells =
                    lattice.circumference() * self.length_a / (2.0 * lattice.area_per_atom());
                let equivalent = sites.len() as f64 / cells;
                if (b.density - equivalent).abs() > 0.01 * equivalent.max(1e-12) {
                    return bad(
                        "bridges.density",
                        b.density.to_string(),
                        &format!(
                            "with sites it must be their number over the outer wall's reference cells: {} / {cells:.1} = {equivalent:.6}",
                            sites.len()
                        ),
                    );
                }
            }
            if self.walls.len() < 2 {
                return bad(
                    "bridges",
                    format!("{:?}", b.kind),
                    "bridges join two walls; the scene has one",
                );
            }
        }
        if self.output.samples_per_span == 0 {
            return bad(
                "output.samples_per_span",
                "0".into(),
                "at least one sample per span",
            );
        }
        Ok(())
    }

    /// The Lennard-Jones law of the scene, if vdW is on.
    pub fn lennard_jones(&self) -> Option<Result<LennardJones, crate::shell::VdwError>> {
        self.vdw.as_ref().map(|v| match v.eta_ev_a6 {
            Some(eta) => LennardJones::from_eta(eta, v.r_on_a, v.r_cut_a),
            None => LennardJones::new(v.c6_ev_a6, v.c12_ev_a12, v.r_on_a, v.r_cut_a),
        })
    }

    /// The target loads of the load path (strain, twist per length or curvature).
    pub fn loads(&self) -> Vec<f64> {
        let (max_load, steps) = self.loading.path();
        (1..=steps)
            .map(|i| max_load * i as f64 / steps as f64)
            .collect()
    }

    /// Columns around and axial spans of wall `i` for a sheet of bond length `a0`.
    pub fn mesh_of(&self, i: usize, a0: f64) -> WallMesh {
        let [n, m] = self.walls[i];
        let circumference = ReferenceLattice::new(a0, Chirality::new(n, m)).circumference();
        let columns = match &self.mesh.columns {
            Some(c) => c[i],
            None => {
                let around = self.mesh.around_span_a.unwrap_or(self.mesh.span_a);
                ((circumference / around).round() as usize).max(self.mesh.min_columns)
            }
        };
        let grading = self.grading();
        let axial_spans = self.mesh.axial_spans.unwrap_or_else(|| match &grading {
            Some(g) => g.spans(self.length_a, self.mesh.span_a),
            None => ((self.length_a / self.mesh.span_a).round() as usize).max(1),
        });
        WallMesh {
            columns,
            axial_spans,
            ends: AxialEnds::Open,
            length_a: self.length_a,
            quadrature: self.mesh.quadrature,
            grading,
        }
    }

    /// The axial grading of `mesh.end_span_a` and `mesh.end_zone_a`, if given.
    pub fn grading(&self) -> Option<AxialGrading> {
        let end = self.mesh.end_span_a?;
        let zone = self.mesh.end_zone_a.unwrap_or(DEFAULT_END_ZONE_A);
        Some(AxialGrading::from_lengths(self.mesh.span_a, end, zone))
    }

    /// The options of the free relaxation. It never searches for unstable modes
    /// (`solver.escape` applies to the load steps only): the homogenised vdW energy has no
    /// corrugation, so a free tube's walls slide and turn against each other at no cost,
    /// and the searches find those neutral modes with values near zero of either sign
    /// (-2e-4 and -1.2e-3 on the 6 nm 10-wall piece, against the threshold 1e-3) and walk
    /// along them: the walls telescoped by 0.66-0.69 A, the grip-to-grip length of the
    /// reference state grew from 60.34 to 61.0 A, and every energy of the loading after it
    /// rose by 2.5 % (make bench-post-piece before the change; tests/stability.rs).
    pub fn relax_options(&self) -> RelaxOptions {
        RelaxOptions {
            max_iterations: self.solver.max_iterations,
            gradient_rms_tolerance_ev_per_a: self.solver.relax_tolerance_ev_per_a,
            memory: self.solver.memory,
            preconditioner: self.solver.preconditioner,
            refresh_preconditioner_after: self.solver.refresh_preconditioner_after,
            preconditioner_stress: self.solver.preconditioner_stress,
            escape: None,
            ..RelaxOptions::default()
        }
    }

    pub fn step_options(&self) -> crate::shell::loading::StepOptions {
        crate::shell::loading::StepOptions {
            relax: RelaxOptions {
                gradient_rms_tolerance_ev_per_a: self.solver.gradient_rms_tolerance_ev_per_a,
                escape: self.solver.escape.clone(),
                ..self.relax_options()
            },
            max_halvings: self.solver.max_halvings,
            imperfection: self
                .imperfection
                .as_ref()
                .map(ImperfectionSpec::imperfection),
            predictor: self.solver.predictor,
            ..crate::shell::loading::StepOptions::default()
        }
    }

    /// Build the tube: walls of the relaxed-sheet lattice `a0`, mesh and vdW as specified.
    pub fn build(&self, rebo: &Rebo, a0: f64, path: &Path) -> Result<Tube, SceneError> {
        let build_err = |message: String| SceneError::Build {
            path: path.to_owned(),
            message,
        };
        let walls = (0..self.walls.len())
            .map(|i| {
                let [n, m] = self.walls[i];
                let ed = EnergyDensity::new(
                    rebo.clone(),
                    ReferenceLattice::new(a0, Chirality::new(n, m)),
                )
                .with_shift_tolerance(SHELL_SHIFT_TOL);
                Wall::new(ed, self.mesh_of(i, a0))
                    .map_err(|e| build_err(format!("wall {i} ({n},{m}): {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let vdw = match (&self.vdw, self.lennard_jones()) {
            (Some(v), Some(law)) => Some(VdwSettings {
                law: law.map_err(|e| build_err(format!("vdw: {e}")))?,
                pairs: v.pairs.clone(),
                model: v.model,
                quadrature: v.quadrature,
                sample_spacing_a: v.sample_spacing_a,
                skin_a: v.skin_a,
            }),
            _ => None,
        };
        let tube = Tube::new(walls, vdw).map_err(|e| build_err(e.to_string()))?;
        match self.bridge_settings(path)? {
            Some(b) => tube.with_bridges(b).map_err(|e| build_err(e.to_string())),
            None => Ok(tube),
        }
    }

    /// The tube of the vdW audit `audit` ([`VdwSpec::audit`]): the same walls, mesh (so the
    /// same DOF layout) and bridges with the audit's vdW model.
    pub fn build_audit(
        &self,
        audit: &VdwAuditSpec,
        rebo: &Rebo,
        a0: f64,
        path: &Path,
    ) -> Result<Tube, SceneError> {
        let mut scene = self.clone();
        if let Some(v) = &mut scene.vdw {
            v.model = audit.model;
            v.quadrature = audit.quadrature;
            v.sample_spacing_a = audit.sample_spacing_a;
            v.audit = None;
        }
        scene.build(rebo, a0, path)
    }

    /// The bridge settings of the scene with their law resolved (see the module docs).
    pub fn bridge_settings(&self, path: &Path) -> Result<Option<BridgeSettings>, SceneError> {
        let Some(b) = &self.bridges else {
            return Ok(None);
        };
        let value_err = |message: String| SceneError::Value {
            path: path.to_owned(),
            field: "bridges.params".into(),
            value: format!("{:?}", b.params),
            message,
        };
        let file_law =
            |file: &Path, plain: bool| -> Result<(BridgeLaw, String, String), SceneError> {
                let (params, sha) = BridgeParamsFile::load_with_sha256(file)
                    .map_err(|e| value_err(e.to_string()))?;
                let p = params.bridges.get(&b.kind).ok_or_else(|| {
                    value_err(format!(
                        "{} has no `{}` law; run `make calibrate` (or name a file that has one)",
                        file.display(),
                        b.kind
                    ))
                })?;
                let mut law = p.law();
                if plain {
                    law.r0_a = p.gap_a;
                    law.k_r_ev_per_a2 = p.plain_curvature.k_r_ev_per_a2;
                }
                Ok((law, file.display().to_string(), sha))
            };
        let (law, file, sha) = match b.params.as_str() {
            "paper" => {
                let (row, _) = crate::calibration::table1::reference_for(b.kind);
                (row.law(), None, None)
            }
            "calibrated" | "plain_curvature" => {
                let file = calibrated_params_path(path).ok_or_else(|| {
                    value_err(
                        "calibration/bridge_params.json not found (looked in the working directory and beside the scene's directory); run `make calibrate` or set CNTQC_BRIDGE_PARAMS".into(),
                    )
                })?;
                let (law, f, s) = file_law(&file, b.params == "plain_curvature")?;
                (law, Some(f), Some(s))
            }
            other => {
                let p = Path::new(other);
                let file = if p.is_absolute() {
                    p.to_owned()
                } else {
                    path.parent().unwrap_or(Path::new(".")).join(p)
                };
                let (law, f, s) = file_law(&file, false)?;
                (law, Some(f), Some(s))
            }
        };
        crate::shell::bridge::check_law(&law).map_err(|e| value_err(e.to_string()))?;
        let pairs = match &b.pairs {
            Some(p) => p.iter().map(|&[i, o]| (i, o)).collect(),
            None => (1..self.walls.len()).map(|i| (i - 1, i)).collect(),
        };
        Ok(Some(BridgeSettings {
            kind: b.kind,
            law,
            density: b.density,
            pairs,
            quadrature: b.quadrature,
            sites: b.sites.clone(),
            params: b.params.clone(),
            params_file: file,
            params_sha256: sha,
        }))
    }
}
