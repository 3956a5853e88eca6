//! The system service files in `systemd/`: the unit's hardening score, the settings without
//! which the iceoryx2 bus or the devices stop working (so that nobody "hardens" them away), the
//! sysusers, tmpfiles and udev files, the installed config, and — as root — the real daemon
//! and a real client across the namespaces the unit gives the daemon.
//!
//! systemd's own tools check the files offline (`systemd-analyze security --offline=true`,
//! `systemd-analyze verify --root`, `systemd-sysusers --root`, `systemd-tmpfiles --root`);
//! where a tool is missing the test says so and checks the file's structure only.

use std::collections::BTreeMap;
use std::io::ErrorKind;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use umbra_tests::{binary, json, Proc};

/// The highest overall exposure `systemd-analyze security` may give the unit (gpsd's: 9.6).
const MAX_EXPOSURE: f64 = 1.5;
/// What the unit promises clients: the bus root the installed config must use.
const SERVICE_BUS_ROOT: &str = "/run/umbra/iceoryx2";

fn systemd_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd")
}

fn read(name: &str) -> String {
    let path = systemd_dir().join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

/// Runs a tool; `None` (after saying so) when it is not installed.
fn run_tool(program: &str, args: &[&str]) -> Option<Output> {
    match Command::new(program)
        .args(args)
        .stdin(Stdio::null())
        .output()
    {
        Ok(out) => Some(out),
        Err(e) if e.kind() == ErrorKind::NotFound => {
            println!("note: {program} is not installed; skipping the check that needs it");
            None
        }
        Err(e) => panic!("run {program}: {e}"),
    }
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// A scratch directory outside /tmp (the sandbox test hides /tmp), removed when dropped.
struct TargetScratch(PathBuf);

impl TargetScratch {
    fn new(name: &str) -> Self {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("service-unit-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create scratch dir");
        Self(dir)
    }
}

/// The first directory above `path` that other users cannot search (no `o+x`), if any.
fn closed_ancestor(path: &Path) -> Option<PathBuf> {
    let path = path.canonicalize().ok()?;
    path.ancestors()
        .skip(1)
        .find(|dir| std::fs::metadata(dir).is_ok_and(|m| m.permissions().mode() & 0o001 == 0))
        .map(Path::to_path_buf)
}

/// A directory under /run, removed when dropped.
struct RunDir(PathBuf);

impl RunDir {
    fn new(name: &str) -> Self {
        let dir = Path::new("/run").join(name);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create dir under /run");
        Self(dir)
    }
}

impl Drop for RunDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

impl Drop for TargetScratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A unit file as systemd reads it: `[Section]` headers, `Key=Value` lines, `#`/`;` comments,
/// trailing-backslash continuations. Repeated keys keep every assignment, in order.
struct Unit {
    entries: Vec<(String, String, String)>,
}

impl Unit {
    fn parse(text: &str) -> Self {
        let mut entries = Vec::new();
        let mut section = String::new();
        let mut pending = String::new();
        for raw in text.lines() {
            let line = raw.trim();
            if pending.is_empty() && (line.is_empty() || line.starts_with(['#', ';'])) {
                continue;
            }
            if let Some(head) = line.strip_suffix('\\') {
                pending.push_str(head);
                pending.push(' ');
                continue;
            }
            let line = std::mem::take(&mut pending) + line;
            if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                section = name.to_string();
                continue;
            }
            let (key, value) = line
                .split_once('=')
                .unwrap_or_else(|| panic!("not a Key=Value line in [{section}]: {line:?}"));
            entries.push((
                section.clone(),
                key.trim().to_string(),
                value.trim().to_string(),
            ));
        }
        Self { entries }
    }

    /// Every assignment of `key` in `section`, in file order.
    fn all(&self, section: &str, key: &str) -> Vec<&str> {
        self.entries
            .iter()
            .filter(|(s, k, _)| s == section && k == key)
            .map(|(_, _, v)| v.as_str())
            .collect()
    }

    /// The effective value of a single-valued setting: the last assignment.
    fn get(&self, section: &str, key: &str) -> Option<&str> {
        self.all(section, key).pop()
    }

    fn service(&self, key: &str) -> Option<&str> {
        self.get("Service", key)
    }

    /// A list setting: assignments accumulate, an empty assignment resets the list.
    fn list(&self, key: &str) -> Vec<String> {
        let mut items = Vec::new();
        for value in self.all("Service", key) {
            if value.is_empty() {
                items.clear();
            } else {
                items.push(value.to_string());
            }
        }
        items
    }

    /// A boolean setting; `None` when unset.
    fn flag(&self, key: &str) -> Option<bool> {
        self.service(key).map(|v| match v {
            "yes" | "true" | "on" | "1" => true,
            "no" | "false" | "off" | "0" => false,
            other => panic!("{key}={other} is not a boolean"),
        })
    }
}

fn unit() -> Unit {
    Unit::parse(&read("umbrad.service"))
}

/// The value of `key` in table `[table]` of a simple TOML file (string values only).
fn toml_string(text: &str, table: &str, key: &str) -> Option<String> {
    let mut current = String::new();
    for line in text.lines().map(str::trim) {
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            current = name.trim().to_string();
        } else if current == table {
            if let Some((k, v)) = line.split_once('=') {
                if k.trim() == key {
                    return Some(v.trim().trim_matches('"').to_string());
                }
            }
        }
    }
    None
}

