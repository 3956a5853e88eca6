//! Unit tests of `gps::nmea`. Pure: no I/O, no clock.

use super::*;

/// Appends `*hh` with the right checksum to `body` (which starts with `$` or `!`).
fn with_checksum(body: &str) -> String {
    let sum = body.as_bytes()[1..].iter().fold(0u8, |a, &b| a ^ b);
    format!("{body}*{sum:02X}")
}

fn parse_ok(body: &str) -> Sentence<'static> {
    let s: &'static str = Box::leak(with_checksum(body).into_boxed_str());
    match parse(s.as_bytes()) {
        Ok(s) => s,
        Err(e) => panic!("{body}: {e}"),
    }
}

fn parse_err(body: &str) -> ParseError {
    match parse(with_checksum(body).as_bytes()) {
        Ok(s) => panic!("{body}: parsed as {s:?}"),
        Err(e) => e,
    }
}

fn close(a: Option<f64>, b: f64) -> bool {
    a.is_some_and(|a| (a - b).abs() < 1e-9)
}

/// Frames `input` pushed in chunks of `chunk` bytes.
fn frames(input: &[u8], chunk: usize) -> Vec<Result<Vec<u8>, FrameError>> {
    let mut f = Framer::new();
    let mut out = Vec::new();
    for c in input.chunks(chunk.max(1)) {
        f.push(c, |r| out.push(r.map(<[u8]>::to_vec)));
    }
    if let Some(e) = f.finish() {
        out.push(Err(e));
    }
    out
}

// --- framing ------------------------------------------------------------------------------

#[test]
fn frames_every_terminator_variant_and_any_chunking() {
    let input = b"$A*00\r\n$B*00\n$C*00\r$D*00\n\r$E*00\r\n";
    for chunk in [1, 2, 3, 7, 100] {
        let got = frames(input, chunk);
        let want: Vec<Result<Vec<u8>, FrameError>> = ["$A*00", "$B*00", "$C*00", "$D*00", "$E*00"]
            .iter()
            .map(|s| Ok(s.as_bytes().to_vec()))
            .collect();
        assert_eq!(got, want, "chunk {chunk}");
    }
}

#[test]
fn skips_garbage_and_nul_runs_between_sentences() {
    let input = b"\0\0\0\0garbage \xff\xfe$GPGGA*56\r\n\0\0\0  \r\n!AIVDM*00\n";
    let got = frames(input, 5);
    assert_eq!(
        got,
        vec![Ok(b"$GPGGA*56".to_vec()), Ok(b"!AIVDM*00".to_vec())]
    );
}

#[test]
fn a_start_character_mid_line_truncates_the_first_sentence() {
    // Two sentences merged on one line, as seen from real receivers.
    let gll = with_checksum("$GPGLL,4916.45,N,12311.12,W,225444,A");
    let input = format!("$GPGGA,0301{gll}\r\n");
    let got = frames(input.as_bytes(), 4);
    assert_eq!(got, vec![Err(FrameError::Truncated), Ok(gll.into_bytes())]);
}

#[test]
fn a_complete_sentence_ended_by_the_next_start_is_kept() {
    let got = frames(b"$A*00$B*00\n", 3);
    assert_eq!(got, vec![Ok(b"$A*00".to_vec()), Ok(b"$B*00".to_vec())]);
}

#[test]
fn non_printable_bytes_reject_the_sentence() {
    // et-332: ANSI escape sequences spliced into a GSA.
    let input = b"$GPGSA,A,3,26,15*3\x1b[H\x1b[J3\r\n$GPA*00\r\n";
    let got = frames(input, 2);
    assert_eq!(
        got,
        vec![Err(FrameError::NonPrintable(0x1b)), Ok(b"$GPA*00".to_vec())]
    );
    // A NUL inside a sentence (cold boot).
    assert_eq!(
        frames(b"$GPG\0\0GA*00\n$X*00\n", 1),
        vec![Err(FrameError::NonPrintable(0)), Ok(b"$X*00".to_vec())]
    );
}

