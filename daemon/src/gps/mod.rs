//! GPS: NMEA codec, epoch assembly and quality gate.
