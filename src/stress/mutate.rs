//! Malformed scenes: one defect applied to a valid scene. Every mutation here makes a scene
//! that must be rejected, so an accepted one is a gap in the scene checks.

use serde_json::{json, Value};

/// Apply one defect, chosen by `below(n)` (uniform in 0..n), to the valid scene `base`;
/// returns the scene text and a description of the defect.
pub fn malformed(below: &mut dyn FnMut(usize) -> usize, mut base: Value) -> (String, String) {
    let text = |v: &Value| serde_json::to_string_pretty(v).expect("a JSON value serialises");
    let walls = base["walls"].as_array().map_or(1, Vec::len);
    // (JSON pointer, replacement value, description); `None` removes the field.
    let edits: Vec<(&str, Option<Value>, &str)> = vec![
        ("/name", None, "required field removed"),
        ("/walls", None, "required field removed"),
        ("/length_a", None, "required field removed"),
        ("/loading", None, "required field removed"),
        ("/loading/max_strain", None, "required field removed"),
        ("/length_a", Some(json!("sixty")), "wrong type"),
        ("/walls", Some(json!(5)), "wrong type"),
        ("/walls", Some(json!([[5]])), "wrong type"),
        ("/mesh/span_a", Some(json!([1.0])), "wrong type"),
        ("/solver/max_iterations", Some(json!(-3)), "wrong type"),
        (
            "/solver/preconditioner",
            Some(json!("ilu")),
            "unknown variant",
        ),
        ("/vdw/model", Some(json!("fast")), "unknown variant"),
        ("/loading/kind", Some(json!("tension")), "unknown variant"),
        ("/potential/cutoff", Some(json!("mtb")), "unknown variant"),
        ("/colour", Some(json!("red")), "unknown field"),
        ("/mesh/spans", Some(json!(4)), "unknown field"),
        ("/length_a", Some(json!(0.0)), "non-physical value"),
        ("/length_a", Some(json!(-20.0)), "non-physical value"),
        ("/mesh/span_a", Some(json!(0.0)), "non-physical value"),
        ("/mesh/span_a", Some(json!(1e-4)), "too many DOFs"),
        (
            "/mesh/quadrature",
            Some(json!([0, 2])),
            "non-physical value",
        ),
        (
            "/mesh/quadrature",
            Some(json!([2, 99])),
            "non-physical value",
        ),
        ("/mesh/min_columns", Some(json!(2)), "non-physical value"),
        ("/mesh/axial_spans", Some(json!(0)), "non-physical value"),
        ("/mesh/end_span_a", Some(json!(-1.0)), "non-physical value"),
        ("/mesh/end_zone_a", Some(json!(1e9)), "non-physical value"),
        (
            "/mesh/columns",
            Some(json!(vec![8; walls + 1])),
            "one entry per wall",
        ),
        ("/walls", Some(json!([[1, 0]])), "wall too small"),
        ("/walls", Some(json!([[0, 0]])), "chiral indices"),
        ("/walls", Some(json!([[3, 5]])), "chiral indices"),
        (
            "/walls",
            Some(json!([[10, 10], [5, 5]])),
            "walls not ordered",
        ),
        ("/walls", Some(json!([])), "no wall"),
        (
            "/loading/max_strain",
            Some(json!(0.0)),
            "non-physical value",
        ),
        (
            "/loading/max_strain",
            Some(json!(0.7)),
            "non-physical value",
        ),
        (
            "/loading/max_strain",
            Some(json!(-0.01)),
            "non-physical value",
        ),
        ("/loading/steps", Some(json!(0)), "non-physical value"),
        (
            "/boundary/clamped_rows",
            Some(json!(0)),
            "non-physical value",
        ),
        ("/boundary/clamped_rows", Some(json!(500)), "no free row"),
        (
            "/imperfection",
            Some(json!({"amplitude_a": -0.1})),
            "non-physical value",
        ),
        (
            "/solver/gradient_rms_tolerance_ev_per_a",
            Some(json!(0.0)),
            "non-physical value",
        ),
        (
            "/solver/relax_tolerance_ev_per_a",
            Some(json!(-1e-5)),
            "non-physical value",
        ),
        ("/solver/memory", Some(json!(0)), "non-physical value"),
        (
            "/solver/refresh_preconditioner_after",
            Some(json!(0)),
            "non-physical value",
        ),
        (
            "/solver/predictor",
            Some(json!("quadratic")),
            "unknown variant",
        ),
        (
            "/solver/max_iterations",
            Some(json!(0)),
            "non-physical value",
        ),
        (
            "/vdw",
            Some(json!({"r_on_a": 11.0, "r_cut_a": 10.0})),
            "taper past the cutoff",
        ),
        ("/vdw", Some(json!({"skin_a": -1.0})), "non-physical value"),
        (
            "/vdw",
            Some(json!({"eta_ev_a6": -15.2})),
            "non-physical value",
        ),
        (
            "/vdw",
            Some(json!({"quadrature": [0, 3]})),
            "non-physical value",
        ),
        (
            "/vdw",
            Some(json!({"sample_spacing_a": 0.01})),
            "non-physical value",
        ),
        (
            "/vdw",
            Some(json!({"audit": {"quadrature": [3, 0]}})),
            "non-physical value",
        ),
        (
            "/vdw",
            Some(
                json!({"audit": {"model": "exact", "relax": true, "gradient_rms_tolerance_ev_per_a": -1e-4}}),
            ),
            "non-physical value",
        ),
        (
            "/solver/escape",
            Some(json!({"lanczos_steps": 0})),
            "non-physical value",
        ),
        (
            "/bridges",
            Some(json!({"type": "sp3", "density": -0.01, "params": "paper"})),
            "non-physical value",
        ),
        (
            "/bridges",
            Some(json!({"type": "sp3", "density": 0.5, "params": "paper"})),
            "non-physical value",
        ),
        (
            "/bridges",
            Some(json!({"type": "sp4", "density": 0.01, "params": "paper"})),
            "unknown variant",
        ),
        (
            "/bridges",
            Some(json!({"type": "sp3", "density": 0.01, "params": "no/such/file.json"})),
            "missing parameter file",
        ),
        (
            "/bridges",
            Some(json!({"type": "sp3", "density": 0.01, "params": "paper", "pairs": [[1, 0]]})),
            "non-physical value",
        ),
        (
            "/output/samples_per_span",
            Some(json!(0)),
            "non-physical value",
        ),
        ("/name", Some(json!("../escape")), "unsafe name"),
        ("/name", Some(json!("")), "unsafe name"),
    ];
    // One choice in eight: the text cut short instead of an edit.
    let n = edits.len();
    let k = below(n + n / 7);
    if k >= n {
        let full = text(&base);
        // Cut strictly before the closing brace, at a character boundary.
        let mut cut = below(full.len() - 1);
        while !full.is_char_boundary(cut) {
            cut -= 1;
        }
        return (
            full[..cut].to_string(),
            format!("text truncated at byte {cut} of {}", full.len()),
        );
    }
    let (pointer, value, what) = &edits[k];
    let (parent, key) = pointer.rsplit_once('/').expect("pointers start with /");
    let description = match value {
        Some(v) => format!("{what}: {} = {v}", &pointer[1..]),
        None => format!("{what}: {}", &pointer[1..]),
    };
    let target = if parent.is_empty() {
        Some(&mut base)
    } else {
        // A nested edit on a section that is off (null) creates the section.
        if base.pointer(parent).is_none_or(Value::is_null) {
            base[&parent[1..]] = json!({});
        }
        base.pointer_mut(parent)
    };
    if let Some(Value::Object(map)) = target {
        match value {
            Some(v) => {
                map.insert(key.to_string(), v.clone());
            }
            None => {
                map.remove(key);
            }
        }
    }
    // Bridges need two walls; on a single wall they are rejected for that reason alone,
    // which would not test the defect: such edits get a second wall.
    if pointer.starts_with("/bridges") && walls < 2 {
        base["walls"] = json!([[5, 5], [10, 10]]);
    }
    (text(&base), description)
}
