//! [`Invalid`]: a configuration value that failed validation, named by its key path, the one
//! error type of every section's `validate` (`[bus]`, `[gps]` and `[gps.gate]`, `[sonar]` and
//! its models, obstacle thresholds and mounts, `[[camera]]`, ...).
//!
//! A leaf: it imports nothing of the crate, so that the domains' pure parts (`gps/gate.rs`,
//! `sonar/model.rs`) can return it. Each `validate` names keys relative to its own table, and
//! whoever holds that table prefixes its name ([`Invalid::within`], [`Invalid::at_index`]); the
//! configuration file's loader finally turns the full path into `FILE:LINE:COL: key: message`.

use std::fmt;

/// A value that failed validation: its key path (`["gps", "gate", "max_hdop"]`; an element of
/// an array of tables by its index, `["sonar", "sensors", "2", "id"]`) and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Invalid {
    /// The key's path from the table that reported it; empty for that table itself.
    pub key: Vec<String>,
    /// What is wrong with the value.
    pub message: String,
}

impl Invalid {
    /// The value at `key` (its parts, outermost first) is wrong because of `message`.
    pub fn new(key: &[&str], message: impl Into<String>) -> Self {
        Self {
            key: key.iter().map(|part| part.to_string()).collect(),
            message: message.into(),
        }
    }

    /// The same error seen from the table that holds this one under `parent`: its path is
    /// prefixed with `parent`'s parts (dot-separated: `"sonar"`, `"models.hc_sr04"`).
    pub fn within(mut self, parent: &str) -> Self {
        self.key.splice(0..0, parent.split('.').map(str::to_string));
        self
    }

    /// The same error seen from the array that holds this one's table as element `index`.
    pub fn at_index(mut self, index: usize) -> Self {
        self.key.insert(0, index.to_string());
        self
    }

    /// The key path as the file spells it, dot-separated (`gps.gate.max_hdop`).
    pub fn key_path(&self) -> String {
        self.key.join(".")
    }
}

/// `key.path: message`, the text of a configuration error after its place in the file.
impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.key_path(), self.message)
    }
}

impl std::error::Error for Invalid {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_build_the_path_from_the_inside_out() {
        let e = Invalid::new(&["mount", "x_m"], "too far")
            .at_index(2)
            .within("sensors")
            .within("sonar");
        assert_eq!(e.key, ["sonar", "sensors", "2", "mount", "x_m"]);
        assert_eq!(e.to_string(), "sonar.sensors.2.mount.x_m: too far");
        let e = Invalid::new(&["period_ms"], "0").within("models.hc_sr04");
        assert_eq!(e.key_path(), "models.hc_sr04.period_ms");
        // A table's own error (a missing key) names the table.
        assert_eq!(
            Invalid::new(&[], "missing").within("gps").to_string(),
            "gps: missing"
        );
    }
}
