//! Helpers shared by the command-line tests: run the `radsurf` binary, read its JSON.
#![allow(dead_code)]

use std::process::{Command, Output};

/// Runs `radsurf` with `args`.
pub fn radsurf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_radsurf"))
        .args(args)
        .output()
        .expect("run radsurf")
}

/// Runs `radsurf` with `args`, requires success, and parses its one JSON object.
pub fn json(args: &[&str]) -> serde_json::Value {
    let out = radsurf(args);
    assert!(
        out.status.success(),
        "radsurf {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// The shipped scenarios the tests run, in `deploy/scenarios`.
pub const SHIPPED: [&str; 5] = [
    "default",
    "hexagon",
    "weak_strong",
    "close_pair",
    "long_strip",
];

/// The path of shipped scenario `name`.
pub fn shipped(name: &str) -> String {
    format!(
        "{}/../../deploy/scenarios/{name}.toml",
        env!("CARGO_MANIFEST_DIR")
    )
}