/// Seconds of a systemd time span such as `5s`, `500ms`, `1min`, `2` (seconds).
fn seconds(span: &str) -> f64 {
    let split = span
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(span.len());
    let (number, unit) = span.split_at(split);
    let number: f64 = number
        .parse()
        .unwrap_or_else(|_| panic!("time span {span:?}"));
    number
        * match unit.trim() {
            "" | "s" | "sec" => 1.0,
            "ms" | "msec" => 1e-3,
            "min" | "m" => 60.0,
            other => panic!("time unit {other:?} in {span:?}"),
        }
}

#[test]
fn security_exposure_is_at_most_1_5() {
    let path = systemd_dir().join("umbrad.service");
    let Some(out) = run_tool(
        "systemd-analyze",
        &["security", "--offline=true", &path.to_string_lossy()],
    ) else {
        return;
    };
    let stdout = text(&out.stdout);
    let stderr = text(&out.stderr);
    assert!(
        out.status.success(),
        "systemd-analyze security failed:\n{stdout}\n{stderr}"
    );
    // Unknown keys and unparsable values are only warnings to systemd: not to us.
    assert!(
        stderr.trim().is_empty(),
        "systemd-analyze complained:\n{stderr}"
    );
    let line = stdout
        .lines()
        .find(|l| l.contains("Overall exposure level for umbrad.service:"))
        .unwrap_or_else(|| panic!("no overall exposure in:\n{stdout}"));
    let exposure: f64 = line
        .rsplit_once(':')
        .and_then(|(_, rest)| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("cannot read the exposure in {line:?}"));
    println!("{}", line.trim());
    assert!(
        exposure <= MAX_EXPOSURE,
        "exposure {exposure} > {MAX_EXPOSURE}:\n{stdout}"
    );
}

#[test]
fn unit_verifies_offline() {
    // `verify` needs the units it refers to and the binaries it starts: a scratch root with the
    // host's own units and a stand-in /usr/bin/umbrad.
    let host_units = Path::new("/usr/lib/systemd/system");
    if !host_units.join("sysinit.target").exists() {
        println!("note: no systemd units on this host; skipping systemd-analyze verify");
        return;
    }
    let scratch = TargetScratch::new("verify");
    let root = &scratch.0;
    for dir in ["usr/bin", "usr/lib/systemd", "etc/systemd/system"] {
        std::fs::create_dir_all(root.join(dir)).expect("create root dirs");
    }
    let copied = Command::new("cp")
        .arg("-a")
        .arg(host_units)
        .arg(root.join("usr/lib/systemd/"))
        .status()
        .expect("run cp");
    assert!(copied.success(), "copy the host's units");
    let stub = root.join("usr/bin/umbrad");
    std::fs::write(&stub, "#!/bin/sh\n").expect("write stub");
    std::fs::set_permissions(&stub, std::fs::Permissions::from_mode(0o755)).expect("chmod stub");
    std::fs::copy(
        systemd_dir().join("umbrad.service"),
        root.join("etc/systemd/system/umbrad.service"),
    )
    .expect("copy the unit");
    let root_arg = format!("--root={}", root.display());
    let Some(out) = run_tool("systemd-analyze", &["verify", &root_arg, "umbrad.service"]) else {
        return;
    };
    let output = text(&out.stdout) + &text(&out.stderr);
    assert!(
        out.status.success() && output.trim().is_empty(),
        "systemd-analyze verify:\n{output}"
    );
}

