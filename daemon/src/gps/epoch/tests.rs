//! Unit tests of `gps::epoch`. Pure: no I/O, no clock.

use super::*;
use crate::gps::nmea::parse;

fn with_checksum(body: &str) -> String {
    let sum = body.as_bytes()[1..].iter().fold(0u8, |a, &b| a ^ b);
    format!("{body}*{sum:02X}")
}

/// Feeds sentence bodies (checksums added), the i-th arriving at mono i*1000; returns the
/// fixes each push produced, as (index of the sentence that produced them, fix).
fn run(assembler: &mut EpochAssembler, bodies: &[&str]) -> Vec<(usize, Fix)> {
    let mut out = Vec::new();
    for (i, body) in bodies.iter().enumerate() {
        let line = with_checksum(body);
        let s = match parse(line.as_bytes()) {
            Ok(s) => s,
            Err(e) => panic!("{body}: {e}"),
        };
        assembler.push(&s, (i as u64 + 1) * 1000, &mut |f| out.push((i, f)));
    }
    out
}

fn fixes(bodies: &[&str]) -> Vec<Fix> {
    let mut a = EpochAssembler::new();
    let mut v: Vec<Fix> = run(&mut a, bodies).into_iter().map(|(_, f)| f).collect();
    a.flush(&mut |f| v.push(f));
    v
}

fn close(a: Option<f64>, b: f64) -> bool {
    a.is_some_and(|a| (a - b).abs() < 1e-6)
}

fn hms(h: u32, m: u32, s: u32) -> u32 {
    ((h * 60 + m) * 60 + s) * 1000
}

