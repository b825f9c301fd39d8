//! The CI-sized subset of the stress suite (`make stress` runs 1,250 cases): the first cases
//! of the suite's seed, every family among them, must all end with a typed, explained
//! outcome; and the classifier itself is shown to flag what it must flag.

use cntqc::shell::{RelaxReport, Termination};
use cntqc::stress::{
    case, classify, run_case_alone, run_suite, Action, Case, Family, Outcome, SuiteOptions,
};

#[test]
fn a_ci_sized_sample_of_the_stress_suite_ends_explained() {
    let options = SuiteOptions {
        cases: 70,
        ..SuiteOptions::default()
    };
    let records = run_suite(&options, &|_, _, _| {}).unwrap();
    assert_eq!(records.len(), 70);
    for f in Family::ALL {
        assert!(
            records.iter().filter(|r| r.family == f).count() >= 5,
            "family {} under-sampled",
            f.name()
        );
    }
    let bad: Vec<String> = records
        .iter()
        .filter(|r| r.outcome == Outcome::Unexplained)
        .map(|r| {
            format!(
                "case {} ({}): {}; replay: cntqc stress --seed {} --only {}",
                r.index,
                r.family.name(),
                r.detail,
                options.seed,
                r.index
            )
        })
        .collect();
    assert!(bad.is_empty(), "unexplained:\n{}", bad.join("\n"));
    // Every malformed scene is refused, and its message names the file.
    for r in records.iter().filter(|r| r.family == Family::Malformed) {
        assert_eq!(r.outcome, Outcome::Rejected, "{r:?}");
        assert!(r.detail.contains("stress-case.json"), "{r:?}");
    }
    // The sample is not trivially easy: some solves end converged, some with a typed stop.
    let count = |o: Outcome| records.iter().filter(|r| r.outcome == o).count();
    assert!(count(Outcome::Converged) >= 20, "{records:#?}");
    let bridged: f64 = records
        .iter()
        .filter(|r| r.family == Family::BridgeBreak)
        .map(|r| r.bridges_broken)
        .sum();
    assert!(bridged > 0.0, "no bridge broke in the bridge cases");
}

#[test]
fn cases_are_a_function_of_seed_and_index() {
    let a = case(7, 13);
    let b = case(7, 13);
    assert_eq!(a.scene_text, b.scene_text);
    assert_eq!(a.action, b.action);
    assert_ne!(case(7, 13).scene_text, case(8, 13).scene_text);
}

#[test]
fn the_classifier_flags_an_accepted_malformed_scene() {
    // A valid scene posing as malformed: accepting it is a gap in the checks.
    let valid = case(2026, 0);
    assert!(valid.family.solves());
    let fake = Case {
        action: Action::Parse {
            mutation: "none (a valid scene)".into(),
        },
        family: Family::Malformed,
        ..valid.clone()
    };
    let r = run_case_alone(&fake).unwrap();
    assert_eq!(r.outcome, Outcome::Unexplained, "{r:?}");
    assert!(r.detail.contains("accepted"), "{r:?}");
    // Text that is not JSON at all is refused with the file named, not a panic.
    let garbage = Case {
        scene_text: "\u{0}{[".into(),
        ..fake
    };
    let r = run_case_alone(&garbage).unwrap();
    assert_eq!(r.outcome, Outcome::Rejected, "{r:?}");
    assert!(r.detail.contains("stress-case.json"), "{r:?}");
}

#[test]
fn the_classifier_flags_non_finite_results() {
    let report = RelaxReport {
        energy_ev: -12.0,
        gradient_rms_ev_per_a: 1e-6,
        free_dofs: 3,
        iterations: 4,
        restarts: 0,
        evaluations: 5,
        termination: Termination::Converged,
        preconditioner_seconds: 0.0,
        preconditioner_rebuilds: 0,
        escapes: 0,
        lowest_curvature: None,
    };
    assert_eq!(classify(&report, &[0.0, 1.0, 2.0]).0, Outcome::Converged);
    assert_eq!(
        classify(&report, &[0.0, f64::NAN, 2.0]).0,
        Outcome::Unexplained
    );
    let nan = RelaxReport {
        energy_ev: f64::NAN,
        ..report.clone()
    };
    assert_eq!(classify(&nan, &[0.0; 3]).0, Outcome::Unexplained);
    let capped = RelaxReport {
        termination: Termination::MaxIterations,
        ..report
    };
    assert_eq!(classify(&capped, &[0.0; 3]).0, Outcome::MaxIterations);
}
