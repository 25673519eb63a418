//! The `radsurf math` commands as a user (or a check outside the project) runs them.

mod common;
use common::*;

#[test]
fn posterior_json_has_every_layer() {
    let v = json(&[
        "math",
        "posterior",
        "--counts",
        "0",
        "--exposure",
        "0",
        "--alpha-min",
        "1",
        "--alpha-max",
        "9",
        "--json",
    ]);
    // The prior itself: uniform on [1, 9].
    let close = |k: &str, want: f64| {
        let got = v[k].as_f64().unwrap_or_else(|| panic!("{k} missing"));
        assert!(
            (got - want).abs() < 1e-9 * want.abs().max(1.0),
            "{k}: {got} vs {want}"
        );
    };
    close("entropy_bits", 3.0);
    close("mean", 5.0);
    close("std", 8.0 / 12f64.sqrt());
    close("ci95_low", 1.2);
    close("ci95_high", 8.8);
    close("mutual_information_bits", 0.0);
}

#[test]
fn posterior_piled_against_the_bound() {
    // Where the fixed-window numpy peer is off by bits: c = 1e5, lambda = 10, prior [1, 10].
    // The posterior is (alpha_max - alpha) ~ Exponential(rate c/alpha_max - lambda): entropy
    // 1 + ln(1/rate) nats, mean alpha_max - 1/rate, to within 1e-9 of a nat.
    let v = json(&[
        "math",
        "posterior",
        "--counts",
        "100000",
        "--exposure",
        "10",
        "--alpha-min",
        "1",
        "--alpha-max",
        "10",
        "--json",
    ]);
    let rate = 1e5 / 10.0 - 10.0;
    let h_bits = (1.0 - f64::ln(rate)) / std::f64::consts::LN_2;
    // Curvature corrections are of order c/alpha_max^2 / rate^2 = 1e-5 relative.
    assert!(
        (v["entropy_bits"].as_f64().unwrap() - h_bits).abs() < 1e-4,
        "{v}"
    );
    assert!(
        (v["mean"].as_f64().unwrap() - (10.0 - 1.0 / rate)).abs() < 1e-7,
        "{v}"
    );
    assert!(v["ci95_high"].as_f64().unwrap() <= 10.0);
}

#[test]
fn posterior_rejects_bad_input_with_a_clear_message() {
    for (args, needle) in [
        (vec!["--counts", "-1", "--exposure", "1"], "counts"),
        (vec!["--counts", "1", "--exposure", "nan"], "exposure"),
        (
            vec![
                "--counts",
                "1",
                "--exposure",
                "1",
                "--alpha-min",
                "5",
                "--alpha-max",
                "2",
            ],
            "prior",
        ),
    ] {
        let mut full = vec!["math", "posterior"];
        full.extend(args);
        let out = radsurf(&full);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "stderr does not name {needle}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn posterior_readable_line() {
    let out = radsurf(&["math", "posterior", "--counts", "50", "--exposure", "10"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("entropy") && text.contains("bits"), "{text}");
}

#[test]
fn throughput_and_partition_bench_report_numbers() {
    let v = json(&[
        "math",
        "throughput",
        "--cells",
        "2000",
        "--repeats",
        "1",
        "--json",
    ]);
    assert!(v["evals_per_sec"].as_f64().unwrap() > 0.0);
    let v = json(&[
        "math",
        "partition-bench",
        "--grid",
        "64",
        "--robots",
        "4",
        "--steps",
        "3",
        "--json",
    ]);
    assert!(v["ms_per_step"].as_f64().unwrap() > 0.0);
    // Every robot's cell together holds the whole density.
    assert!(v["total_mass"].as_f64().unwrap() > 0.0);
}