#[test]
fn overlong_lines_are_discarded_up_to_the_next_start() {
    let mut input = b"$".to_vec();
    input.extend(std::iter::repeat_n(b'A', MAX_SENTENCE_LEN + 40));
    input.extend_from_slice(b"\r\n$OK*00\r\n");
    for chunk in [1, 13, 1000] {
        assert_eq!(
            frames(&input, chunk),
            vec![Err(FrameError::Overlong), Ok(b"$OK*00".to_vec())],
            "chunk {chunk}"
        );
    }
    // Exactly at the limit is fine.
    let mut exact = b"$".to_vec();
    exact.extend(std::iter::repeat_n(b'A', MAX_SENTENCE_LEN - 1));
    let mut line = exact.clone();
    line.push(b'\n');
    assert_eq!(frames(&line, 7), vec![Ok(exact)]);
}

#[test]
fn an_unterminated_sentence_at_the_end_is_truncated() {
    assert_eq!(frames(b"$GPGGA,1", 3), vec![Err(FrameError::Truncated)]);
}

// --- checksum -----------------------------------------------------------------------------

#[test]
fn checksum_missing_bad_hex_and_mismatch_are_rejected() {
    assert_eq!(parse(b"$GPGGA,1,2,3"), Err(ParseError::ChecksumMissing));
    assert_eq!(parse(b"$GPGGA,1*4"), Err(ParseError::ChecksumBadHex));
    assert_eq!(parse(b"$GPGGA,1*4G"), Err(ParseError::ChecksumBadHex));
    assert_eq!(parse(b"$GPGGA,1*4A1"), Err(ParseError::ChecksumBadHex));
    assert!(matches!(
        parse(b"$GPBOD,,T,,M,,*48"),
        Err(ParseError::ChecksumMismatch {
            stated: 0x48,
            computed: 0x47
        })
    ));
    for e in [
        ParseError::ChecksumMissing,
        ParseError::ChecksumBadHex,
        ParseError::ChecksumMismatch {
            stated: 0,
            computed: 1,
        },
    ] {
        assert!(e.is_checksum());
    }
    assert!(!ParseError::BadField(1).is_checksum());
}

#[test]
fn lowercase_checksum_hex_is_accepted() {
    // $GPRMB,V,,,,,,,,,,,,A,S*0E with a lowercase digit.
    assert!(parse(b"$GPRMB,V,,,,,,,,,,,,A,S*0e").is_ok());
    assert!(parse(b"$PGRME,15.0,M,22.5,M,27.0,M*1a").is_ok());
    assert!(parse(b"$PGRME,15.0,M,22.5,M,27.0,M*1A").is_ok());
}

#[test]
fn bad_addresses_are_malformed() {
    assert_eq!(parse(b"GPGGA*00"), Err(ParseError::BadAddress));
    assert_eq!(
        parse(&with_checksum("$,1,2").into_bytes()),
        Err(ParseError::BadAddress)
    );
    assert_eq!(
        parse(&with_checksum("$GP GA,1").into_bytes()),
        Err(ParseError::BadAddress)
    );
}

// --- sentence types -----------------------------------------------------------------------

#[test]
fn gga_decodes_every_field() {
    let Sentence::Gga(g) =
        parse_ok("$GPGGA,123519.25,4807.038,N,01131.324,E,1,08,0.9,545.4,M,46.9,M,3.2,0120")
    else {
        panic!("not GGA")
    };
    assert_eq!(g.talker.as_str(), "GP");
    assert_eq!(g.time_ms, Some((12 * 3600 + 35 * 60 + 19) * 1000 + 250));
    assert!(close(g.lat_deg, 48.0 + 7.038 / 60.0));
    assert!(close(g.lon_deg, 11.0 + 31.324 / 60.0));
    assert_eq!((g.quality, g.sats_used), (Some(1), Some(8)));
    assert!(close(g.hdop, 0.9));
    assert!(close(g.alt_msl_m, 545.4));
    assert!(close(g.geoid_sep_m, 46.9));
    assert!(close(g.dgps_age_s, 3.2));
    assert_eq!(g.dgps_station, Some(120));
}

#[test]
fn empty_fields_are_none_not_zero() {
    let Sentence::Gga(g) = parse_ok("$GPGGA,,,,,,0,00,,,M,,M,,") else {
        panic!("not GGA")
    };
    assert_eq!(g.time_ms, None);
    assert_eq!((g.lat_deg, g.lon_deg), (None, None));
    assert_eq!(g.quality, Some(0));
    assert_eq!(g.sats_used, Some(0));
    assert_eq!((g.hdop, g.alt_msl_m, g.geoid_sep_m), (None, None, None));
    // An empty quality is unknown, not "no fix".
    let Sentence::Gga(g) = parse_ok("$GPGGA,120000,4807.038,N,01131.324,E,,08,0.9,545.4,M,,M,,")
    else {
        panic!("not GGA")
    };
    assert_eq!(g.quality, None);
}