/// One epoch of a typical receiver: RMC, GGA, GSA, VTG.
fn epoch(t: &str, lat_min: &str) -> [String; 4] {
    [
        format!("$GPRMC,{t},A,48{lat_min},N,01131.000,E,010.0,084.4,230394,003.1,W"),
        format!("$GPGGA,{t},48{lat_min},N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
        "$GPGSA,A,3,04,05,09,12,24,25,29,30,,,,,1.8,0.9,1.5".to_string(),
        "$GPVTG,084.4,T,087.5,M,010.0,N,018.5,K".to_string(),
    ]
}

#[test]
fn combines_one_epoch_into_one_fix() {
    let e = epoch("123519", "07.038");
    let v: Vec<&str> = e.iter().map(String::as_str).collect();
    let f = fixes(&v);
    assert_eq!(f.len(), 1);
    let f = f[0];
    assert_eq!(f.mode, 3);
    assert_eq!(f.time_of_day_ms, Some(hms(12, 35, 19)));
    // 1994-03-23T12:35:19Z
    assert_eq!(f.utc_ns, Some(764_426_119_000_000_000));
    assert!(close(f.lat_deg, 48.0 + 7.038 / 60.0));
    assert!(close(f.lon_deg, 11.0 + 31.0 / 60.0));
    assert!(close(f.alt_msl_m, 545.4));
    assert!(close(f.alt_hae_m, 545.4 + 46.9));
    assert!(close(f.speed_mps, 10.0 * 1852.0 / 3600.0));
    assert!(close(f.track_deg, 84.4));
    assert_eq!(f.sats_used, Some(8));
    assert!(close(f.hdop, 0.9) && close(f.pdop, 1.8) && close(f.vdop, 1.5));
    assert!(close(f.magvar_deg, -3.1));
    assert_eq!(
        (f.quality, f.rmc_valid, f.frozen),
        (Some(1), Some(true), false)
    );
    assert_eq!(f.mono_ns, 4000);
}

#[test]
fn learns_the_cycle_ender_and_emits_on_it() {
    let mut a = EpochAssembler::new();
    let mut bodies: Vec<String> = Vec::new();
    for t in ["120000", "120001", "120002", "120003", "120004"] {
        bodies.extend(epoch(t, "07.038"));
    }
    let v: Vec<&str> = bodies.iter().map(String::as_str).collect();
    let out = run(&mut a, &v);
    // Epochs 1 and 2 end with VTG and are closed by the next RMC; from then on the VTG
    // (index 4k+3) emits its own epoch.
    let at: Vec<usize> = out.iter().map(|(i, _)| *i).collect();
    assert_eq!(at, vec![4, 8, 11, 15, 19]);
    let times: Vec<Option<u32>> = out.iter().map(|(_, f)| f.time_of_day_ms).collect();
    assert_eq!(
        times,
        (0..5).map(|s| Some(hms(12, 0, s))).collect::<Vec<_>>()
    );
    // mono_ns is the arrival of the epoch's last sentence either way.
    assert!(out.iter().all(|(_, f)| f.mono_ns % 4000 == 0));
}

#[test]
fn a_premature_ender_reopens_the_epoch() {
    let mut a = EpochAssembler::new();
    let mut bodies: Vec<String> = Vec::new();
    for t in ["120000", "120001", "120002"] {
        bodies.extend(epoch(t, "07.038"));
    }
    // Now the receiver adds a GLL after its VTG, with the same time.
    bodies.extend(epoch("120003", "07.038"));
    bodies.push("$GPGLL,4807.100,N,01131.000,E,120003,A".into());
    bodies.extend(epoch("120004", "07.038"));
    bodies.push("$GPGLL,4807.100,N,01131.000,E,120004,A".into());
    let v: Vec<&str> = bodies.iter().map(String::as_str).collect();
    let mut out = run(&mut a, &v);
    a.flush(&mut |f| out.push((usize::MAX, f)));
    let times: Vec<Option<u32>> = out.iter().map(|(_, f)| f.time_of_day_ms).collect();
    // 12:00:03 is emitted at its (premature) VTG, then again with the GLL merged in when
    // the next epoch begins; the ender is forgotten.
    assert_eq!(
        times,
        [0, 1, 2, 3, 3, 4].map(|s| Some(hms(12, 0, s))).to_vec()
    );
    assert_eq!(out[3].1, Fix { ..out[3].1 });
    assert_eq!(out[4].1.mono_ns, 17_000);
    assert_eq!(out[4].1.mode, 3);
    assert!(close(out[4].1.speed_mps, 10.0 * 1852.0 / 3600.0));
}

#[test]
fn few_millisecond_jitter_stays_in_the_epoch() {
    // eXplorist210: GLL at .303 / .297, GGA and RMC at .30
    let f = fixes(&[
        "$GPGLL,5313.2228,N,00634.4228,E,200620.303,A",
        "$GPGGA,200620.30,5313.2228,N,00634.4228,E,1,05,2.5,00000,M,,,,",
        "$GPRMC,200620.30,A,5313.2228,N,00634.4228,E,00.0,000.0,200506,00,W",
        "$GPGLL,5313.2227,N,00634.4228,E,200621.297,A",
        "$GPGGA,200621.30,5313.2227,N,00634.4228,E,1,05,2.6,00000,M,,,,",
        "$GPRMC,200621.30,A,5313.2227,N,00634.4228,E,00.0,000.0,200506,00,W",
    ]);
    let t: Vec<Option<u32>> = f.iter().map(|f| f.time_of_day_ms).collect();
    assert_eq!(
        t,
        vec![Some(hms(20, 6, 20) + 300), Some(hms(20, 6, 21) + 300)]
    );
}

#[test]
fn garmin_gll_one_second_later_is_its_own_epoch() {
    // garmin48: RMC/GGA at t, GLL at t+1, then PGRMZ.
    let f = fixes(&[
        "$GPRMC,225308,A,4527.458,S,16709.165,E,000.0,094.5,060601,024.1,E",
        "$GPGGA,225308,4527.458,S,16709.165,E,1,05,2.1,14.7,M,1.1,M,,",
        "$GPGSA,A,3,01,,,,13,20,22,,,,28,,3.1,2.1,2.0",
        "$PGRME,9.1,M,15.0,M,12.0,M",
        "$GPGLL,4527.459,S,16709.165,E,225309,A",
        "$PGRMZ,48,f,3",
        "$GPRMC,225310,A,4527.458,S,16709.165,E,000.0,094.5,060601,024.1,E",
    ]);
    assert_eq!(f.len(), 3);
    assert_eq!(f[0].time_of_day_ms, Some(hms(22, 53, 8)));
    assert!(close(f[0].alt_msl_m, 14.7));
    assert!(close(f[0].epe_h_m, 9.1 * CEP50_TO_DRMS));
    assert!(close(f[0].epe_v_m, 15.0 * VERTICAL50_TO_SIGMA));
    assert_eq!(f[1].time_of_day_ms, Some(hms(22, 53, 9)));
    assert_eq!(f[1].mode, 3);
    assert!(close(f[1].lat_deg, -(45.0 + 27.459 / 60.0)));
    assert!(close(f[1].alt_msl_m, 48.0 * 0.3048));
    assert_eq!(f[1].speed_mps, None);
    // The date carries over to the GLL epoch.
    assert_eq!(
        f[1].utc_ns.map(|n| n % 86_400_000_000_000),
        Some(i64::from(hms(22, 53, 9)) * 1_000_000)
    );
}

#[test]
fn a_repeated_gga_timestamp_is_a_frozen_receiver() {
    let f = fixes(&[
        "$GPGGA,120000,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
        "$GPGSA,A,3,04,05,09,12,24,25,29,30,,,,,1.8,0.9,1.5",
        "$GPGGA,120000,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
        "$GPGSA,A,3,04,05,09,12,24,25,29,30,,,,,1.8,0.9,1.5",
    ]);
    assert_eq!(f.len(), 2);
    assert!(!f[0].frozen);
    assert_eq!(f[0].mode, 3);
    assert!(f[1].frozen);
    assert_eq!(f[1].mode, 1);
    assert_eq!(f[1].lat_deg, None);
}

#[test]
fn epochs_without_time_are_closed_by_repetition() {
    // foretrex-201 before its first fix: no time anywhere.
    let f = fixes(&[
        "$GPGLL,,,,,,V,N",
        "$PGRME,,M,,M,,M",
        "$PGRMZ,,f,1",
        "$GPRMC,,V,,,,,,,260810,1.0,E,N",
        "$GPGGA,,,,,,0,00,,,M,,M,,",
        "$GPGSA,A,1,,,,,,,,,,,,,,,",
        "$GPGSV,3,1,12,03,57,171,00,06,46,153,00,08,06,303,00,11,17,274,00",
        "$GPGLL,,,,,,V,N",
        "$PGRME,,M,,M,,M",
    ]);
    assert_eq!(f.len(), 2);
    assert_eq!(f[0].mode, 1);
    assert_eq!((f[0].time_of_day_ms, f[0].utc_ns), (None, None));
    assert_eq!(f[0].rmc_valid, Some(false));
    assert_eq!(f[0].sats_visible, Some(12));
}

#[test]
fn nothing_seen_is_mode_0_and_no_fix_is_mode_1() {
    let f = fixes(&["$GPGSV,1,1,00,,,,,,,,,,,,,,,,"]);
    assert_eq!(f[0].mode, 0);
    let f = fixes(&["$GPRMC,120316,V,4221.4394,N,01321.9948,E,000.0,000.0,150305,001.4,E"]);
    assert_eq!(f[0].mode, 1);
    assert_eq!((f[0].lat_deg, f[0].speed_mps), (None, None));
}

#[test]
fn simulator_mode_is_no_fix() {
    // GPSmap-76S: RMC V and GLL V beside a quality-8 GGA and a 3D GSA.
    let f = fixes(&[
        "$GPRMC,125106,V,3854.5087,N,07726.4523,W,0.0,0.0,241011,10.5,W,S",
        "$GPGGA,125106,3854.5087,N,07726.4523,W,8,10,2.0,268.8,M,-33.9,M,,",
        "$GPGSA,A,3,03,07,08,11,13,16,19,23,24,28,,,3.6,2.0,3.0",
        "$GPGLL,3854.5087,N,07726.4523,W,125106,V,S",
    ]);
    assert_eq!(f[0].mode, 1);
    assert_eq!(f[0].quality, Some(8));
    assert_eq!(f[0].lat_deg, None);
}

#[test]
fn mode_follows_gsa_gga_and_gns() {
    // GGA with altitude and >= 4 satellites: 3D; GSA 2D is not taken while an altitude is
    // known (gpsd's rule).
    let f = fixes(&[
        "$GNGGA,135651.997,5543.0328,N,03724.7198,E,1,06,01.8,165.6,M,14.6,M,,",
        "$GNRMC,135651.997,A,5543.0328,N,03724.7198,E,00.00,129.5,051209,,,A",
        "$GNGSA,A,2,19,27,,,,,,,,,,,02.1,01.8,00.9",
    ]);
    assert_eq!(f[0].mode, 3);
    // GGA without altitude: 2D.
    let f = fixes(&["$GPGGA,120000,4807.038,N,01131.000,E,1,08,0.9,,M,,M,,"]);
    assert_eq!(f[0].mode, 2);
    assert_eq!(f[0].alt_msl_m, None);
    // Fewer than 3 satellites: no fix.
    let f = fixes(&["$GPGGA,120000,4807.038,N,01131.000,E,1,02,0.9,545.4,M,,M,,"]);
    assert_eq!(f[0].mode, 1);
    // GNS with N: no fix; valid with altitude: 3D.
    let f = fixes(&["$GNGNS,074150.799,,,,,NNNN,00,,,0.0,,0000"]);
    assert_eq!(f[0].mode, 1);
    let f = fixes(&["$GNGNS,074156.799,3114.8902,N,12135.2443,E,AANN,10,0.9,190.7,8.3,,"]);
    assert_eq!(f[0].mode, 3);
    assert!(close(f[0].alt_hae_m, 199.0));
}

#[test]
fn headings_from_hdg_and_hdt() {
    // HDG with its own variation.
    let f = fixes(&[
        "$GPRMC,120000,A,4807.038,N,01131.000,E,0.0,0.0,230394,003.1,W",
        "$HCHDG,100.0,2.0,E,5.0,W",
    ]);
    assert!(close(f[0].heading_mag_deg, 102.0));
    assert!(close(f[0].heading_true_deg, 97.0));
    // HDG without variation takes RMC's.
    let f = fixes(&[
        "$GPRMC,120000,A,4807.038,N,01131.000,E,0.0,0.0,230394,003.1,W",
        "$HCHDG,359.0,,,,",
    ]);
    assert!(close(f[0].heading_mag_deg, 359.0));
    assert!(close(f[0].heading_true_deg, 355.9));
    // Neither: magnetic only.
    let f = fixes(&[
        "$GPRMC,120000,A,4807.038,N,01131.000,E,0.0,0.0,230394,,",
        "$HCHDG,10.0,,,,",
    ]);
    assert!(close(f[0].heading_mag_deg, 10.0));
    assert_eq!(f[0].heading_true_deg, None);
    // HDT wins for the true heading; wraps around north.
    let f = fixes(&["$HCHDG,358.0,,,5.0,E", "$HEHDT,1.5,T"]);
    assert!(close(f[0].heading_true_deg, 1.5));
    let f = fixes(&["$HCHDG,358.0,,,5.0,E"]);
    assert!(close(f[0].heading_true_deg, 3.0));
}

#[test]
fn gst_gives_the_error_estimate() {
    let f = fixes(&[
        "$GNGGA,223745.00,3806.62964,N,12237.61382,W,1,12,0.64,83.1,M,-29.5,M,,",
        "$GNGST,223745.00,18,2.4,1.6,83,3.0,4.0,3.8",
    ]);
    assert!(close(f[0].epe_h_m, 5.0));
    assert!(close(f[0].epe_v_m, 3.8));
    assert!(close(f[0].std_lat_m, 3.0) && close(f[0].std_lon_m, 4.0));
}

#[test]
fn route_status_from_rmb() {
    let f = fixes(&[
        "$GPRMC,120000,A,4807.038,N,01131.000,E,0.0,0.0,230394,,",
        "$GPRMB,A,0.66,L,003,WAYPOINT-WITH-A-LONG-NAME,4917.24,N,12309.57,W,001.3,052.5,000.5,A,A",
    ]);
    let Some(r) = f[0].route else {
        panic!("no route")
    };
    assert!(r.valid && r.arrived);
    assert!(close(r.xte_m, 0.66 * 1852.0));
    assert_eq!(r.steer, Some(b'L'));
    assert_eq!(r.origin.as_str(), "003");
    assert_eq!(r.destination.as_str(), "WAYPOINT-WITH-A-");
    assert!(close(r.range_m, 1.3 * 1852.0));
    assert!(close(r.bearing_true_deg, 52.5));
    assert!(close(r.closing_mps, 0.5 * 1852.0 / 3600.0));
}

#[test]
fn sats_visible_sums_constellations() {
    let f = fixes(&[
        "$GNRMC,120000,A,4807.038,N,01131.000,E,0.0,0.0,230394,,",
        "$GPGSV,1,1,03,01,40,083,46,02,17,308,41,12,07,344,39",
        "$GLGSV,1,1,02,66,18,048,,67,72,050,32",
        "$GAGSV,1,1,01,02,00,179,,1",
        "$GAGSV,1,1,01,02,00,179,,7",
    ]);
    assert_eq!(f[0].sats_visible, Some(6));
}

#[test]
fn the_date_rolls_over_at_midnight() {
    let f = fixes(&[
        "$GPRMC,235959,A,4807.038,N,01131.000,E,0.0,0.0,311299,,",
        "$GPGGA,000000,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
    ]);
    // 2000-01-01T00:00:00Z
    assert_eq!(f[1].utc_ns, Some(946_684_800_000_000_000));
    assert_eq!(f[0].utc_ns, Some(946_684_799_000_000_000));
}

#[test]
fn no_date_no_utc() {
    let f = fixes(&["$GPGGA,120000,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"]);
    assert_eq!(f[0].time_of_day_ms, Some(hms(12, 0, 0)));
    assert_eq!(f[0].utc_ns, None);
}

#[test]
fn next_day_rolls_over_february() {
    assert_eq!(
        next_day(Date {
            year: 2024,
            month: 2,
            day: 28
        }),
        Date {
            year: 2024,
            month: 2,
            day: 29
        }
    );
    assert_eq!(
        next_day(Date {
            year: 2023,
            month: 2,
            day: 28
        }),
        Date {
            year: 2023,
            month: 3,
            day: 1
        }
    );
}

#[test]
fn unsupported_sentences_extend_the_epoch_but_add_nothing() {
    let mut a = EpochAssembler::new();
    let line = with_checksum("$GPGGA,120000,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,");
    let other = with_checksum("$GPBOD,,T,,M,,");
    let mut out = Vec::new();
    let (Ok(g), Ok(o)) = (parse(line.as_bytes()), parse(other.as_bytes())) else {
        panic!("parse")
    };
    a.push(&o, 1, &mut |f| out.push(f));
    a.push(&g, 2, &mut |f| out.push(f));
    a.push(&o, 3, &mut |f| out.push(f));
    a.flush(&mut |f| out.push(f));
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].mono_ns, 3);
}