#[test]
fn unit_is_a_watched_notify_service_with_a_restart_limit() {
    let unit = unit();
    assert_eq!(unit.service("Type"), Some("notify"));
    assert_eq!(unit.service("NotifyAccess"), Some("main"));
    assert_eq!(
        unit.service("ExecStart"),
        Some("/usr/bin/umbrad --config /etc/umbra/umbrad.toml")
    );
    assert_eq!(
        unit.service("ExecStartPre"),
        Some("/usr/bin/umbrad --config /etc/umbra/umbrad.toml --check")
    );
    let watchdog = seconds(unit.service("WatchdogSec").expect("WatchdogSec= is set"));
    assert!(
        (1.0..=30.0).contains(&watchdog),
        "WatchdogSec={watchdog}s: the core loop pings at half of it"
    );
    assert!(seconds(unit.service("TimeoutStopSec").expect("TimeoutStopSec=")) > 0.0);
    assert_eq!(unit.service("Restart"), Some("on-failure"));
    // Exit 78 is a bad config: restarting it cannot help.
    assert_eq!(unit.service("RestartPreventExitStatus"), Some("78"));
    let interval = seconds(
        unit.get("Unit", "StartLimitIntervalSec")
            .expect("StartLimitIntervalSec= in [Unit]"),
    );
    let burst: u32 = unit
        .get("Unit", "StartLimitBurst")
        .expect("StartLimitBurst= in [Unit]")
        .parse()
        .expect("StartLimitBurst is a number");
    assert!(interval > 0.0 && burst >= 1);
    assert_eq!(unit.get("Install", "WantedBy"), Some("multi-user.target"));
}

