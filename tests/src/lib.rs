//! The harness of umbra's end-to-end tests: ptys that stand in for serial devices, the real
//! `umbrad` and `umbractl` binaries as child processes, each test on a bus domain of its own
//! under a scratch directory, and NMEA sentence builders.
//!
//! Every wait here has a deadline, and a test that misses one fails with what it saw instead of
//! hanging.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A built binary of the workspace (`umbrad`, `umbractl`), next to the test executable.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test executable lives in target/<profile>/deps");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is not built: run the tests with `cargo test --workspace`",
        path.display()
    );
    path
}

/// A release build of one of the workspace's binaries (`target/release/<name>`), for the runs
/// whose figures need the optimised code (the shipped scenarios with cameras: a debug build
/// renders and solves their frames some twenty times slower). The README's test command
/// builds them first.
pub fn release_binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/release/<name>
    let target = exe
        .parent()
        .and_then(Path::parent)
        .and_then(Path::parent)
        .expect("test executable lives in target/<profile>/deps");
    let path = target.join("release").join(name);
    assert!(
        path.exists(),
        "{} is not built: run `cargo build --release -p umbrad -p umbra-sim` first (the \
         README's test command does)",
        path.display()
    );
    path
}

/// Waits for a `umbra-sim run` to end: its exit code and the summary it wrote to `summary`.
pub fn sim_summary(
    sim: &mut Proc,
    summary: &Path,
    limit: Duration,
) -> (Option<i32>, serde_json::Value) {
    let code = sim.wait_exit(limit);
    let text = std::fs::read_to_string(summary)
        .unwrap_or_else(|e| panic!("no summary ({e}); output:\n{}", sim.seen.join("\n")));
    (code, serde_json::from_str(&text).expect("summary JSON"))
}

/// Runs `umbra-sim run SCENARIO --max` on the release binaries in `scratch`'s domain (and a
/// bus root under it), quiet, with `extra` arguments, its summary written to `summary`: the
/// exit code and the summary, within `limit`.
pub fn release_sim_run(
    scratch: &Scratch,
    scenario: &Path,
    extra: &[&str],
    summary: &Path,
    limit: Duration,
) -> (Option<i32>, serde_json::Value) {
    let (daemon, root) = (release_binary("umbrad"), scratch.dir.join("iox"));
    let (scenario, daemon, root, summary_arg) = (
        scenario.display().to_string(),
        daemon.display().to_string(),
        root.display().to_string(),
        summary.display().to_string(),
    );
    let mut args = vec![
        "run",
        &scenario,
        "--max",
        "--daemon",
        &daemon,
        "--domain",
        &scratch.domain,
        "--bus-root",
        &root,
        "--summary-json",
        &summary_arg,
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let mut sim = Proc::spawn(&release_binary("umbra-sim"), &args, false);
    sim_summary(&mut sim, summary, limit)
}

/// The text of a scenario file whose cameras name their rigs relative to it (`"../rigs/..."`,
/// as the shipped ones do), those paths made absolute, so that the text can be changed and
/// written anywhere (a test's scratch directory).
pub fn scenario_text_anywhere(scenario: &Path) -> String {
    let text = std::fs::read_to_string(scenario)
        .unwrap_or_else(|e| panic!("reading {}: {e}", scenario.display()));
    let rigs = scenario
        .parent()
        .expect("a file in a directory")
        .join("../rigs");
    text.replace("\"../rigs/", &format!("\"{}/", rigs.display()))
}

/// The expectation `name` of a `umbra-sim` summary.
pub fn sim_expectation<'a>(summary: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    summary["expectations"]
        .as_array()
        .expect("expectations")
        .iter()
        .find(|e| e["name"] == name)
        .unwrap_or_else(|| panic!("no expectation {name}: {summary}"))
}

/// A scratch directory removed when dropped, with a bus domain unique to it; its domains'
/// shared memory is removed with it.
pub struct Scratch {
    /// The directory.
    pub dir: PathBuf,
    /// The bus domain for this test.
    pub domain: String,
    /// Further domains the test uses (under the same root), cleaned up with the first.
    others: std::sync::Mutex<Vec<String>>,
}

