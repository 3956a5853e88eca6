//! `umbrad`'s commands besides running the daemon: `umbrad replay` (a record onto the bus, as
//! JSON lines, or its frames as images), `umbrad laser-solve` (planes from image files), and
//! the record `--record` starts. Each says what went wrong on stderr and returns its exit code
//! (sysexits.h, as documented in docs/record-replay.md and docs/laser.md).

pub(crate) mod laser_solve;
pub(crate) mod record;
pub(crate) mod replay;

/// sysexits.h EX_CONFIG: the configuration is invalid.
pub(crate) const EX_CONFIG: u8 = 78;
/// sysexits.h EX_DATAERR: the record is not one this umbrad can replay.
pub(crate) const EX_DATAERR: u8 = 65;
/// sysexits.h EX_USAGE: a bad option value.
pub(crate) const EX_USAGE: u8 = 64;
/// sysexits.h EX_NOINPUT: the record cannot be read.
pub(crate) const EX_NOINPUT: u8 = 66;
/// sysexits.h EX_CANTCREAT: the record cannot be created.
pub(crate) const EX_CANTCREAT: u8 = 73;