/// The settings that keep the shared-memory bus working. Each assertion names what breaks.
#[test]
fn unit_keeps_the_bus_working() {
    let unit = unit();

    // One fixed user for the daemon and its clients: iceoryx2 0.10 gives groups no access.
    assert_eq!(
        unit.service("User"),
        Some("umbra"),
        "clients run as User=umbra"
    );
    assert_eq!(unit.service("Group"), Some("umbra"));
    assert_ne!(
        unit.flag("DynamicUser"),
        Some(true),
        "DynamicUser=yes implies PrivateTmp and RemoveIPC and a changing uid"
    );
    assert_eq!(
        unit.flag("RemoveIPC"),
        Some(false),
        "RemoveIPC=no must be explicit: segments of live subscribers would be removed"
    );

    // The bus root: a runtime directory that outlives restarts and stops.
    assert_eq!(unit.list("RuntimeDirectory"), ["umbra"]);
    assert_eq!(
        unit.service("RuntimeDirectoryPreserve"),
        Some("yes"),
        "the bus root must survive the daemon (subscribers reconnect by themselves)"
    );
    let config = read("umbrad.toml");
    let root = toml_string(&config, "bus", "root").expect("[bus] root in systemd/umbrad.toml");
    assert_eq!(root, SERVICE_BUS_ROOT);
    assert!(
        root.starts_with("/run/umbra/"),
        "the installed bus root is inside RuntimeDirectory=umbra"
    );
    if unit.flag("PrivateTmp") == Some(true) {
        assert!(
            !root.starts_with("/tmp/") && !root.starts_with("/var/tmp/"),
            "PrivateTmp=yes hides a bus root under /tmp from every client"
        );
    }

    // /dev/shm (payloads) must stay the host's.
    for key in ["PrivateIPC", "PrivateDevices", "PrivateUsers"] {
        assert_ne!(
            unit.flag(key),
            Some(true),
            "{key}=yes: PrivateDevices hides the serial ports and cameras; PrivateUsers maps \
             the dialout/video groups away; PrivateIPC is kept off by design"
        );
    }
    for key in [
        "IPCNamespacePath",
        "JoinsNamespaceOf",
        "RootDirectory",
        "RootImage",
    ] {
        assert!(unit.service(key).is_none(), "{key}= must not be set");
    }
    for key in [
        "TemporaryFileSystem",
        "InaccessiblePaths",
        "ReadOnlyPaths",
        "BindPaths",
        "BindReadOnlyPaths",
        "NoExecPaths",
    ] {
        for value in unit.list(key) {
            for path in value.split_whitespace() {
                let path = path.trim_start_matches(['-', '+']);
                let path = path.split(':').next().unwrap_or(path);
                assert!(
                    !(path == "/dev" || path.starts_with("/dev/shm") || path.starts_with("/run")),
                    "{key}={value} touches /dev/shm or the bus root"
                );
            }
        }
    }

    // Event wake-ups are unix datagram sockets: AF_UNIX stays, allow-list form.
    let families = unit.list("RestrictAddressFamilies").join(" ");
    assert!(
        !families.starts_with('~') && families.split_whitespace().any(|f| f == "AF_UNIX"),
        "RestrictAddressFamilies={families} must allow AF_UNIX (iceoryx2 events, sd_notify)"
    );
    // The syscall groups the bus and the runtime use must not be denied.
    const NEEDED: [&str; 8] = [
        "@basic-io",
        "@file-system",
        "@io-event",
        "@ipc",
        "@network-io",
        "@process",
        "@signal",
        "@timer",
    ];
    for filter in unit.list("SystemCallFilter") {
        if let Some(denied) = filter.strip_prefix('~') {
            for group in denied.split_whitespace() {
                assert!(
                    !NEEDED.contains(&group),
                    "SystemCallFilter=~{group} breaks shared memory, sockets, epoll or threads"
                );
            }
        }
    }
}

#[test]
fn unit_reaches_exactly_the_devices_it_needs() {
    let unit = unit();
    let groups = unit.list("SupplementaryGroups").join(" ");
    for group in ["dialout", "video"] {
        assert!(
            groups.split_whitespace().any(|g| g == group),
            "SupplementaryGroups={groups} lacks {group}"
        );
    }
    assert_ne!(unit.flag("PrivateDevices"), Some(true));
    assert_eq!(unit.service("DevicePolicy"), Some("closed"));
    let allowed = unit.list("DeviceAllow");
    for class in [
        "char-ttyUSB rw",
        "char-ttyACM rw",
        "char-ttyS rw",
        "char-video4linux rw",
    ] {
        assert!(
            allowed.iter().any(|a| a == class),
            "DeviceAllow={class} missing: {allowed:?}"
        );
    }
    assert!(
        allowed.iter().all(|a| a.starts_with("char-")),
        "no block devices or single paths: {allowed:?}"
    );
    // A device group absent from /proc/devices when the unit starts is dropped from the allow
    // list: the modules that provide them load first.
    let wants = unit.all("Unit", "Wants").join(" ");
    let after = unit.all("Unit", "After").join(" ");
    for module in ["usbserial", "cdc_acm", "videodev"] {
        let m = format!("modprobe@{module}.service");
        assert!(wants.contains(&m) && after.contains(&m), "Wants/After={m}");
    }
}

#[test]
fn installed_config_is_valid_and_uses_the_service_bus() {
    let path = systemd_dir().join("umbrad.toml");
    let out = Command::new(binary("umbrad"))
        .arg("--config")
        .arg(&path)
        .arg("--check")
        .output()
        .expect("run umbrad --check");
    assert!(
        out.status.success(),
        "umbrad --check {}: {}{}",
        path.display(),
        text(&out.stdout),
        text(&out.stderr)
    );
    let config = read("umbrad.toml");
    assert_eq!(
        toml_string(&config, "bus", "domain").as_deref(),
        Some("umbra")
    );
    assert_eq!(
        toml_string(&config, "bus", "root").as_deref(),
        Some(SERVICE_BUS_ROOT)
    );
}

