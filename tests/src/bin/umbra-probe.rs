//! `umbra-probe`: a stand-alone subscriber that reports when each GPS sample reaches it, for the
//! latency benchmark (`cargo bench -p umbra-tests --bench latency`).
//!
//! It runs as a process of its own, as a real client would, and prints one line per sample
//! received, flushed at once:
//!
//! ```text
//! seq mono_recv_ns lat_deg
//! ```
//!
//! `mono_recv_ns` is CLOCK_MONOTONIC ([`umbra_msg::mono_now_ns`]) read right after the sample was
//! handed over, before anything is formatted, so the line's own trip through the pipe is never
//! part of a measurement. Two sources:
//!
//! - `bus`: the `gps` topic of an umbrad. By default the probe sleeps on the topic's event
//!   service ([`umbra_msg::Subscription::next`]), which is how clients are meant to read the bus;
//!   `--spin` busy-polls instead, to show the floor of the shared-memory path (it burns a core).
//!   The sample's `header.mono_ns` (when the daemon read the epoch's last bytes) follows as a
//!   fourth field, so that a latency splits into the pty's share and the daemon's and bus's.
//! - `gpsd`: the TPV reports of a gpsd, read as JSON from its TCP socket after
//!   `?WATCH={"enable":true,"json":true}`; the time is taken right after the `read` that
//!   returned the report's bytes. `seq` counts TPV reports; the report's `time` follows as a
//!   fourth field.
//!
//! - `cli -- PROGRAM ARGS...`: a command-line client's JSON lines (`umbractl watch gps --format
//!   json`, `gpspipe -w`): the probe runs the program, reads its stdout, and stamps each read;
//!   every line that carries a position (gpsd's TPV, umbra's `gps`) is one report. The line's
//!   `seq` and `mono_ns` (umbra) or `time` (gpsd) follow as for the other sources. So both
//!   command-line clients are measured to the same point: their line in a reader's hands.
//!
//! The probe never runs unbounded: it exits after `--max-s` seconds, when its stdout is closed,
//! on SIGINT/SIGTERM, or when gpsd closes the connection.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use umbra_msg::{mono_now_ns, BusConfig, Client, GpsFix};

const USAGE: &str = "usage:
  umbra-probe bus --domain DOMAIN --root DIR [--spin | --never-read] [--max-s SECONDS]
  umbra-probe gpsd --port PORT [--max-s SECONDS]
  umbra-probe cli [--max-s SECONDS] -- PROGRAM [ARGS...]";

/// How long the probe waits for the topic or the gpsd socket to appear.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(20);
/// The longest single wait, so that termination requests and `--max-s` are noticed.
const WAIT_SLICE: Duration = Duration::from_millis(100);
/// The busy-poll loop checks for termination requests this often.
const SPIN_CHECK: Duration = Duration::from_millis(20);

/// What to listen to.
enum Source {
    /// umbrad's `gps` topic.
    Bus {
        bus: BusConfig,
        spin: bool,
        /// Subscribe, then never read: the slow subscriber a publisher must not wait for.
        never_read: bool,
    },
    /// gpsd's JSON socket on 127.0.0.1.
    Gpsd { port: u16 },
    /// The JSON lines a command-line client prints.
    Cli { command: Vec<String> },
}

/// The parsed command line.
struct Args {
    source: Source,
    /// The probe exits after this long, whatever happens.
    max_runtime: Duration,
}

fn parse_args(mut args: impl Iterator<Item = String>) -> Result<Args> {
    let mode = args
        .next()
        .ok_or_else(|| anyhow!("no mode given\n{USAGE}"))?;
    let mut domain = None;
    let mut root = None;
    let mut port = None;
    let mut spin = false;
    let mut never_read = false;
    let mut max_runtime = Duration::from_secs(300);
    let mut command = Vec::new();
    while let Some(arg) = args.next() {
        let mut value = |name: &str| {
            args.next()
                .ok_or_else(|| anyhow!("{name} needs a value\n{USAGE}"))
        };
        match arg.as_str() {
            "--domain" => domain = Some(value("--domain")?),
            "--root" => root = Some(PathBuf::from(value("--root")?)),
            "--port" => {
                let v = value("--port")?;
                port = Some(v.parse::<u16>().with_context(|| format!("--port {v:?}"))?);
            }
            "--max-s" => {
                let v = value("--max-s")?;
                let s: f64 = v.parse().with_context(|| format!("--max-s {v:?}"))?;
                if !(s.is_finite() && s > 0.0) {
                    bail!("--max-s must be a positive number of seconds, not {v:?}");
                }
                max_runtime = Duration::from_secs_f64(s);
            }
            "--spin" => spin = true,
            "--never-read" => never_read = true,
            "--" => command.extend(args.by_ref()),
            other => bail!("unknown argument {other:?}\n{USAGE}"),
        }
    }
    let source = match mode.as_str() {
        "bus" => {
            let bus = BusConfig {
                domain: domain.ok_or_else(|| anyhow!("bus mode needs --domain\n{USAGE}"))?,
                root: root.ok_or_else(|| anyhow!("bus mode needs --root\n{USAGE}"))?,
                ..BusConfig::default()
            };
            bus.validate().map_err(|e| anyhow!(e))?;
            if spin && never_read {
                bail!("--spin and --never-read exclude each other\n{USAGE}");
            }
            Source::Bus {
                bus,
                spin,
                never_read,
            }
        }
        "gpsd" => Source::Gpsd {
            port: port.ok_or_else(|| anyhow!("gpsd mode needs --port\n{USAGE}"))?,
        },
        "cli" if command.is_empty() => bail!("cli mode needs -- PROGRAM\n{USAGE}"),
        "cli" => Source::Cli { command },
        other => bail!("unknown mode {other:?}\n{USAGE}"),
    };
    Ok(Args {
        source,
        max_runtime,
    })
}

