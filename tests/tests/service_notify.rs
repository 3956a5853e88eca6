//! The daemon's side of systemd supervision, without systemd: a unix datagram socket stands in
//! for the service manager's `NOTIFY_SOCKET`, and the test reads what the real `umbrad` says.

use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

use umbra_tests::{binary, Proc, Pty, Scratch};

/// Collects the datagrams that arrive within `window`.
fn messages_within(sock: &UnixDatagram, window: Duration) -> Vec<String> {
    let deadline = Instant::now() + window;
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return out;
        }
        sock.set_read_timeout(Some(left)).unwrap();
        match sock.recv(&mut buf) {
            Ok(n) => out.push(String::from_utf8_lossy(&buf[..n]).into_owned()),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return out
            }
            Err(e) => panic!("notify socket: {e}"),
        }
    }
}

fn start(scratch: &Scratch, extra: &str, sock_path: &std::path::Path) -> Proc {
    let pty = Pty::open();
    let cfg = scratch.write(
        "umbrad.toml",
        &format!(
            "{}\n[gps]\ndevice = \"{}\"\n{extra}",
            scratch.bus_toml(),
            pty.path.display()
        ),
    );
    // The pty must outlive the daemon's open attempt; leaking it for the test's duration is
    // simplest (the process ends with the test).
    std::mem::forget(pty);
    let sock = sock_path.to_str().unwrap();
    Proc::spawn_with_env(
        &binary("umbrad"),
        &["--config", cfg.to_str().unwrap()],
        // 400 ms watchdog: pings every 200 ms.
        &[("NOTIFY_SOCKET", sock), ("WATCHDOG_USEC", "400000")],
        false,
    )
}

#[test]
fn ready_status_watchdog_and_stopping_reach_the_service_manager() {
    let scratch = Scratch::new("notify");
    let sock_path = scratch.dir.join("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).unwrap();
    let mut daemon = start(&scratch, "", &sock_path);

    let first = messages_within(&sock, Duration::from_secs(4));
    let ready = first.iter().position(|m| m.contains("READY=1"));
    assert!(ready.is_some(), "no READY=1 in {first:?}");
    let status: Vec<&String> = first.iter().filter(|m| m.contains("STATUS=")).collect();
    assert!(
        status
            .iter()
            .any(|m| m.trim() == "STATUS=gps: no data; position: none; devices 0/1 receiving"),
        "status lines: {status:?}"
    );
    let pings = first.iter().filter(|m| m.trim() == "WATCHDOG=1").count();
    // 4 s of 200 ms pings; a loaded machine may delay some, but they keep coming.
    assert!(pings >= 8, "only {pings} watchdog pings in 4 s: {first:?}");

    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(Duration::from_secs(5)), Some(0));
    let last = messages_within(&sock, Duration::from_millis(200));
    assert!(
        first.iter().chain(&last).any(|m| m.contains("STOPPING=1")),
        "no STOPPING=1 after SIGTERM: {last:?}"
    );
}

#[test]
fn a_stalled_core_stops_the_watchdog_pings() {
    let scratch = Scratch::new("stall");
    let sock_path = scratch.dir.join("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).unwrap();
    let mut daemon = start(
        &scratch,
        "\n[debug]\nstall_core_after_s = 1.5\n",
        &sock_path,
    );
    daemon.wait_for(Duration::from_secs(10), "the stall", |l| {
        l.contains("blocking the core loop")
    });
    // Pings already sent may still be queued; drain them, then listen for 2 s (ten periods).
    let _ = messages_within(&sock, Duration::from_millis(100));
    let after = messages_within(&sock, Duration::from_secs(2));
    assert!(
        !after.iter().any(|m| m.contains("WATCHDOG=1")),
        "the stalled daemon kept pinging: {after:?}"
    );
    assert_eq!(
        daemon.child.try_wait().unwrap(),
        None,
        "the daemon is alive, only stuck"
    );
}
