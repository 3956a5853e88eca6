//! Unit tests of `gps::gate`. Pure: no I/O, no clock.

use super::*;

const S: u64 = 1_000_000_000;

/// A fix that passes every default check, at `t_s` seconds.
fn good(t_s: f64) -> Fix {
    Fix {
        mono_ns: (t_s * 1e9) as u64,
        time_of_day_ms: Some(0),
        mode: 3,
        quality: Some(1),
        lat_deg: Some(48.1),
        lon_deg: Some(11.5),
        sats_used: Some(9),
        hdop: Some(1.0),
        rmc_valid: Some(true),
        ..Fix::default()
    }
}

fn gate() -> Gate {
    Gate::new(GateConfig::default())
}

fn reason_of(f: Fix) -> UnusableReason {
    let mut g = gate();
    let v = g.assess(&f);
    assert!(!v.usable);
    v.reason
}

#[test]
fn defaults_are_the_autopilot_anchors() {
    let c = GateConfig::default();
    assert_eq!(c.min_sats, 6);
    assert_eq!(c.max_hdop, 2.5);
    assert_eq!(c.max_epe_h_m, 5.0);
    assert!(c.require_rmc_valid);
    assert_eq!(c.accepted_quality, vec![1, 2, 3, 4, 5]);
    assert_eq!(c.settle_s, 10.0);
    assert_eq!(c.relax_factor, 1.3);
    assert_eq!(c.stale_timeout_s, 3.0);
    assert_eq!(c.validate(), Ok(()));
}

#[test]
fn validate_names_the_bad_key() {
    let bad = |f: fn(&mut GateConfig)| {
        let mut c = GateConfig::default();
        f(&mut c);
        match c.validate() {
            Ok(()) => panic!("accepted {c:?}"),
            Err(e) => e,
        }
    };
    assert_eq!(bad(|c| c.max_hdop = 0.0).key_path(), "max_hdop");
    assert_eq!(bad(|c| c.max_hdop = f64::NAN).key_path(), "max_hdop");
    assert_eq!(bad(|c| c.max_epe_h_m = -1.0).key_path(), "max_epe_h_m");
    assert_eq!(bad(|c| c.relax_factor = 0.9).key_path(), "relax_factor");
    assert_eq!(
        bad(|c| c.stale_timeout_s = 0.0).key_path(),
        "stale_timeout_s"
    );
    assert_eq!(bad(|c| c.settle_s = -1.0).key_path(), "settle_s");
    assert_eq!(
        bad(|c| c.accepted_quality = vec![]).key_path(),
        "accepted_quality"
    );
    assert_eq!(
        bad(|c| c.accepted_quality = vec![1, 9]).key_path(),
        "accepted_quality"
    );
    assert_eq!(
        bad(|c| c.accepted_quality = vec![0, 1]).key_path(),
        "accepted_quality"
    );
}