#[test]
fn southern_and_western_hemispheres_are_negative() {
    let Sentence::Gll(g) = parse_ok("$GPGLL,4527.458,S,16709.165,W,225309,A") else {
        panic!("not GLL")
    };
    assert!(close(g.lat_deg, -(45.0 + 27.458 / 60.0)));
    assert!(close(g.lon_deg, -(167.0 + 9.165 / 60.0)));
    assert_eq!(g.status, Some(b'A'));
    assert_eq!(g.time_ms, Some((22 * 3600 + 53 * 60 + 9) * 1000));
}

#[test]
fn a_lone_coordinate_without_hemisphere_is_unknown() {
    let Sentence::Gll(g) = parse_ok("$GPGLL,4527.458,,16709.165,W,225309,A") else {
        panic!("not GLL")
    };
    assert_eq!((g.lat_deg, g.lon_deg), (None, None));
}

#[test]
fn any_talker_decodes_the_standard_types() {
    for talker in ["GP", "GN", "GL", "GA", "GB", "BD", "GQ", "HC", "II"] {
        let s = parse_ok(&format!(
            "${talker}RMC,074157.799,A,3114.8902,N,12135.2443,E,0.32,4.94,250215,,,A"
        ));
        let Sentence::Rmc(r) = s else {
            panic!("{talker}: {s:?}")
        };
        assert_eq!(r.talker.as_str(), talker);
        assert!(r.is_valid());
    }
}

#[test]
fn rmc_decodes_every_field() {
    let Sentence::Rmc(r) =
        parse_ok("$GPRMC,225446.33,A,4916.45,N,12311.12,W,000.5,054.7,191194,020.3,E,A,V")
    else {
        panic!("not RMC")
    };
    assert_eq!(r.status, Some(b'A'));
    assert!(close(r.speed_kn, 0.5));
    assert!(close(r.course_true_deg, 54.7));
    assert_eq!(
        r.date,
        Some(Date {
            year: 1994,
            month: 11,
            day: 19
        })
    );
    assert!(close(r.magvar_deg, 20.3));
    assert_eq!((r.faa_mode, r.nav_status), (Some(b'A'), Some(b'V')));

    let Sentence::Rmc(r) =
        parse_ok("$GPRMC,125106,V,3854.5087,N,07726.4523,W,0.0,0.0,241011,10.5,W,S")
    else {
        panic!("not RMC")
    };
    assert!(!r.is_valid());
    assert!(close(r.magvar_deg, -10.5));
    assert_eq!(r.date.map(|d| d.year), Some(2011));
}

#[test]
fn two_digit_years_resolve_around_1980() {
    assert_eq!(year_from_two_digits(80), 1980);
    assert_eq!(year_from_two_digits(99), 1999);
    assert_eq!(year_from_two_digits(0), 2000);
    assert_eq!(year_from_two_digits(79), 2079);
}

#[test]
fn an_odd_magnetic_variation_direction_makes_only_that_field_unknown() {
    // motorola-t805 sends "0,N" where the variation and its direction belong.
    let Sentence::Rmc(r) = parse_ok("$GPRMC,212607.891,V,,,,,,,181207,0,N") else {
        panic!("not RMC")
    };
    assert_eq!(r.magvar_deg, None);
}

#[test]
fn the_pole_written_as_60_minutes_decodes() {
    // MTK cold start: 89 degrees 60 minutes.
    let Sentence::Gga(g) =
        parse_ok("$GPGGA,235946.005,8960.000000,N,00000.000000,E,0,0,,137.000,M,13.000,M,,")
    else {
        panic!("not GGA")
    };
    assert!(close(g.lat_deg, 90.0));
    assert_eq!(
        parse_err("$GPGGA,235946.005,9100.0,N,00000.0,E,0,0,,137.000,M,13.000,M,,"),
        ParseError::BadField(2)
    );
}