impl Scratch {
    /// A new scratch directory named after the test.
    pub fn new(test: &str) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let domain = format!("t{}-{n}", std::process::id());
        let dir = std::env::temp_dir().join(format!("umbra-{test}-{domain}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create scratch dir");
        Self {
            dir,
            domain,
            others: std::sync::Mutex::new(Vec::new()),
        }
    }

    /// Another domain for this test, `<domain><suffix>` under the same root, cleaned up with
    /// the scratch directory.
    pub fn other_domain(&self, suffix: &str) -> String {
        let domain = format!("{}{suffix}", self.domain);
        if let Ok(mut others) = self.others.lock() {
            others.push(domain.clone());
        }
        domain
    }

    /// The `[bus]` section for this test's domain and root.
    pub fn bus_toml(&self) -> String {
        format!(
            "[bus]\ndomain = \"{}\"\nroot = \"{}\"\nrefresh_ms = 10\n",
            self.domain,
            self.dir.join("iox").display()
        )
    }

    /// Writes a file in the scratch directory and returns its path.
    pub fn write(&self, name: &str, contents: &str) -> PathBuf {
        let path = self.dir.join(name);
        std::fs::write(&path, contents).expect("write scratch file");
        path
    }
}

impl Scratch {
    /// This test's bus.
    pub fn bus(&self) -> umbra_msg::BusConfig {
        umbra_msg::BusConfig {
            domain: self.domain.clone(),
            root: self.dir.join("iox"),
            ..umbra_msg::BusConfig::default()
        }
    }

