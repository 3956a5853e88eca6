//! A test domain leaves nothing behind in `/dev/shm`: the daemon and its clients remove their
//! nodes and services when they stop, and the harness removes what killed processes left and
//! the domain's node counter ([`Scratch::clean_bus`]).

use std::time::Duration;

use umbra_tests::{start_ctl, start_daemon, Scratch};

fn config(scratch: &Scratch) -> std::path::PathBuf {
    let log = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/replay/ublox-neo-m9n-nmea.log");
    scratch.write(
        "umbrad.toml",
        &format!(
            "{}[gps]\nreplay = \"{}\"\n",
            scratch.bus_toml(),
            log.display()
        ),
    )
}

#[test]
fn a_stopped_daemon_and_client_leave_only_the_node_counter_and_cleaning_removes_it() {
    let scratch = Scratch::new("cleanup-stop");
    let config = config(&scratch);
    let daemon = start_daemon(&config);
    let mut watch = start_ctl(&config, &["watch", "gps", "--format", "json"]);
    assert!(
        watch.next_line(Duration::from_secs(10)).is_some(),
        "no sample"
    );
    assert!(!scratch.shm_files().is_empty(), "the bus lives in /dev/shm");
    // SIGTERM, as systemd stops them.
    drop(watch);
    drop(daemon);
    let left = scratch.shm_files();
    assert!(
        left.len() == 1 && left[0].ends_with(".global_mgmt"),
        "a clean stop left more than iceoryx2's node counter: {left:?}"
    );
    scratch.clean_bus();
    assert_eq!(scratch.shm_files(), Vec::<String>::new());
}

#[test]
fn what_killed_processes_leave_is_cleaned_up() {
    let scratch = Scratch::new("cleanup-kill");
    let config = config(&scratch);
    let daemon = start_daemon(&config);
    let mut watch = start_ctl(&config, &["watch", "gps", "--format", "json"]);
    assert!(
        watch.next_line(Duration::from_secs(10)).is_some(),
        "no sample"
    );
    watch.signal(libc::SIGKILL);
    daemon.signal(libc::SIGKILL);
    drop(watch);
    drop(daemon);
    assert!(
        scratch.shm_files().len() > 1,
        "killed processes leave their nodes"
    );
    scratch.clean_bus();
    assert_eq!(scratch.shm_files(), Vec::<String>::new());
}
