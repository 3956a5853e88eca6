//! The `umbra-sim` command line: its refusals and their exit codes, without a daemon.

use std::path::Path;
use std::process::{Command, Output};

fn umbra_sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_umbra-sim"))
        .args(args)
        .output()
        .expect("run umbra-sim")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn shipped(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config/scenarios")
        .join(name)
        .display()
        .to_string()
}

#[test]
fn a_missing_scenario_exits_2_naming_the_file() {
    let out = umbra_sim(&["run", "/nonexistent/scenario.toml", "--quiet"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).starts_with("/nonexistent/scenario.toml: "),
        "{}",
        stderr(&out)
    );
    assert!(out.stdout.is_empty());
}

#[test]
fn a_speed_out_of_range_is_a_usage_error() {
    let plain = shipped("plain.toml");
    for speed in ["0.5", "2000", "fast"] {
        let out = umbra_sim(&["run", &plain, "--speed", speed]);
        assert_eq!(out.status.code(), Some(2), "--speed {speed}");
        assert!(
            stderr(&out).contains("must be a number from 1 to 1000"),
            "{}",
            stderr(&out)
        );
    }
}

#[test]
fn a_missing_daemon_binary_exits_3_before_anything_runs() {
    let out = umbra_sim(&[
        "run",
        &shipped("plain.toml"),
        "--daemon",
        "/nonexistent/umbrad",
        "--quiet",
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("--daemon /nonexistent/umbrad: no such file"),
        "{}",
        stderr(&out)
    );
    assert!(out.stdout.is_empty());
}