#[test]
fn last_time_of_day_is_the_last_emitted_fix() {
    let mut a = EpochAssembler::new();
    assert_eq!(a.last_time_of_day_ms(), None);
    let mut bodies: Vec<String> = Vec::new();
    bodies.extend(epoch("120000", "07.038"));
    bodies.extend(epoch("120001", "07.038"));
    let v: Vec<&str> = bodies.iter().map(String::as_str).collect();
    run(&mut a, &v);
    assert_eq!(a.last_time_of_day_ms(), Some(hms(12, 0, 0)));
    a.flush(&mut |_| {});
    assert_eq!(a.last_time_of_day_ms(), Some(hms(12, 0, 1)));
}

/// Pushes one epoch's sentences at `mono_ns`; returns the fixes they produced.
fn push_epoch(a: &mut EpochAssembler, bodies: &[String], mono_ns: u64) -> Vec<Fix> {
    let mut out = Vec::new();
    for body in bodies {
        let line = with_checksum(body);
        let s = parse(line.as_bytes()).unwrap();
        a.push(&s, mono_ns, &mut |f| out.push(f));
    }
    out
}

#[test]
fn an_epoch_goes_out_once_when_the_line_goes_quiet() {
    let mut a = EpochAssembler::new();
    assert_eq!(a.pending_since_ns(), None);
    assert!(push_epoch(&mut a, &epoch("120000", "07.038"), 1000).is_empty());
    assert_eq!(a.pending_since_ns(), Some(1000));
    let mut out = Vec::new();
    a.flush_quiet(&mut |f| out.push(f));
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].time_of_day_ms, Some(hms(12, 0, 0)));
    assert_eq!((out[0].mono_ns, out[0].sats_used), (1000, Some(8)));
    assert_eq!(a.pending_since_ns(), None);
    // Nothing left to emit: a second flush emits nothing.
    a.flush_quiet(&mut |f| out.push(f));
    assert_eq!(out.len(), 1);
    // A late sentence of the same time is dropped and counted, not a second epoch.
    let late = ["$GPGGA,120000,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,".to_string()];
    assert!(push_epoch(&mut a, &late, 1500).is_empty());
    assert_eq!((a.late_sentences(), a.pending_since_ns()), (1, None));
    // The next epoch is assembled as usual.
    assert!(push_epoch(&mut a, &epoch("120001", "07.039"), 2000).is_empty());
    a.flush_quiet(&mut |f| out.push(f));
    assert_eq!(out.len(), 2);
    assert_eq!(out[1].time_of_day_ms, Some(hms(12, 0, 1)));
}

#[test]
fn the_cycle_ender_is_learned_from_quiet_lines_too() {
    // A 1 Hz receiver whose epochs are each followed by silence: every epoch goes out on
    // silence until the ender (VTG) is learned; then on its VTG, at once.
    let mut a = EpochAssembler::new();
    let mut at_ender = Vec::new();
    for (n, t) in ["120000", "120001", "120002", "120003"].iter().enumerate() {
        let emitted = push_epoch(&mut a, &epoch(t, "07.038"), (n as u64 + 1) * 1000);
        at_ender.push(emitted.len());
        a.flush_quiet(&mut |_| {});
    }
    assert_eq!(at_ender, [0, 0, 1, 1]);
}
