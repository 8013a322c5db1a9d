//! rliable's statistics against fixtures written by rliable 1.2.0 itself
//! (scripts/rliable_fixtures.py; tests/fixtures/RLIABLE-RECIPE.md says how it draws).
//!
//! Point estimates: equal to rliable's to 1e-12 (IQM sums in np.partition's unspecified order,
//! the rest is exact). Intervals in the exact mode (NumPy's MT19937 index stream): the same.

mod common;

use savo::report::rliable::{
    Indices, Scores, aggregates, improvement_estimate, interval_estimates,
    probability_of_improvement, profile,
};
use serde_json::Value;

fn fixtures() -> Value {
    let text = std::fs::read_to_string("tests/fixtures/rliable.json").unwrap();
    serde_json::from_str(&text).unwrap()
}

fn scores(v: &Value) -> Scores {
    let rows: Vec<Vec<f64>> = v.as_array().unwrap().iter().map(common::floats).collect();
    Scores::from_rows(&rows)
}

/// A case's methods, in the order rliable saw them.
fn methods(case: &Value) -> Vec<&str> {
    case["methods"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap())
        .collect()
}

fn close(label: &str, got: &[f64], want: &[f64], tolerance: f64) {
    assert_eq!(got.len(), want.len(), "{label}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= tolerance,
            "{label}[{i}]: {g} against rliable's {w}"
        );
    }
}

#[test]
fn point_estimates_equal_rliables() {
    let fixtures = fixtures();
    let taus = common::floats(&fixtures["meta"]["tau"]);
    for (name, case) in fixtures["cases"].as_object().unwrap() {
        let methods = methods(case);
        for m in &methods {
            let x = scores(&case["scores"][m]);
            let want = common::floats(&case["aggregates"]["point"][m]);
            close(
                &format!("{name} {m} aggregates"),
                &aggregates(&x),
                &want,
                1e-12,
            );
            let want = common::floats(&case["performance_profile"]["point"][m]);
            close(
                &format!("{name} {m} profile"),
                &profile(&x, &taus),
                &want,
                0.0,
            );
        }
        let a = scores(&case["scores"]["A"]);
        for pair in ["A_B", "A_C"] {
            let other = scores(&case["scores"][&pair[2..]]);
            let want = case["probability_of_improvement"]["point"][pair]
                .as_f64()
                .unwrap();
            assert_eq!(
                probability_of_improvement(&a, &other),
                want,
                "{name} {pair}"
            );
        }
    }
}

#[test]
fn the_exact_mode_draws_rliables_indices_and_intervals() {
    let fixtures = fixtures();
    let reps = fixtures["meta"]["reps"].as_u64().unwrap() as usize;
    let seed = fixtures["meta"]["seed"].as_u64().unwrap() as u32;
    let taus = common::floats(&fixtures["meta"]["tau"]);
    // The first resamples rliable drew for case `basic`, method A.
    let basic = &fixtures["cases"]["basic"];
    let a = scores(&basic["scores"]["A"]);
    let mut indices = Indices::new(true, seed);
    let drawn = &fixtures["index_stream"]["stratified_A_then_B"];
    for rep in drawn.as_array().unwrap().iter().take(3) {
        for row in rep.as_array().unwrap() {
            for want in row.as_array().unwrap() {
                assert_eq!(indices.below(a.runs), want.as_u64().unwrap() as usize);
            }
        }
    }
    for (name, case) in fixtures["cases"].as_object().unwrap() {
        let methods = methods(case);
        // One stream per call over the methods in order, as after np.random.seed(seed).
        let mut aggregate_indices = Indices::new(true, seed);
        let mut profile_indices = Indices::new(true, seed);
        for m in &methods {
            let x = scores(&case["scores"][m]);
            let got = interval_estimates(&x, aggregates, reps, &mut aggregate_indices);
            let ci = &case["aggregates"]["ci"];
            let low: Vec<f64> = got.iter().map(|i| i.low).collect();
            let high: Vec<f64> = got.iter().map(|i| i.high).collect();
            close(
                &format!("{name} {m} low"),
                &low,
                &common::floats(&ci[m]["lower"]),
                1e-12,
            );
            close(
                &format!("{name} {m} high"),
                &high,
                &common::floats(&ci[m]["upper"]),
                1e-12,
            );
            let got = interval_estimates(&x, |s| profile(s, &taus), reps, &mut profile_indices);
            let ci = &case["performance_profile"]["ci"];
            let low: Vec<f64> = got.iter().map(|i| i.low).collect();
            let high: Vec<f64> = got.iter().map(|i| i.high).collect();
            close(
                &format!("{name} {m} profile low"),
                &low,
                &common::floats(&ci[m]["lower"]),
                0.0,
            );
            close(
                &format!("{name} {m} profile high"),
                &high,
                &common::floats(&ci[m]["upper"]),
                0.0,
            );
        }
        let a = scores(&case["scores"]["A"]);
        let mut indices = Indices::new(true, seed);
        for pair in ["A_B", "A_C"] {
            let other = scores(&case["scores"][&pair[2..]]);
            let got = improvement_estimate(&a, &other, reps, &mut indices);
            let want = common::floats(&case["probability_of_improvement"]["ci"][pair]);
            close(
                &format!("{name} {pair} ci"),
                &[got.low, got.high],
                &want,
                0.0,
            );
        }
    }
}

#[test]
fn the_default_generator_gives_other_but_similar_intervals() {
    let fixtures = fixtures();
    let basic = &fixtures["cases"]["basic"];
    let x = scores(&basic["scores"]["A"]);
    let own = interval_estimates(&x, aggregates, 2000, &mut Indices::new(false, 42));
    let exact = interval_estimates(&x, aggregates, 2000, &mut Indices::new(true, 42));
    assert_ne!(own, exact, "the default does not draw NumPy's stream");
    for (o, e) in own.iter().zip(&exact) {
        assert_eq!(o.point, e.point);
        let width = e.high - e.low;
        assert!(
            (o.low - e.low).abs() < 0.25 * width + 1e-12,
            "{o:?} vs {e:?}"
        );
        assert!(
            (o.high - e.high).abs() < 0.25 * width + 1e-12,
            "{o:?} vs {e:?}"
        );
    }
}
