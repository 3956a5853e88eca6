//! umbrad: the umbra positioning daemon as a library.

pub mod gps;