/// Non-comment lines of a sysusers.d / tmpfiles.d file, split into fields (a double-quoted
/// field may hold spaces).
fn fields(text: &str) -> Vec<Vec<String>> {
    let mut lines = Vec::new();
    for line in text.lines().map(str::trim) {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut out = Vec::new();
        let mut rest = line;
        while !rest.is_empty() {
            if let Some(quoted) = rest.strip_prefix('"') {
                let end = quoted.find('"').expect("closing quote");
                out.push(quoted[..end].to_string());
                rest = quoted[end + 1..].trim_start();
            } else {
                let end = rest.find(char::is_whitespace).unwrap_or(rest.len());
                out.push(rest[..end].to_string());
                rest = rest[end..].trim_start();
            }
        }
        lines.push(out);
    }
    lines
}

#[test]
fn sysusers_file_creates_the_umbra_system_user() {
    let lines = fields(&read("umbra.sysusers"));
    assert_eq!(lines.len(), 1, "one line: {lines:?}");
    let user = &lines[0];
    assert_eq!(user[0], "u");
    assert_eq!(user[1], "umbra");
    assert_eq!(user[2], "-", "a system uid allocated by systemd-sysusers");
    // Only the service gets dialout and video (SupplementaryGroups=): clients started with
    // `sudo -u umbra` must not open the daemon's devices.
    assert!(
        !lines.iter().any(|l| l[0] == "m"),
        "umbra is in no extra group"
    );

    let path = systemd_dir().join("umbra.sysusers");
    let scratch = TargetScratch::new("sysusers");
    std::fs::create_dir_all(scratch.0.join("etc")).expect("create etc");
    let root_arg = format!("--root={}", scratch.0.display());
    let Some(out) = run_tool(
        "systemd-sysusers",
        &[
            &root_arg,
            "--replace=/usr/lib/sysusers.d/umbra.conf",
            &path.to_string_lossy(),
        ],
    ) else {
        return;
    };
    assert!(
        out.status.success(),
        "systemd-sysusers: {}",
        text(&out.stderr)
    );
    let passwd = std::fs::read_to_string(scratch.0.join("etc/passwd")).expect("passwd written");
    let entry = passwd
        .lines()
        .find(|l| l.starts_with("umbra:"))
        .unwrap_or_else(|| panic!("no umbra user in {passwd}"));
    let f: Vec<&str> = entry.split(':').collect();
    let uid: u32 = f[2].parse().expect("uid");
    assert!(uid < 1000, "a system uid: {entry}");
    assert!(f[6].ends_with("nologin"), "no login shell: {entry}");

    // tmpfiles then creates the runtime directory for that user, in the same scratch root.
    // tmpfiles has no dry run in systemd 252 and chowns: as root only.
    if !is_root() {
        println!("note: not root; skipping systemd-tmpfiles --create --root");
        return;
    }
    let tmpfiles = systemd_dir().join("umbra.tmpfiles");
    let Some(out) = run_tool(
        "systemd-tmpfiles",
        &[
            &root_arg,
            "--create",
            "--replace=/usr/lib/tmpfiles.d/umbra.conf",
            &tmpfiles.to_string_lossy(),
        ],
    ) else {
        return;
    };
    assert!(
        out.status.success(),
        "systemd-tmpfiles: {}",
        text(&out.stderr)
    );
    let meta = std::fs::metadata(scratch.0.join("run/umbra")).expect("run/umbra created");
    use std::os::unix::fs::MetadataExt;
    assert!(meta.is_dir());
    assert_eq!(meta.uid(), uid, "owned by umbra");
    assert_eq!(meta.mode() & 0o7777, 0o750);
}