#[test]
fn gsa_lists_prns_and_filters_dops() {
    let Sentence::Gsa(g) = parse_ok("$GNGSA,A,3,13,16,21,15,10,29,27,20,,,,,1.05,0.64,0.83,1")
    else {
        panic!("not GSA")
    };
    assert_eq!(g.mode, Some(3));
    assert_eq!(g.selection, Some(b'A'));
    assert_eq!(g.prns(), &[13, 16, 21, 15, 10, 29, 27, 20]);
    assert!(close(g.pdop, 1.05) && close(g.hdop, 0.64) && close(g.vdop, 0.83));
    assert_eq!(g.system_id, Some(1));

    // 99.99 means invalid; so does anything outside 0.01..=89.99.
    let Sentence::Gsa(g) = parse_ok("$GPGSA,A,1,,,,,,,,,,,,,99.99,0.00,90.0") else {
        panic!("not GSA")
    };
    assert_eq!((g.pdop, g.hdop, g.vdop), (None, None, None));
    assert_eq!(g.prn_count, 0);

    // beidou-bd: a float where the system ID belongs is not an ID.
    let Sentence::Gsa(g) = parse_ok("$BDGSA,A,3,01,02,03,04,,,,,,,,,1.0,0.6,0.8,1.5") else {
        panic!("not GSA")
    };
    assert_eq!(g.system_id, None);
}

#[test]
fn too_few_fields_is_malformed_like_gpsd() {
    // i.Trek M3's four-field GSA (gpsd needs 17 data fields).
    assert_eq!(
        parse_err("$GPGSA,A,1,,"),
        ParseError::TooFewFields { needed: 17, got: 4 }
    );
    // holux-gm-210's truncated last GGA.
    assert!(matches!(
        parse_err("$GPGGA,012530.562,4131.7353,N,09336.8150,W,0,00,50."),
        ParseError::TooFewFields { needed: 12, .. }
    ));
    assert!(matches!(
        parse_err("$GPRMC,1,A"),
        ParseError::TooFewFields { .. }
    ));
    assert!(matches!(
        parse_err("$PGRME,1,M"),
        ParseError::TooFewFields { .. }
    ));
}

#[test]
fn bad_numbers_are_malformed() {
    assert_eq!(
        parse_err("$GPGGA,123519,4807.038,N,01131.324,E,1,08,0.9x,545.4,M,46.9,M,,"),
        ParseError::BadField(8)
    );
    assert_eq!(
        parse_err("$GPGGA,12351,4807.038,N,01131.324,E,1,08,0.9,545.4,M,46.9,M,,"),
        ParseError::BadField(1)
    );
    assert_eq!(
        parse_err("$GPGGA,123519,4807.038,X,01131.324,E,1,08,0.9,545.4,M,46.9,M,,"),
        ParseError::BadField(3)
    );
}

#[test]
fn gsv_lists_satellites() {
    let Sentence::Gsv(g) = parse_ok("$GPGSV,3,3,10,24,06,166,35,28,09,271,") else {
        panic!("not GSV")
    };
    assert_eq!((g.total_msgs, g.msg_num, g.sats_in_view), (3, 3, Some(10)));
    assert!(g.is_last());
    assert_eq!(g.satellites().len(), 2);
    assert_eq!(
        g.satellites()[1],
        GsvSatellite {
            prn: 28,
            elevation_deg: Some(9),
            azimuth_deg: Some(271),
            snr_dbhz: None
        }
    );
    // NMEA 4.1 signal ID after the blocks.
    let Sentence::Gsv(g) =
        parse_ok("$GAGSV,3,1,09,02,00,179,,04,09,321,,07,11,134,11,11,10,227,,7")
    else {
        panic!("not GSV")
    };
    assert_eq!(g.signal_id, Some(7));
    assert_eq!(g.satellites().len(), 4);
    assert!(!g.is_last());
    // Empty satellite blocks are skipped.
    let Sentence::Gsv(g) = parse_ok("$GPGSV,3,1,00,,,,,,,,,,,,,,,,") else {
        panic!("not GSV")
    };
    assert_eq!((g.sats_in_view, g.sat_count), (Some(0), 0));
}

