//! Which bus to talk to. `--domain` (with `--root`) wins; else the `[bus]` table of the daemon's
//! config file (`--config FILE`, else [`DEFAULT_CONFIG_PATH`] when it exists), with `--root`
//! overriding the file's root; else the defaults (domain `umbra`, root `/tmp/iceoryx2`).
//!
//! Only `[bus] domain` and `[bus] root` are read. The rest of the file (and any other key of
//! `[bus]`) is the daemon's business: its own strict parser checks it, and a client that
//! rejected keys it does not know would break whenever the daemon gains one. What is read is
//! validated here, and an error names the file and, where it can, the line and column, in the
//! form umbrad uses for its own config errors (`FILE:LINE:COL: message`).

use std::io;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use umbra_msg::{validate_domain, BusConfig, DEFAULT_ROOT};

use crate::cli::BusFlags;
use crate::failure::Failure;

/// The daemon's config file, read when neither `--domain` nor `--config` is given.
pub const DEFAULT_CONFIG_PATH: &str = "/etc/umbra/umbrad.toml";

/// Picks the bus from the flags and, unless `--domain` is given, the config file (`--config`,
/// else `default_config` if it exists). Flag errors are [`Failure::Usage`], file errors
/// [`Failure::Config`] (`FILE: message`).
pub fn select_bus(flags: &BusFlags, default_config: &Path) -> Result<BusConfig, Failure> {
    if let Some(domain) = &flags.domain {
        let bus = BusConfig {
            domain: domain.clone(),
            root: flags
                .root
                .clone()
                .unwrap_or_else(|| PathBuf::from(DEFAULT_ROOT)),
            ..BusConfig::default()
        };
        bus.validate().map_err(Failure::Usage)?;
        return Ok(bus);
    }
    let file = match &flags.config {
        Some(path) => Some(path.as_path()),
        // Anything but "not there" (a permission error, say) is reported by the read below
        // rather than silently ignored.
        None => match std::fs::metadata(default_config) {
            Err(e) if e.kind() == io::ErrorKind::NotFound => None,
            _ => Some(default_config),
        },
    };
    let mut bus = match file {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| Failure::Config(format!("{}: cannot read: {e}", path.display())))?;
            bus_from_config_text(&text).map_err(|e| Failure::Config(e.in_file(path)))?
        }
        None => BusConfig::default(),
    };
    if let Some(root) = &flags.root {
        bus.root = root.clone();
        bus.validate().map_err(Failure::Usage)?;
    }
    Ok(bus)
}

/// What is wrong in a config file, and where (1-based line and column) when it has a place.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileError {
    /// Line and column of the offending value.
    pub position: Option<(usize, usize)>,
    /// What is wrong, naming the key.
    pub message: String,
}

impl FileError {
    /// `FILE:LINE:COL: message`, or `FILE: message` without a place (as umbrad reports its
    /// config errors).
    pub fn in_file(&self, path: &Path) -> String {
        match self.position {
            Some((line, column)) => format!("{}:{line}:{column}: {}", path.display(), self.message),
            None => format!("{}: {}", path.display(), self.message),
        }
    }
}

/// The bus settings in the text of a daemon config file: its `[bus]` table's `domain` and
/// `root`, defaults for what is missing.
pub fn bus_from_config_text(text: &str) -> Result<BusConfig, FileError> {
    /// The daemon's file, as far as a client cares.
    #[derive(Deserialize)]
    struct DaemonFile {
        bus: Option<BusTable>,
    }
    #[derive(Deserialize)]
    struct BusTable {
        domain: Option<toml::Spanned<String>>,
        root: Option<toml::Spanned<String>>,
    }

    let file: DaemonFile = toml::from_str(text).map_err(|e| FileError {
        position: e.span().map(|span| line_col(text, span.start)),
        message: e.message().trim().to_string(),
    })?;
    let mut bus = BusConfig::default();
    let Some(table) = file.bus else {
        return Ok(bus);
    };
    // umbra_msg's messages name the key ("bus domain ...", "bus root ...").
    let invalid = |span: Range<usize>, message: String| FileError {
        position: Some(line_col(text, span.start)),
        message,
    };
    if let Some(domain) = table.domain {
        validate_domain(domain.get_ref()).map_err(|m| invalid(domain.span(), m))?;
        bus.domain = domain.into_inner();
    }
    if let Some(root) = table.root {
        let span = root.span();
        bus.root = PathBuf::from(root.into_inner());
        bus.validate().map_err(|m| invalid(span, m))?;
    }
    Ok(bus)
}