#[test]
fn tmpfiles_file_matches_the_units_runtime_directory() {
    let unit = unit();
    let lines = fields(&read("umbra.tmpfiles"));
    assert_eq!(lines.len(), 1, "one line: {lines:?}");
    let dir = &lines[0];
    assert_eq!(dir.len(), 6, "Type Path Mode User Group Age: {dir:?}");
    assert_eq!(dir[0], "d", "create, never remove at boot");
    assert_eq!(
        dir[1],
        format!("/run/{}", unit.list("RuntimeDirectory").join(""))
    );
    assert_eq!(Some(dir[2].as_str()), unit.service("RuntimeDirectoryMode"));
    assert_eq!(Some(dir[3].as_str()), unit.service("User"));
    assert_eq!(Some(dir[4].as_str()), unit.service("Group"));
    assert_eq!(
        dir[5], "-",
        "no age: systemd-tmpfiles-clean must never remove bus files"
    );
}

#[test]
fn udev_rules_example_is_well_formed() {
    let rules = read("99-umbra.rules");
    assert!(rules.contains("EXAMPLE"), "placeholder values are marked");
    assert!(rules.contains("udevadm info -a -n /dev/ttyUSB0"));
    assert!(rules.contains("/dev/serial/by-id/"));
    assert!(rules.contains("/dev/v4l/by-id/"));
    let mut links = Vec::new();
    let mut latency_rules = 0;
    for (n, line) in rules.lines().enumerate().map(|(n, l)| (n + 1, l.trim())) {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut keys = BTreeMap::new();
        for pair in split_rule(line) {
            let (key, op, value) = udev_pair(&pair)
                .unwrap_or_else(|| panic!("line {n}: not KEY OP \"VALUE\": {pair:?}"));
            let family = key.split('{').next().unwrap_or(key);
            let ops: &[&str] = match family {
                "SUBSYSTEM" | "SUBSYSTEMS" | "KERNEL" | "KERNELS" | "DRIVER" | "DRIVERS"
                | "ACTION" | "ATTRS" => &["==", "!="],
                "SYMLINK" | "GROUP" | "MODE" | "OWNER" | "TAG" => &["=", "+=", "-=", ":="],
                "ENV" | "ATTR" => &["==", "!=", "=", "+="],
                _ => panic!("line {n}: unknown key {key}"),
            };
            assert!(ops.contains(&op), "line {n}: {key} takes {ops:?}, not {op}");
            keys.insert(key.to_string(), (op.to_string(), value.to_string()));
        }
        // An FTDI bridge's latency timer, lowered when it is plugged in: the one rule that is
        // no example (the service cannot write sysfs).
        if keys["SUBSYSTEM"].1 == "usb-serial" {
            assert_eq!(keys["ACTION"], ("==".into(), "add".into()), "line {n}");
            assert_eq!(keys["DRIVER"], ("==".into(), "ftdi_sio".into()), "line {n}");
            assert_eq!(
                keys["ATTR{latency_timer}"],
                ("=".into(), "1".into()),
                "line {n}"
            );
            latency_rules += 1;
            continue;
        }
        // Serial ports through dialout, cameras through video: the unit's groups.
        let group = match keys["SUBSYSTEM"].1.as_str() {
            "tty" => "dialout",
            "video4linux" => "video",
            other => panic!("line {n}: subsystem {other} is none of umbrad's"),
        };
        assert_eq!(keys["SUBSYSTEM"].0, "==", "line {n}");
        assert_eq!(keys["GROUP"], ("=".into(), group.into()), "line {n}");
        assert_eq!(keys["MODE"], ("=".into(), "0660".into()), "line {n}");
        let (op, link) = &keys["SYMLINK"];
        assert_eq!(op, "+=", "line {n}: add a link, keep udev's own");
        links.push(link.clone());
    }
    assert_eq!(
        links,
        ["umbra/gps", "umbra/sonar-bridge", "umbra/camera-front"]
    );
    assert_eq!(latency_rules, 1);
    udevadm_parses(&systemd_dir().join("99-umbra.rules"));
}

/// `KEY=="a", KEY2+="b"` -> the pairs, splitting on commas outside quotes.
fn split_rule(line: &str) -> Vec<String> {
    let mut pairs = Vec::new();
    let mut current = String::new();
    let mut quoted = false;
    for c in line.chars() {
        match c {
            '"' => {
                quoted = !quoted;
                current.push(c);
            }
            ',' if !quoted => pairs.push(std::mem::take(&mut current).trim().to_string()),
            _ => current.push(c),
        }
    }
    assert!(!quoted, "unbalanced quotes: {line}");
    if !current.trim().is_empty() {
        pairs.push(current.trim().to_string());
    }
    pairs
}

