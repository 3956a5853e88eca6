//! umbra-sim: a simulated robot and world that drive the real daemon closed-loop through its
//! real device paths (NMEA on a pty, sonar streams on ptys) and the bus (camera frames on
//! `frames`).
pub mod camera;
pub mod daemon;
pub mod frames;
pub mod gps;
pub mod pool;
pub mod pty;
pub mod report;
pub mod robot;
pub mod run;
pub mod scenario;
pub mod setup;
pub mod sonar;
pub mod world;