fn main() -> Result<()> {
    let args = parse_args(std::env::args().skip(1))?;
    let deadline = Instant::now() + args.max_runtime;
    match args.source {
        Source::Bus {
            bus,
            spin,
            never_read,
        } => probe_bus(&bus, spin, never_read, deadline),
        Source::Gpsd { port } => probe_gpsd(port, deadline),
        Source::Cli { command } => probe_cli(&command, deadline),
    }
}

/// Prints one sample line. Returns false once stdout is gone (the benchmark has finished).
fn report(out: &mut impl Write, seq: u64, recv_ns: u64, lat_deg: f64, extra: &str) -> bool {
    writeln!(out, "{seq} {recv_ns} {lat_deg}{extra}")
        .and_then(|()| out.flush())
        .is_ok()
}

fn probe_bus(bus: &BusConfig, spin: bool, never_read: bool, deadline: Instant) -> Result<()> {
    let client = Client::connect(bus, "umbra-probe").context("joining the bus")?;
    let gps = match client.subscribe_when_available::<GpsFix>(CONNECT_TIMEOUT) {
        Ok(gps) => gps,
        // Told to stop while waiting for the daemon: not an error of the probe.
        Err(_) if client.node().wait(Duration::ZERO).is_err() => return Ok(()),
        Err(e) => return Err(e).context("subscribing to the gps topic"),
    };
    let mut out = std::io::stdout().lock();
    if never_read {
        // Say that the subscription exists, then hold it without ever taking a sample.
        if !report(&mut out, 0, mono_now_ns(), f64::NAN, " subscribed") {
            return Ok(());
        }
        while Instant::now() < deadline {
            if client.node().wait(WAIT_SLICE).is_err() {
                return Ok(());
            }
        }
        drop(gps);
        return Ok(());
    }
    let mut last_check = Instant::now();
    loop {
        let fix = if spin {
            gps.try_next().context("polling the gps topic")?
        } else {
            let wait = WAIT_SLICE.min(deadline.saturating_duration_since(Instant::now()));
            match gps.next(wait) {
                Ok(fix) => fix,
                Err(_) if client.node().wait(Duration::ZERO).is_err() => return Ok(()),
                Err(e) => return Err(e).context("waiting on the gps topic"),
            }
        };
        let got_one = fix.is_some();
        if let Some(fix) = fix {
            let recv_ns = mono_now_ns();
            let decided = format!(" {}", fix.header.mono_ns);
            if !report(&mut out, fix.header.seq, recv_ns, fix.lat_deg, &decided) {
                return Ok(());
            }
        }
        if Instant::now() >= deadline {
            return Ok(());
        }
        if got_one {
            continue;
        }
        if spin {
            std::hint::spin_loop();
            if last_check.elapsed() < SPIN_CHECK {
                continue;
            }
            last_check = Instant::now();
        }
        // SIGINT/SIGTERM (iceoryx2's handler records them): leave through the normal path, so
        // that the node is removed from the bus.
        if client.node().wait(Duration::ZERO).is_err() {
            return Ok(());
        }
    }
}