/// `ATTRS{idVendor}=="067b"` -> ("ATTRS{idVendor}", "==", "067b").
fn udev_pair(pair: &str) -> Option<(&str, &str, &str)> {
    let op_at = pair.find(['=', '!', '+', ':', '-'])?;
    let (key, rest) = pair.split_at(op_at);
    let op_len = rest.find('"')?;
    let (op, value) = rest.split_at(op_len);
    let value = value.strip_prefix('"')?.strip_suffix('"')?;
    matches!(op, "==" | "!=" | "=" | "+=" | "-=" | ":=").then_some((key, op, value))
}

/// As root, udev's own parser: `udevadm test` reads every rules directory, so the file is
/// bind-mounted over /etc/udev/rules.d in a private mount namespace (the host sees nothing).
fn udevadm_parses(rules: &Path) {
    let etc_rules = Path::new("/etc/udev/rules.d");
    if !is_root() || !etc_rules.is_dir() || !Path::new("/sys/class/tty/ptmx").exists() {
        println!("note: not root or no udev here; skipping the udevadm parse of the rules");
        return;
    }
    let scratch = TargetScratch::new("udev");
    std::fs::copy(rules, scratch.0.join("99-umbra.rules")).expect("copy rules");
    let script = format!(
        "mount --bind '{}' /etc/udev/rules.d && exec udevadm test /sys/class/tty/ptmx",
        scratch.0.display()
    );
    let Some(out) = run_tool(
        "unshare",
        &["--mount", "--propagation", "private", "sh", "-c", &script],
    ) else {
        return;
    };
    let output = text(&out.stdout) + &text(&out.stderr);
    if !output.contains("Reading rules file: /etc/udev/rules.d/99-umbra.rules") {
        println!("note: udevadm test did not run here; skipping:\n{output}");
        return;
    }
    let complaints: Vec<&str> = output
        .lines()
        .filter(|l| l.contains("99-umbra.rules:"))
        .collect();
    assert!(
        complaints.is_empty(),
        "udev rejects the rules:\n{}",
        complaints.join("\n")
    );
}