#[test]
fn config_is_strict_toml_with_defaults() {
    let c: GateConfig = match toml::from_str("min_sats = 8\nmax_hdop = 2.0\n") {
        Ok(c) => c,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(c.min_sats, 8);
    assert_eq!(c.max_hdop, 2.0);
    assert_eq!(c.settle_s, 10.0);
    let err = toml::from_str::<GateConfig>("min_sat = 8\n").map(|_| ());
    assert!(err.is_err_and(|e| e.to_string().contains("min_sat")));
    // Round trip.
    let text = match toml::to_string(&GateConfig::default()) {
        Ok(t) => t,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(
        toml::from_str::<GateConfig>(&text).ok(),
        Some(GateConfig::default())
    );
}

#[test]
fn reason_codes_and_names_are_stable() {
    let all = [
        (UnusableReason::None, 0, "none"),
        (UnusableReason::NoData, 1, "no_data"),
        (UnusableReason::NoFix, 2, "no_fix"),
        (UnusableReason::RmcInvalid, 3, "rmc_invalid"),
        (UnusableReason::Quality, 4, "quality"),
        (UnusableReason::TooFewSats, 5, "too_few_sats"),
        (UnusableReason::HdopHigh, 6, "hdop_high"),
        (UnusableReason::EpeHigh, 7, "epe_high"),
        (UnusableReason::Stale, 8, "stale"),
        (UnusableReason::Frozen, 9, "frozen"),
        (UnusableReason::Settling, 10, "settling"),
    ];
    for (r, code, name) in all {
        assert_eq!(r as u16, code);
        assert_eq!(r.as_str(), name);
    }
}

#[test]
fn every_reason_is_reachable() {
    assert_eq!(gate().verdict().reason, UnusableReason::NoData);
    assert_eq!(
        reason_of(Fix {
            mode: 0,
            ..good(0.0)
        }),
        UnusableReason::NoData
    );
    assert_eq!(
        reason_of(Fix {
            mode: 1,
            ..good(0.0)
        }),
        UnusableReason::NoFix
    );
    assert_eq!(
        reason_of(Fix {
            lat_deg: None,
            ..good(0.0)
        }),
        UnusableReason::NoFix
    );
    assert_eq!(
        reason_of(Fix {
            frozen: true,
            ..good(0.0)
        }),
        UnusableReason::Frozen
    );
    assert_eq!(
        reason_of(Fix {
            rmc_valid: Some(false),
            ..good(0.0)
        }),
        UnusableReason::RmcInvalid
    );
    assert_eq!(
        reason_of(Fix {
            rmc_valid: None,
            ..good(0.0)
        }),
        UnusableReason::RmcInvalid
    );
    for q in [0, 6, 7, 8] {
        assert_eq!(
            reason_of(Fix {
                quality: Some(q),
                ..good(0.0)
            }),
            UnusableReason::Quality
        );
    }
    assert_eq!(
        reason_of(Fix {
            sats_used: Some(5),
            ..good(0.0)
        }),
        UnusableReason::TooFewSats
    );
    assert_eq!(
        reason_of(Fix {
            sats_used: None,
            ..good(0.0)
        }),
        UnusableReason::TooFewSats
    );
    assert_eq!(
        reason_of(Fix {
            hdop: Some(2.6),
            ..good(0.0)
        }),
        UnusableReason::HdopHigh
    );
    assert_eq!(
        reason_of(Fix {
            epe_h_m: Some(5.1),
            ..good(0.0)
        }),
        UnusableReason::EpeHigh
    );
    assert_eq!(reason_of(good(0.0)), UnusableReason::Settling);
    let mut g = gate();
    g.assess(&good(0.0));
    assert_eq!(g.stale(4 * S).reason, UnusableReason::Stale);
}

#[test]
fn unknown_values_are_decided_explicitly() {
    // No HDOP but a passing error estimate: fine.
    let mut g = gate();
    let f = Fix {
        hdop: None,
        epe_h_m: Some(3.0),
        ..good(0.0)
    };
    assert_eq!(g.assess(&f).reason, UnusableReason::Settling);
    // Neither HDOP nor error estimate: not trusted.
    assert_eq!(
        reason_of(Fix {
            hdop: None,
            epe_h_m: None,
            ..good(0.0)
        }),
        UnusableReason::HdopHigh
    );
    // Unknown quality passes (the list only vetoes).
    let mut g = gate();
    assert_eq!(
        g.assess(&Fix {
            quality: None,
            ..good(0.0)
        })
        .reason,
        UnusableReason::Settling
    );
    // Without the RMC requirement an RMC-less receiver is fine.
    let mut g = Gate::new(GateConfig {
        require_rmc_valid: false,
        ..GateConfig::default()
    });
    assert_eq!(
        g.assess(&Fix {
            rmc_valid: None,
            ..good(0.0)
        })
        .reason,
        UnusableReason::Settling
    );
}

#[test]
fn becomes_usable_after_settling_and_drops_at_the_first_failure() {
    let mut g = gate();
    for t in 0..10 {
        let v = g.assess(&good(f64::from(t)));
        assert_eq!(v.reason, UnusableReason::Settling, "t={t}");
    }
    assert!(g.assess(&good(10.0)).usable);
    assert!(g.assess(&good(11.0)).usable);
    let v = g.assess(&Fix {
        sats_used: Some(4),
        ..good(12.0)
    });
    assert_eq!(v.reason, UnusableReason::TooFewSats);
    // Settling starts over.
    for t in 13..23 {
        assert_eq!(
            g.assess(&good(f64::from(t))).reason,
            UnusableReason::Settling
        );
    }
    assert!(g.assess(&good(23.0)).usable);
}

#[test]
fn thresholds_relax_once_usable() {
    let mut g = gate();
    // 3.0 fails before the position is usable ...
    assert_eq!(
        g.assess(&Fix {
            hdop: Some(3.0),
            ..good(0.0)
        })
        .reason,
        UnusableReason::HdopHigh
    );
    for t in 1..=11 {
        g.assess(&good(f64::from(t)));
    }
    assert!(g.verdict().usable);
    // ... but up to 2.5 * 1.3 = 3.25 passes once it is.
    assert!(
        g.assess(&Fix {
            hdop: Some(3.2),
            ..good(12.0)
        })
        .usable
    );
    assert!(
        g.assess(&Fix {
            epe_h_m: Some(6.4),
            ..good(13.0)
        })
        .usable
    );
    assert_eq!(
        g.assess(&Fix {
            hdop: Some(3.3),
            ..good(14.0)
        })
        .reason,
        UnusableReason::HdopHigh
    );
    // Unusable again: back to the strict thresholds.
    assert_eq!(
        g.assess(&Fix {
            hdop: Some(3.0),
            ..good(15.0)
        })
        .reason,
        UnusableReason::HdopHigh
    );
}

#[test]
fn silence_makes_the_position_stale_and_restarts_settling() {
    let mut g = gate();
    for t in 0..=10 {
        g.assess(&good(f64::from(t)));
    }
    assert!(g.verdict().usable);
    // Within the timeout: still usable.
    assert!(g.stale(13 * S).usable);
    let v = g.stale(13 * S + 1);
    assert_eq!(
        v,
        Verdict {
            usable: false,
            reason: UnusableReason::Stale
        }
    );
    assert_eq!(g.verdict().reason, UnusableReason::Stale);
    assert_eq!(g.assess(&good(14.0)).reason, UnusableReason::Settling);
}

#[test]
fn a_gap_between_fixes_also_restarts_settling() {
    let mut g = gate();
    for t in 0..=10 {
        g.assess(&good(f64::from(t)));
    }
    assert!(g.verdict().usable);
    // The caller never called stale(); the next fix comes 5 s later.
    assert_eq!(g.assess(&good(15.0)).reason, UnusableReason::Settling);
}

#[test]
fn an_epoch_missing_sentences_uses_recent_values() {
    // Garmin: a GLL-only epoch between full ones has no sats, HDOP or RMC.
    let mut g = gate();
    let gll_only = |t: f64| Fix {
        sats_used: None,
        hdop: None,
        rmc_valid: None,
        quality: None,
        ..good(t)
    };
    for k in 0..6 {
        let t = f64::from(k) * 2.0;
        g.assess(&good(t));
        g.assess(&gll_only(t + 1.0));
    }
    assert!(g.assess(&good(12.0)).usable);
    assert!(g.assess(&gll_only(13.0)).usable);
    // But not once they are older than the stale timeout.
    assert_eq!(g.assess(&gll_only(15.5)).reason, UnusableReason::RmcInvalid);
}
