//! The built `umbractl` binary: exit codes and messages of the paths that need no daemon.
//! (Runs against the real bus under the default root, in a domain no daemon uses.)

use std::process::{Command, Output};

fn umbractl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_umbractl"))
        .args(args)
        .output()
        .expect("umbractl runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A domain no daemon runs in. Fixed rather than unique per run: iceoryx2 keeps a small
/// management segment per domain in /dev/shm, and unique names would leave one per run.
fn empty_domain() -> String {
    "umbractl-test-no-daemon".to_string()
}

#[test]
fn status_and_devices_without_a_daemon_exit_2() {
    let domain = empty_domain();
    for command in ["status", "devices"] {
        let out = umbractl(&["--domain", &domain, command, "--format", "json"]);
        assert_eq!(out.status.code(), Some(2), "{command}: {}", stderr(&out));
        assert_eq!(
            stderr(&out),
            format!(
                "umbractl: no umbrad running in bus domain \"{domain}\" (root {})\n",
                umbra_msg::DEFAULT_ROOT
            )
        );
        assert!(out.stdout.is_empty());
    }
}

#[test]
fn route_requests_without_a_daemon_exit_2() {
    let domain = empty_domain();
    for args in [
        &["route", "show"][..],
        &["route", "show", "--format", "json"],
        &["route", "skip"],
        &["route", "clear"],
        &["pause"],
        &["resume"],
    ] {
        let out = umbractl(&[&["--domain", domain.as_str()][..], args].concat());
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert_eq!(
            stderr(&out),
            format!(
                "umbractl: no umbrad running in bus domain \"{domain}\" (root {})\n",
                umbra_msg::DEFAULT_ROOT
            )
        );
        assert!(out.stdout.is_empty());
    }
}

#[test]
fn a_route_file_that_cannot_be_read_exits_65_naming_it_even_without_a_daemon() {
    let domain = empty_domain();
    let out = umbractl(&["--domain", &domain, "route", "load", "/nonexistent.gpx"]);
    assert_eq!(out.status.code(), Some(65), "{}", stderr(&out));
    assert_eq!(
        stderr(&out),
        "umbractl: /nonexistent.gpx: cannot read: No such file or directory (os error 2)\n"
    );
    assert!(out.stdout.is_empty());
    // A good file gets as far as the bus: no daemon there.
    let path = std::env::temp_dir().join(format!("umbractl-cli-{}.gpx", std::process::id()));
    std::fs::write(&path, "<gpx/>").expect("temp file");
    let out = umbractl(&[
        "--domain",
        &domain,
        "route",
        "load",
        &path.to_string_lossy(),
    ]);
    let _ = std::fs::remove_file(&path);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
}

#[test]
fn usage_errors_exit_64() {
    let out = umbractl(&["watch", "gps", "sonar"]);
    assert_eq!(out.status.code(), Some(64));
    assert!(
        stderr(&out).contains(
            "[possible values: gps, position, obstacles, laser, view, guidance, devices, odometry, imu, sim_truth]"
        ),
        "{}",
        stderr(&out)
    );
    let out = umbractl(&["--domain", "bad/domain", "status"]);
    assert_eq!(out.status.code(), Some(64));
    assert!(stderr(&out).contains("bad/domain"));
    assert_eq!(umbractl(&["frobnicate"]).status.code(), Some(64));
    assert_eq!(umbractl(&["route"]).status.code(), Some(64));
    assert_eq!(umbractl(&["route", "load"]).status.code(), Some(64));
}

#[test]
fn a_broken_config_file_exits_78_naming_it() {
    let path = std::env::temp_dir().join(format!("umbractl-cli-{}.toml", std::process::id()));
    std::fs::write(&path, "[bus]\ndomain = \"has space\"\n").expect("temp file");
    let file = path.to_string_lossy().into_owned();
    let out = umbractl(&["--config", &file, "status"]);
    let _ = std::fs::remove_file(&path);
    assert_eq!(out.status.code(), Some(78));
    assert!(
        stderr(&out).starts_with(&format!("{file}:2:10: bus domain \"has space\"")),
        "{}",
        stderr(&out)
    );
}

#[test]
fn help_exits_0_and_documents_the_exit_codes() {
    let out = umbractl(&["--help"]);
    assert_eq!(out.status.code(), Some(0));
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(help.contains("EXIT CODES:") && help.contains("78  the config file"));
    assert!(help.contains("65  route load:") && help.contains("69  the daemon takes no route"));
}