/// The real daemon in the namespaces the unit gives it — a private network namespace
/// (PrivateNetwork=yes), a private /tmp (PrivateTmp=yes), a read-only / with only the bus
/// root writable (ProtectSystem=strict + RuntimeDirectory=) — and a real client outside them,
/// both as one unprivileged uid. Fails if iceoryx2 ever moves its event sockets to the
/// abstract namespace, or its files out of the bus root and /dev/shm. Root only.
#[test]
fn the_bus_crosses_the_sandbox_namespaces() {
    if !is_root() {
        println!("note: not root; skipping the sandboxed daemon");
        return;
    }
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let umbrad = binary("umbrad");
    let umbractl = binary("umbractl");
    let target_tmp = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    for p in [&workspace, &umbrad, &target_tmp] {
        let p = p.canonicalize().expect("canonical path");
        if p.starts_with("/tmp") || p.starts_with("/var/tmp") {
            println!(
                "note: {} is under /tmp, which the sandbox hides; skipping",
                p.display()
            );
            return;
        }
    }
    for tool in ["unshare", "setpriv", "mount"] {
        if run_tool(tool, &["--version"]).is_none() {
            return;
        }
    }
    // The unprivileged uid runs the binaries where they were built: every directory above them
    // must let others through (a checkout under a 0700 directory does not).
    for bin in [&umbrad, &umbractl] {
        if let Some(dir) = closed_ancestor(bin) {
            println!(
                "note: {} is not searchable by other users, so the sandbox's uid cannot run {}; \
                 skipping",
                dir.display(),
                bin.display()
            );
            return;
        }
    }
    // An unprivileged uid of its own: the bus's 0600 files belong to it.
    let uid = 64_000 + std::process::id() % 1000;
    // Everything the daemon reads or writes goes where the unit's RuntimeDirectory= puts the
    // bus, under /run: short enough for event socket paths, and readable by that uid wherever
    // the checkout lies. The config and the replay log are copied there.
    let run_dir = RunDir::new(&format!("umbra-test-sbx{}", std::process::id()));
    let run = run_dir.0.clone();
    let domain = format!("sbx{}", std::process::id());
    let root = run.join("iceoryx2");
    let replay = run.join("replay.log");
    std::fs::copy(
        workspace.join("config/replay/ublox-neo-m9n-nmea.log"),
        &replay,
    )
    .expect("copy the replay log");
    let config = run.join("umbrad.toml");
    std::fs::write(
        &config,
        format!(
            "[bus]\ndomain = \"{domain}\"\nroot = \"{}\"\nrefresh_ms = 10\n\n\
             [gps]\nreplay = \"{}\"\nreplay_speed = 10.0\n",
            root.display(),
            replay.display()
        ),
    )
    .expect("write config");
    std::os::unix::fs::chown(&run, Some(uid), Some(uid)).expect("chown run dir");

    let as_user = format!("setpriv --reuid={uid} --regid={uid} --clear-groups --no-new-privs");
    let script = format!(
        "set -e; mount -t tmpfs -o mode=1777 tmpfs /tmp; mount -o remount,bind,ro /; \
         mount --bind '{run}' '{run}'; mount -o remount,bind,rw '{run}'; \
         if [ -w /etc ]; then echo 'sandbox: / is still writable'; exit 97; fi; \
         exec {as_user} '{umbrad}' --config '{config}'",
        run = run.display(),
        umbrad = umbrad.display(),
        config = config.display(),
    );
    let mut daemon = Proc::spawn(
        Path::new("unshare"),
        &[
            "--mount",
            "--net",
            "--propagation",
            "private",
            "sh",
            "-c",
            &script,
        ],
        false,
    );
    let mut ready = false;
    while let Some(line) = daemon.next_line(Duration::from_secs(20)) {
        if line.contains("ready") {
            ready = true;
            break;
        }
    }
    if !ready {
        let code = daemon.wait_exit(Duration::from_secs(5));
        let seen = daemon.seen.join("\n");
        if seen.contains("mount:") || seen.contains("unshare:") {
            println!("note: this host cannot build the sandbox ({code:?}); skipping:\n{seen}");
            return;
        }
        panic!("sandboxed umbrad never got ready ({code:?}):\n{seen}");
    }

    let ctl = |args: &[&str]| {
        let out = Command::new("setpriv")
            .args([
                &format!("--reuid={uid}"),
                &format!("--regid={uid}"),
                "--clear-groups",
            ])
            .arg(&umbractl)
            .args(["--domain", &domain, "--root", &root.to_string_lossy()])
            .args(args)
            .stdin(Stdio::null())
            .output()
            .expect("run umbractl");
        (out.status.code(), text(&out.stdout), text(&out.stderr))
    };
    // Event-woken samples: the client's listener socket is bound in the host's network
    // namespace, the daemon's notifier connects to it from its private one.
    let (code, stdout, stderr) = ctl(&["watch", "gps", "--count", "3", "--format", "json"]);
    assert_eq!(code, Some(0), "watch across namespaces: {stdout}{stderr}");
    let samples: Vec<_> = stdout.lines().map(json).collect();
    assert_eq!(samples.len(), 3, "{stdout}");
    assert!(samples.iter().all(|s| s["topic"] == "gps"));
    assert!(
        samples
            .windows(2)
            .all(|w| w[1]["seq"].as_u64() > w[0]["seq"].as_u64()),
        "{stdout}"
    );
    // Event sockets are files in the bus root (never abstract), so they cross namespaces.
    let (code, stdout, stderr) = ctl(&["status"]);
    assert_eq!(code, Some(0), "status: {stdout}{stderr}");

    daemon.signal(libc::SIGTERM);
    assert_eq!(daemon.wait_exit(Duration::from_secs(10)), Some(0));
    // Every process of this test's own domain has exited: its leftover segment goes too.
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        let prefix = format!("{domain}_");
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
}