/// 1-based line and column (in characters) of byte `offset` of `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().unwrap_or("").chars().count() + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> Self {
            let dir =
                std::env::temp_dir().join(format!("umbractl-test-{}-{name}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }

        fn file(&self, name: &str, text: &str) -> PathBuf {
            let path = self.0.join(name);
            std::fs::write(&path, text).unwrap();
            path
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn flags(domain: Option<&str>, root: Option<&str>, config: Option<&Path>) -> BusFlags {
        BusFlags {
            domain: domain.map(String::from),
            root: root.map(PathBuf::from),
            config: config.map(Path::to_path_buf),
        }
    }

    const DAEMON_FILE: &str = r#"
# A full daemon config: everything but [bus] domain/root is ignored by umbractl.
[bus]
domain = "robot7"
root = "/run/umbra/iox2"
refresh_ms = 25
some_future_key = true

[log]
level = "info"

[gps]
path = "/dev/ttyUSB0"
baud = 9600
"#;

    #[test]
    fn reads_only_domain_and_root_of_the_bus_table() {
        let bus = bus_from_config_text(DAEMON_FILE).unwrap();
        assert_eq!(bus.domain, "robot7");
        assert_eq!(bus.root, PathBuf::from("/run/umbra/iox2"));
    }

    #[test]
    fn missing_keys_and_tables_take_the_defaults() {
        assert_eq!(bus_from_config_text("").unwrap(), BusConfig::default());
        assert_eq!(
            bus_from_config_text("[gps]\nbaud = 4800\n").unwrap(),
            BusConfig::default()
        );
        assert_eq!(
            bus_from_config_text("[bus]\ndomain = \"test-1\"\n").unwrap(),
            BusConfig::with_domain("test-1")
        );
    }

    #[test]
    fn bad_values_are_located() {
        let e = bus_from_config_text("[log]\n\n[bus]\ndomain = \"a b\"\n").unwrap_err();
        assert_eq!(e.position, Some((4, 10)));
        assert!(e.message.starts_with("bus domain "), "{e:?}");
        assert!(e.message.contains("\"a b\""), "{e:?}");
        let e = bus_from_config_text("[bus]\n  root = \"relative/dir\"\n").unwrap_err();
        assert_eq!(e.position, Some((2, 10)));
        assert!(e.message.starts_with("bus root "), "{e:?}");
        assert!(e.message.contains("absolute"), "{e:?}");
        assert_eq!(
            e.in_file(Path::new("/etc/u.toml")),
            format!("/etc/u.toml:2:10: {}", e.message)
        );
    }

    #[test]
    fn broken_toml_and_wrong_types_are_errors() {
        let e = bus_from_config_text("[bus\ndomain = 1\n").unwrap_err();
        assert_eq!(e.position.map(|p| p.0), Some(1), "{e:?}");
        let e = bus_from_config_text("[bus]\ndomain = 5\n").unwrap_err();
        assert_eq!(e.position, Some((2, 10)), "{e:?}");
        assert!(e.message.contains("invalid type"), "{e:?}");
        assert!(bus_from_config_text("bus = 3\n").is_err());
    }

    #[test]
    fn columns_count_characters() {
        assert_eq!(line_col("a\néé = 1\n", 0), (1, 1));
        assert_eq!(line_col("a\néé = 1\n", 2), (2, 1));
        assert_eq!(line_col("a\néé = 1\n", 6), (2, 3));
    }

    #[test]
    fn domain_flag_wins_and_the_file_is_not_read() {
        let missing = Path::new("/nonexistent/umbrad.toml");
        let bus = select_bus(&flags(Some("bench"), None, Some(missing)), missing).unwrap();
        assert_eq!(bus, BusConfig::with_domain("bench"));
        let bus = select_bus(&flags(Some("bench"), Some("/run/x"), None), missing).unwrap();
        assert_eq!(bus.root, PathBuf::from("/run/x"));
    }

    #[test]
    fn config_flag_then_default_file_then_defaults() {
        let dir = TempDir::new("select");
        let given = dir.file("given.toml", "[bus]\ndomain = \"given\"\n");
        let default = dir.file("default.toml", DAEMON_FILE);
        let bus = select_bus(&flags(None, None, Some(&given)), &default).unwrap();
        assert_eq!(bus.domain, "given");
        let bus = select_bus(&flags(None, None, None), &default).unwrap();
        assert_eq!(bus.domain, "robot7");
        let absent = dir.0.join("absent.toml");
        let bus = select_bus(&flags(None, None, None), &absent).unwrap();
        assert_eq!(bus, BusConfig::default());
    }

    #[test]
    fn root_flag_overrides_the_file() {
        let dir = TempDir::new("root");
        let file = dir.file("umbrad.toml", DAEMON_FILE);
        let bus = select_bus(&flags(None, Some("/tmp/other"), Some(&file)), &file).unwrap();
        assert_eq!(bus.domain, "robot7");
        assert_eq!(bus.root, PathBuf::from("/tmp/other"));
    }

    #[test]
    fn file_errors_are_config_failures_naming_the_file() {
        let dir = TempDir::new("errors");
        let broken = dir.file("broken.toml", "[bus]\ndomain = \"x/y\"\n");
        let f = select_bus(&flags(None, None, None), &broken).unwrap_err();
        assert_eq!(f.exit_code(), 78);
        let message = f.to_string();
        assert!(
            message.starts_with(&format!("{}:2:10: bus domain ", broken.display())),
            "{message}"
        );
        let absent = dir.0.join("absent.toml");
        let f = select_bus(&flags(None, None, Some(&absent)), &absent).unwrap_err();
        assert_eq!(f.exit_code(), 78);
        assert!(f
            .to_string()
            .starts_with(&format!("{}: ", absent.display())));
    }

    #[test]
    fn bad_flags_are_usage_failures() {
        let none = Path::new("/nonexistent/umbrad.toml");
        let f = select_bus(&flags(Some("no/slash"), None, None), none).unwrap_err();
        assert_eq!(f.exit_code(), 64);
        let f = select_bus(&flags(Some("ok"), Some("relative"), None), none).unwrap_err();
        assert_eq!(f.exit_code(), 64);
        let f = select_bus(&flags(None, Some("relative"), None), none).unwrap_err();
        assert_eq!(f.exit_code(), 64);
    }
}