#[test]
fn vtg_gns_zda_gst() {
    let Sentence::Vtg(v) = parse_ok("$GPVTG,054.7,T,034.4,M,005.5,N,010.2,K,A") else {
        panic!("not VTG")
    };
    assert!(close(v.course_true_deg, 54.7) && close(v.course_mag_deg, 34.4));
    assert!(close(v.speed_kn, 5.5) && close(v.speed_kmh, 10.2));
    assert_eq!(v.faa_mode, Some(b'A'));

    let Sentence::Gns(g) =
        parse_ok("$GNGNS,043539.00,4333.190206,N,00127.618380,E,AAAAN,14,1.3,250.8,50.0,,,V")
    else {
        panic!("not GNS")
    };
    assert_eq!(g.mode(), b"AAAAN");
    assert_eq!(g.sats_used, Some(14));
    assert!(close(g.alt_msl_m, 250.8) && close(g.geoid_sep_m, 50.0));
    assert_eq!(g.nav_status, Some(b'V'));
    assert!(!g.is_valid(), "nav status V is not valid");

    let Sentence::Zda(z) = parse_ok("$GPZDA,160012.71,11,03,2004,-1,00") else {
        panic!("not ZDA")
    };
    assert_eq!(
        z.date,
        Some(Date {
            year: 2004,
            month: 3,
            day: 11
        })
    );
    assert_eq!(z.time_ms, Some((16 * 3600 + 12) * 1000 + 710));
    assert_eq!((z.zone_hours, z.zone_minutes), (Some(-1), Some(0)));

    let Sentence::Gst(g) = parse_ok("$GNGST,223745.00,18,2.4,1.6,83,1.7,2.3,3.8") else {
        panic!("not GST")
    };
    assert!(close(g.rms_m, 18.0) && close(g.std_lat_m, 1.7));
    assert!(close(g.std_lon_m, 2.3) && close(g.std_alt_m, 3.8));
}

#[test]
fn rmb_decodes_route_fields() {
    let Sentence::Rmb(r) =
        parse_ok("$GPRMB,A,0.66,L,003,004,4917.24,N,12309.57,W,001.3,052.5,000.5,V,A")
    else {
        panic!("not RMB")
    };
    assert_eq!(r.status, Some(b'A'));
    assert!(close(r.xte_nm, 0.66));
    assert_eq!(r.steer, Some(b'L'));
    assert_eq!((r.origin_id, r.dest_id), (&b"003"[..], &b"004"[..]));
    assert!(close(r.dest_lat_deg, 49.0 + 17.24 / 60.0));
    assert!(close(r.range_nm, 1.3) && close(r.bearing_true_deg, 52.5));
    assert!(close(r.closing_kn, 0.5));
    assert_eq!((r.arrival, r.faa_mode), (Some(b'V'), Some(b'A')));
}

#[test]
fn hdg_and_hdt() {
    let Sentence::Hdg(h) = parse_ok("$HCHDG,101.1,2.0,W,10.5,E") else {
        panic!("not HDG")
    };
    assert!(close(h.sensor_deg, 101.1));
    assert!(close(h.deviation_deg, -2.0));
    assert!(close(h.variation_deg, 10.5));
    assert!(close(h.magnetic_deg(), 99.1));
    let Sentence::Hdg(h) = parse_ok("$HCHDG,359.0,,,,") else {
        panic!("not HDG")
    };
    assert!(close(h.magnetic_deg(), 359.0));
    assert_eq!(h.variation_deg, None);

    let Sentence::Hdt(h) = parse_ok("$HEHDT,341.8,T") else {
        panic!("not HDT")
    };
    assert!(close(h.heading_true_deg, 341.8));
}

#[test]
fn garmin_proprietary_sentences() {
    let Sentence::Pgrme(p) = parse_ok("$PGRME,15.0,M,22.5,M,27.0,M") else {
        panic!("not PGRME")
    };
    assert!(close(p.horizontal_m, 15.0) && close(p.vertical_m, 22.5));
    assert!(close(p.spherical_m, 27.0));
    let Sentence::Pgrme(p) = parse_ok("$PGRME,,M,,M,,M") else {
        panic!("not PGRME")
    };
    assert_eq!(p.horizontal_m, None);

    let Sentence::Pgrmz(z) = parse_ok("$PGRMZ,-30,f,2") else {
        panic!("not PGRMZ")
    };
    assert!(close(z.alt_m, -9.144));
    assert_eq!(z.fix_dim, Some(2));
    let Sentence::Pgrmz(z) = parse_ok("$PGRMZ,,f,1") else {
        panic!("not PGRMZ")
    };
    assert_eq!((z.alt_m, z.fix_dim), (None, Some(1)));
}