    /// The shared-memory files of this test's bus domain (`/dev/shm/<domain>_...`).
    pub fn shm_files(&self) -> Vec<String> {
        let prefix = format!("{}_", self.domain);
        std::fs::read_dir("/dev/shm")
            .map(|entries| {
                entries
                    .filter_map(|e| e.ok())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|name| name.starts_with(&prefix))
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Removes what is left of this test's bus once no process of the test uses it any more:
    /// the resources of nodes whose process was killed (iceoryx2's own stale-node cleanup),
    /// then the domain's node counter, which iceoryx2 keeps for the domain's lifetime.
    pub fn clean_bus(&self) {
        let others = self.others.lock().map(|o| o.clone()).unwrap_or_default();
        for domain in std::iter::once(self.domain.clone()).chain(others) {
            clean_domain(&umbra_msg::BusConfig {
                domain,
                root: self.dir.join("iox"),
                ..umbra_msg::BusConfig::default()
            });
        }
    }
}

/// See [`Scratch::clean_bus`].
fn clean_domain(bus: &umbra_msg::BusConfig) {
    // SAFETY: only this test uses its domain, and its processes are gone (they are dropped
    // before the scratch directory that names the domain).
    unsafe { umbra_msg::remove_domain(bus) };
}

impl Drop for Scratch {
    fn drop(&mut self) {
        self.clean_bus();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A pseudo-terminal: the test writes to the master, the daemon opens the slave as its
/// "serial port" (the daemon library's [`umbrad::pty::Pty`], which fails the test when it
/// cannot do what is asked).
pub struct Pty {
    pty: umbrad::pty::Pty,
    /// The slave's path (`/dev/pts/N`).
    pub path: PathBuf,
}

impl Pty {
    /// Opens a new pty pair with the slave in raw mode (no echo, no line editing).
    pub fn open() -> Pty {
        let pty = umbrad::pty::Pty::open().unwrap_or_else(|e| panic!("{e}"));
        let path = pty.path().to_path_buf();
        Pty { pty, path }
    }

    /// Writes bytes as the device would send them.
    pub fn send(&mut self, bytes: &[u8]) {
        self.pty
            .master()
            .write_all(bytes)
            .expect("write to pty master");
    }

    /// What the daemon wrote to the slave (commands to the device), waiting up to `timeout`
    /// for the first byte; empty when nothing came.
    pub fn read_some(&mut self, timeout: Duration) -> Vec<u8> {
        use std::io::Read;
        if !self.pty.readable_within(timeout) {
            return Vec::new();
        }
        let mut buf = [0u8; 256];
        match self.pty.master().read(&mut buf) {
            Ok(n) => buf[..n].to_vec(),
            Err(_) => Vec::new(),
        }
    }

    /// Writes what fits without blocking (nobody may be reading the slave any more); returns
    /// how many bytes were taken.
    pub fn try_send(&mut self, bytes: &[u8]) -> usize {
        self.pty.nonblocking().expect("pty master non-blocking");
        match self.pty.master().write(bytes) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => 0,
            Err(e) => panic!("write to pty master: {e}"),
        }
    }
}

/// A child process whose output lines are collected by a thread, killed when dropped.
pub struct Proc {
    /// The child.
    pub child: Child,
    lines: mpsc::Receiver<String>,
    /// Every line seen so far (for failure messages).
    pub seen: Vec<String>,
    /// Lines before this index happened before the last [`Proc::mark`].
    mark: usize,
}

impl Proc {
    /// Starts `program` with `args`; collects stdout lines when `stdout` is true, else stderr.
    pub fn spawn(program: &Path, args: &[&str], collect_stdout: bool) -> Proc {
        Self::spawn_with_env(program, args, &[], collect_stdout)
    }

    /// Like [`Proc::spawn`], with extra environment variables.
    pub fn spawn_with_env(
        program: &Path,
        args: &[&str],
        env: &[(&str, &str)],
        collect_stdout: bool,
    ) -> Proc {
        let mut cmd = Command::new(program);
        cmd.args(args).stdin(Stdio::null());
        for (k, v) in env {
            cmd.env(k, v);
        }
        if collect_stdout {
            cmd.stdout(Stdio::piped()).stderr(Stdio::inherit());
        } else {
            cmd.stdout(Stdio::null()).stderr(Stdio::piped());
        }
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {}: {e}", program.display()));
        let (tx, rx) = mpsc::channel();
        let reader: Box<dyn std::io::Read + Send> = if collect_stdout {
            Box::new(child.stdout.take().expect("piped stdout"))
        } else {
            Box::new(child.stderr.take().expect("piped stderr"))
        };
        std::thread::spawn(move || {
            for line in BufReader::new(reader).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Proc {
            child,
            lines: rx,
            seen: Vec::new(),
            mark: 0,
        }
    }

    /// The next line, or None at the deadline or when the stream ends.
    pub fn next_line(&mut self, timeout: Duration) -> Option<String> {
        let line = self.lines.recv_timeout(timeout).ok()?;
        self.seen.push(line.clone());
        Some(line)
    }

    /// Marks "now": later waits only match lines that arrive after this call. Call it right
    /// before acting on the system (unplugging, restarting, ...).
    pub fn mark(&mut self) {
        while let Ok(line) = self.lines.try_recv() {
            self.seen.push(line);
        }
        self.mark = self.seen.len();
    }

    /// Waits for a line satisfying `pred` among those since the last [`Proc::mark`] (in any
    /// order: a subscriber of several topics prints each wake-up's samples topic by topic);
    /// panics with everything seen if none comes in time.
    pub fn wait_for(
        &mut self,
        timeout: Duration,
        what: &str,
        pred: impl Fn(&str) -> bool,
    ) -> String {
        if let Some(line) = self.seen[self.mark..].iter().find(|l| pred(l)) {
            return line.clone();
        }
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.next_line(left) {
                Some(line) if pred(&line) => return line,
                Some(_) => continue,
                None => panic!(
                    "timed out after {timeout:?} waiting for {what}; saw:\n{}",
                    self.seen.join("\n")
                ),
            }
        }
    }

    /// Sends a signal to the child.
    pub fn signal(&self, sig: libc::c_int) {
        // SAFETY: kill with a pid we spawned and own.
        unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
    }

    /// Waits for the child to exit, up to `timeout`; returns its exit code (None if killed by a
    /// signal), or panics if it does not exit.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<i32> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return status.code();
            }
            assert!(
                Instant::now() < deadline,
                "process did not exit within {timeout:?}; output:\n{}",
                self.seen.join("\n")
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Proc {
    /// Stops the process as systemd would: SIGTERM, and SIGKILL only if it has not exited
    /// within 3 s, so that its bus node is removed rather than left dead.
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.signal(libc::SIGTERM);
            let until = Instant::now() + Duration::from_secs(3);
            while matches!(self.child.try_wait(), Ok(None)) && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `umbrad --config FILE` and waits until it logs that it is ready.
pub fn start_daemon(config: &Path) -> Proc {
    start_daemon_with(config, &[])
}

/// Starts `umbrad --config FILE ARGS...` and waits until it logs that it is ready.
pub fn start_daemon_with(config: &Path, args: &[&str]) -> Proc {
    start_daemon_binary(&binary("umbrad"), config, args)
}

/// Starts the daemon binary `umbrad` (a build of another commit, for a benchmark's side by
/// side run) with `--config FILE ARGS...` and waits until it logs that it is ready.
pub fn start_daemon_binary(umbrad: &Path, config: &Path, args: &[&str]) -> Proc {
    let config = config.to_string_lossy();
    let mut all = vec!["--config", &config];
    all.extend_from_slice(args);
    let mut daemon = Proc::spawn(umbrad, &all, false);
    daemon.wait_for(Duration::from_secs(20), "umbrad ready", |l| {
        l.contains("ready")
    });
    daemon
}

/// Starts `umbractl --config FILE ARGS...` collecting its stdout.
pub fn start_ctl(config: &Path, args: &[&str]) -> Proc {
    let mut all = vec!["--config", config.to_str().expect("utf-8 path")];
    all.extend_from_slice(args);
    Proc::spawn(&binary("umbractl"), &all, true)
}

/// Runs `umbractl --config FILE ARGS...` to completion: (exit code, stdout, stderr).
pub fn run_ctl(config: &Path, args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(binary("umbractl"))
        .arg("--config")
        .arg(config)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("run umbractl");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `$BODY*HH\r\n` with the NMEA checksum of BODY.
pub fn nmea(body: &str) -> String {
    let sum = body.bytes().fold(0u8, |acc, b| acc ^ b);
    format!("${body}*{sum:02X}\r\n")
}

/// A scripted receiver: one epoch per call at a given time of day, position moving north.
#[derive(Debug, Clone)]
pub struct Receiver {
    /// Satellites used.
    pub sats: u32,
    /// HDOP.
    pub hdop: f64,
    /// GGA quality.
    pub quality: u32,
    /// RMC status `A` or `V`.
    pub rmc_status: char,
}

impl Default for Receiver {
    fn default() -> Self {
        Self {
            sats: 9,
            hdop: 0.9,
            quality: 1,
            rmc_status: 'A',
        }
    }
}

impl Receiver {
    /// The latitude, degrees, of epoch `n` (north by 1e-5° per epoch from 48.1173°).
    pub fn lat_deg(n: u32) -> f64 {
        48.1173 + f64::from(n) * 1e-5
    }

    /// The longitude, degrees, of every epoch (11.5167° E).
    pub const LON_DEG: f64 = 11.516_666_666_666_667;

    /// The sentences of epoch `n` (UTC 12:00:00 + n s on 2026-03-05): GGA, GSA, RMC.
    pub fn epoch(&self, n: u32) -> String {
        let secs = 12 * 3600 + n;
        let time = format!("{:02}{:02}{:02}.00", secs / 3600, secs / 60 % 60, secs % 60);
        let lat = Self::lat_deg(n);
        let lat_min = (lat - 48.0) * 60.0;
        let lat_field = format!("48{lat_min:07.4}");
        let gga = nmea(&format!(
            "GPGGA,{time},{lat_field},N,01131.0000,E,{},{:02},{:.1},545.4,M,46.9,M,,",
            self.quality, self.sats, self.hdop
        ));
        let gsa = nmea(&format!(
            "GPGSA,A,3,04,05,09,12,24,25,29,31,02,,,,1.8,{:.1},1.1",
            self.hdop
        ));
        let rmc = nmea(&format!(
            "GPRMC,{time},{},{lat_field},N,01131.0000,E,1.944,84.4,050326,003.1,W",
            self.rmc_status
        ));
        format!("{gga}{gsa}{rmc}")
    }
}

/// Parses one JSON line of `umbractl --format json`.
pub fn json(line: &str) -> serde_json::Value {
    serde_json::from_str(line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nmea_checksums_match_a_known_sentence() {
        // From the NMEA 0183 standard's GGA example.
        assert_eq!(
            nmea("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
            "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n"
        );
    }

    #[test]
    fn scripted_epochs_encode_the_expected_position() {
        let e = Receiver::default().epoch(1);
        assert!(
            e.starts_with("$GPGGA,120001.00,4807.0386,N,01131.0000,E,1,09,0.9,"),
            "{e}"
        );
        assert!(e.contains("$GPRMC,120001.00,A,4807.0386,N"), "{e}");
    }
}
