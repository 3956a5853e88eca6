//! The `gps` topic's sample: an epoch and the gate's verdict on it, as [`GpsFix`], with an
//! honest position covariance.
//!
//! Pure: no I/O, no clock.

use umbra_msg::{covariance_type, GpsFix, Header};

use super::epoch::Fix;
use super::gate::Verdict;

/// Range error assumed per unit of DOP when a receiver gives no error estimate of its own, m
/// (a typical 1σ user-equivalent range error of single-frequency GPS).
const UERE_M: f64 = 3.0;

/// The wire sample for an epoch (or for the last epoch, when the receiver has gone silent) and
/// the gate's verdict on it. `mono_ns` is when the verdict was reached.
pub fn gps_wire(fix: Option<&Fix>, verdict: Verdict, mono_ns: u64) -> GpsFix {
    let mut wire = GpsFix {
        header: Header::new(0, mono_ns, umbra_msg::UTC_UNKNOWN),
        usable: u8::from(verdict.usable),
        unusable_reason: verdict.reason as u16,
        ..GpsFix::default()
    };
    let Some(fix) = fix else {
        return wire;
    };
    let nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
    wire.header.utc_ns = fix.utc_ns.unwrap_or(umbra_msg::UTC_UNKNOWN);
    wire.fix_mono_ns = fix.mono_ns;
    wire.mode = fix.mode;
    wire.quality = fix.quality.map_or(-1, |q| q.min(i8::MAX as u8) as i8);
    wire.lat_deg = nan(fix.lat_deg);
    wire.lon_deg = nan(fix.lon_deg);
    wire.alt_msl_m = nan(fix.alt_msl_m);
    wire.alt_hae_m = nan(fix.alt_hae_m);
    wire.speed_mps = nan(fix.speed_mps);
    wire.track_deg = nan(fix.track_deg);
    wire.hdop = nan(fix.hdop);
    wire.vdop = nan(fix.vdop);
    wire.pdop = nan(fix.pdop);
    wire.epe_h_m = nan(fix.epe_h_m);
    wire.epe_v_m = nan(fix.epe_v_m);
    wire.heading_true_deg = nan(fix.heading_true_deg);
    wire.heading_mag_deg = nan(fix.heading_mag_deg);
    wire.magvar_deg = nan(fix.magvar_deg);
    wire.sats_used = fix.sats_used.map_or(-1, i16::from);
    wire.sats_visible = fix.sats_visible.map_or(-1, i16::from);
    if wire.mode >= umbra_msg::fix_mode::FIX_2D {
        let (kind, cov) = position_covariance(fix);
        wire.covariance_type = kind;
        wire.position_covariance_m2 = cov;
    }
    wire
}

/// ENU position covariance, ROS style: from the receiver's own per-axis error estimates (GST)
/// when it has them, else approximated from its error estimate or from DOP × [`UERE_M`]; NaN
/// and "unknown" when nothing supports a figure. Never zero: a zero covariance tells
/// downstream filters that the fix is perfect.
fn position_covariance(fix: &Fix) -> (u8, [f64; 9]) {
    let diag = |e: f64, n: f64, u: f64| [e * e, 0.0, 0.0, 0.0, n * n, 0.0, 0.0, 0.0, u * u];
    if let (Some(lat), Some(lon)) = (fix.std_lat_m, fix.std_lon_m) {
        let up = fix.std_alt_m.unwrap_or(f64::NAN);
        return (covariance_type::DIAGONAL_KNOWN, diag(lon, lat, up));
    }
    // A radial (2-D) error splits into two equal axes: σ_axis = σ_radial / √2.
    let horizontal = fix
        .epe_h_m
        .map(|e| e / std::f64::consts::SQRT_2)
        .or(fix.hdop.map(|h| h * UERE_M / std::f64::consts::SQRT_2));
    let vertical = fix.epe_v_m.or(fix.vdop.map(|v| v * UERE_M));
    match horizontal {
        Some(h) => (
            covariance_type::APPROXIMATED,
            diag(h, h, vertical.unwrap_or(f64::NAN)),
        ),
        None => (covariance_type::UNKNOWN, [f64::NAN; 9]),
    }
}