#[test]
fn proprietary_sentences_match_by_full_name_only() {
    // PGRMM is not PGRME; a P-sentence is never taken for a standard type by its tail.
    assert_eq!(
        parse_ok("$PGRMM,WGS 84"),
        Sentence::Other(Other { address: b"PGRMM" })
    );
    assert!(matches!(
        parse_ok("$PSRFEPE,074150.799,V,,,,,"),
        Sentence::Other(_)
    ));
    assert!(matches!(parse_ok("$PGGA,1,2"), Sentence::Other(_)));
}

#[test]
fn unsupported_types_are_other() {
    for body in [
        "$GPBOD,,T,,M,,",
        "$GPRTE,1,1,c,",
        "$GPTXT,01,01,02,hello",
        "!AIVDM,1,1,,A,x,0",
    ] {
        assert!(matches!(parse_ok(body), Sentence::Other(_)), "{body}");
    }
}

// --- decoder ------------------------------------------------------------------------------

#[test]
fn decoder_counts_every_outcome() {
    let mut d = Decoder::new();
    let good = with_checksum("$GPGGA,123519,4807.038,N,01131.324,E,1,08,0.9,545.4,M,46.9,M,,");
    let other = with_checksum("$GPBOD,,T,,M,,");
    let short = with_checksum("$GPGSA,A,1,,");
    let mut long = "$GPTXT,".to_string();
    long.push_str(&"x".repeat(MAX_SENTENCE_LEN));
    let input = format!(
        "{good}\r\n{other}\r\n$GPGGA,1*00\r\n$POLYN,TIME\r\n{short}\r\n$GPGGA,0301{good}\r\n\
         {long}\r\n$GPGSA\x1b[H*00\r\n$GPGG"
    );
    let mut seen = Vec::new();
    d.push(input.as_bytes(), |s| {
        seen.push(s.result.map(|s| s.is_other()))
    });
    d.finish(|s| seen.push(s.result.map(|s| s.is_other())));
    let st = d.stats();
    assert_eq!(st.bytes, input.len() as u64);
    assert_eq!(st.sentences_good, 2, "{seen:?}");
    assert_eq!(st.ignored, 1);
    assert_eq!(st.checksum_failures, 2); // wrong value, missing
    assert_eq!(st.overlong, 1);
    // too few fields, truncated by the next $, non-printable, unterminated at the end
    assert_eq!(st.malformed, 4);
    assert_eq!(seen.len(), 10);
}

#[test]
fn decoded_raw_is_the_sentence_text() {
    let mut d = Decoder::new();
    let good = with_checksum("$GPHDT,274.07,T");
    let mut raws = Vec::new();
    d.push(format!("junk{good}\r\n").as_bytes(), |s| {
        raws.push(s.raw.to_vec())
    });
    assert_eq!(raws, vec![good.into_bytes()]);
}

#[test]
fn field_offsets_match_a_plain_split() {
    // The word-at-a-time comma scan against `split`, across word boundaries.
    for len in 0..48usize {
        for seed in 0..8usize {
            let body: String = (0..len)
                .map(|i| {
                    if (i * 7 + seed * 3) % 5 == 0 {
                        ','
                    } else {
                        char::from(b'a' + (i % 26) as u8)
                    }
                })
                .collect();
            let line = with_checksum(&format!("$GPXYZ,{body}"));
            let (address, fields) = match verify(line.as_bytes()) {
                Ok(v) => v,
                Err(e) => panic!("{line}: {e}"),
            };
            assert_eq!(address, b"GPXYZ");
            let want: Vec<&str> = body.split(',').collect();
            assert_eq!(fields.n, want.len(), "{line}");
            for (i, w) in want.iter().enumerate().take(MAX_FIELDS) {
                assert_eq!(fields.get(i), w.as_bytes(), "{line} field {i}");
            }
        }
    }
}

#[test]
fn reset_drops_the_sentence_in_flight_and_push_sentences_filters() {
    let mut d = Decoder::new();
    let good = with_checksum("$GPHDT,274.07,T");
    d.push(b"$GPGGA,1234", |_| {});
    d.reset();
    let mut got = Vec::new();
    d.push_sentences(
        format!("56,N*00\r\n$GPHDT*00\r\n{good}\r\n").as_bytes(),
        |s| got.push(matches!(s, Sentence::Hdt(_))),
    );
    assert_eq!(got.len(), 1);
    assert!(got[0]);
    let st = d.stats();
    assert_eq!(
        (st.malformed, st.checksum_failures, st.sentences_good),
        (0, 1, 1)
    );
}