fn probe_gpsd(port: u16, deadline: Instant) -> Result<()> {
    let addr = SocketAddr::from(([127, 0, 0, 1], port));
    let connect_by = Instant::now() + CONNECT_TIMEOUT;
    let mut stream = loop {
        match TcpStream::connect_timeout(&addr, Duration::from_secs(1)) {
            Ok(s) => break s,
            // gpsd may still be starting.
            Err(_) if Instant::now() < connect_by => std::thread::sleep(Duration::from_millis(50)),
            Err(e) => return Err(e).with_context(|| format!("connecting to gpsd at {addr}")),
        }
    };
    stream.set_nodelay(true).context("TCP_NODELAY")?;
    stream
        .write_all(b"?WATCH={\"enable\":true,\"json\":true}\n")
        .context("sending WATCH to gpsd")?;
    stream
        .set_read_timeout(Some(WAIT_SLICE))
        .context("socket read timeout")?;

    let mut out = std::io::stdout().lock();
    let mut buf = [0u8; 8192];
    let mut lines = Lines::default();
    while Instant::now() < deadline {
        let n = match stream.read(&mut buf) {
            Ok(0) => return Ok(()),
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                continue
            }
            Err(e) => return Err(e).context("reading from gpsd"),
        };
        // Every report completed by these bytes arrived now.
        if !lines.take(&buf[..n], mono_now_ns(), &mut out)? {
            return Ok(());
        }
    }
    Ok(())
}

/// Runs a command-line client and reports the positions in the JSON lines it prints.
fn probe_cli(command: &[String], deadline: Instant) -> Result<()> {
    use std::os::unix::process::CommandExt;
    use std::process::{Command, Stdio};
    let mut client = Command::new(&command[0]);
    client
        .args(&command[1..])
        .stdin(Stdio::null())
        .stdout(Stdio::piped());
    // SAFETY: the closure runs in the child between fork and exec and only makes one system
    // call: the client gets SIGTERM when the probe dies, however it dies (a signal's default
    // action skips the reaping below).
    unsafe {
        client.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut child = client
        .spawn()
        .with_context(|| format!("starting {:?}", command[0]))?;
    let mut stdout = child.stdout.take().context("the client's stdout")?;
    // The client is stopped (and reaped) however the probe ends.
    struct Reap(std::process::Child);
    impl Drop for Reap {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let _child = Reap(child);
    let mut out = std::io::stdout().lock();
    let mut buf = [0u8; 8192];
    let mut lines = Lines::default();
    while Instant::now() < deadline {
        let n = match stdout.read(&mut buf) {
            Ok(0) => return Ok(()),
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e).context("reading the client's output"),
        };
        if !lines.take(&buf[..n], mono_now_ns(), &mut out)? {
            return Ok(());
        }
    }
    Ok(())
}

/// JSON lines cut from a byte stream, each position reported with the time its last byte came.
#[derive(Default)]
struct Lines {
    pending: Vec<u8>,
    /// Reports without a `seq` of their own (gpsd's) are counted.
    seq: u64,
}

impl Lines {
    /// Takes bytes that arrived at `recv_ns`; false once stdout is gone.
    fn take(&mut self, bytes: &[u8], recv_ns: u64, out: &mut impl Write) -> Result<bool> {
        self.pending.extend_from_slice(bytes);
        let mut start = 0;
        while let Some(len) = self.pending[start..].iter().position(|&b| b == b'\n') {
            let line = &self.pending[start..start + len];
            start += len + 1;
            if let Some((seq, lat_deg, extra)) = position(line) {
                self.seq += 1;
                let seq = seq.unwrap_or(self.seq);
                if !report(out, seq, recv_ns, lat_deg, &format!(" {extra}")) {
                    return Ok(false);
                }
            }
        }
        self.pending.drain(..start);
        if self.pending.len() > 64 * 1024 {
            bail!("over 64 KiB without a line end");
        }
        Ok(true)
    }
}

/// A report's `seq` (umbra's), latitude (NaN when absent) and what follows it on the probe's
/// line: umbra's `mono_ns`, or gpsd's `time` (`-` when absent). None for a line that is not a
/// gpsd TPV nor an umbra `gps` sample.
fn position(line: &[u8]) -> Option<(Option<u64>, f64, String)> {
    let report: serde_json::Value = serde_json::from_slice(line).ok()?;
    let lat = report
        .get("lat")
        .and_then(serde_json::Value::as_f64)
        .unwrap_or(f64::NAN);
    if report.get("topic").and_then(serde_json::Value::as_str) == Some("gps") {
        let seq = report.get("seq").and_then(serde_json::Value::as_u64);
        let read = report.get("mono_ns").and_then(serde_json::Value::as_u64)?;
        return Some((seq, lat, read.to_string()));
    }
    if report.get("class")?.as_str()? != "TPV" {
        return None;
    }
    let time = report
        .get("time")
        .and_then(serde_json::Value::as_str)
        .unwrap_or("-")
        .to_string();
    Some((None, lat, time))
}
