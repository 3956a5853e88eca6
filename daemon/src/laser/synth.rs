//! Synthetic laser scenes with known truth, for tests, benchmarks and simulators: a plane at a
//! known pose, the rig's calibrated beams, and a rendered 8-bit frame of their spots through the
//! same Brown–Conrady model the detector inverts. Deterministic for a seed (own SplitMix64
//! generator). Pure: no I/O.
//!
//! The scene model, with the defaults of [`SceneSettings`]:
//! - Spot: pixel-integrated circular Gaussian centred on the distorted projection of the
//!   beam–plane intersection. Its width is the beam's own (1.5 mm σ growing 0.5 mrad) seen at
//!   the spot's depth, combined with a 0.8 px optical blur; its total signal falls as 1/z² and
//!   with the cosine of the incidence on a Lambertian plane (20 000 counts·px at 1 m): about
//!   260 counts peak at 1 m (saturating on the background), 40 at 7 m.
//! - Background: 40 counts, a smooth field (bilinear over 80 px cells, ±25) and a fine texture
//!   (bilinear over 3 px cells, ±6).
//! - Clutter: bright blobs away from every beam's image line: spot-like Gaussians (σ 1–2.5 px,
//!   60–250 counts) and large soft disks (radius 8–25 px, 80–200 counts).
//! - Sensor: Gaussian read noise (2 counts) plus shot noise (variance 0.05·signal), rounded and
//!   clipped to 0..=255.
//! - Speckle (off by default, `speckle_contrast`): the laser's light on a rough surface is a
//!   granular pattern, multiplicative on the spot alone. Its grain on the sensor is set by the
//!   lens's aperture (the subjective speckle of the image: mean grain diameter 2.44·λ·N), and
//!   the pixels integrate it (see [`speckle`]).
//! - Stray spots ([`render_with_strays`]): what puts a wrong spot on a beam's line — the beam
//!   on another surface, a reflection, clutter on the line.
//!
//! [`render`] draws a whole scene anew. A [`Renderer`] draws a camera's background once and then
//! renders frame after frame of moving planes cheaply, its texture shifted as the surface moves,
//! drawing the spots of chosen beams only (a simulator's beams that miss the surface, or the
//! lasers off).

use super::frame::{Image, PixelFormat};
use super::intrinsics::Intrinsics;
use super::rig::{Beam, Rig};
use super::solve::SpotObservation;
use super::view::Pose;

/// SplitMix64: small, fast, and good enough for noise and scene layout.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
    spare: Option<f64>,
}

impl Rng {
    /// A generator for `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed ^ 0x5DEE_CE66_D1CE_4E5B,
            spare: None,
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal (Box–Muller, both values used).
    pub fn gaussian(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

/// A plane's pose relative to the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanePose {
    /// Where the optical axis meets the plane, mm.
    pub distance_mm: f64,
    /// `n = Rx(θx)·Ry(θy)·(0,0,1)`, degrees.
    pub theta_x_deg: f64,
    /// Degrees.
    pub theta_y_deg: f64,
}

impl PlanePose {
    /// Unit normal, `n_z > 0`.
    pub fn normal(&self) -> [f64; 3] {
        let (sx, cx) = self.theta_x_deg.to_radians().sin_cos();
        let (sy, cy) = self.theta_y_deg.to_radians().sin_cos();
        [sy, -sx * cy, cx * cy]
    }

    /// Perpendicular distance from the projection centre, mm.
    pub fn perpendicular_mm(&self) -> f64 {
        self.normal()[2] * self.distance_mm
    }

    /// Where a beam meets the plane (`None` if it runs parallel or meets it behind its origin).
    pub fn intersect(&self, beam: &Beam) -> Option<[f64; 3]> {
        let n = self.normal();
        let dot = |a: [f64; 3]| n[0] * a[0] + n[1] * a[1] + n[2] * a[2];
        let nd = dot(beam.direction);
        if nd.abs() < 1e-12 {
            return None;
        }
        let s = (self.perpendicular_mm() - dot(beam.origin_mm)) / nd;
        let (o, d) = (beam.origin_mm, beam.direction);
        (s > 0.0).then(|| [o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]])
    }
}

/// The exact spots of a pose: each beam–plane intersection projected analytically (no image, no
/// noise), for the beams whose spot is in front of the camera and inside the image.
pub fn exact_spots(rig: &Rig, pose: &PlanePose) -> Vec<SpotObservation> {
    true_spots(rig, pose)
        .into_iter()
        .map(|t| SpotObservation {
            laser: t.laser,
            u: t.u,
            v: t.v,
            sigma_px: 0.0,
        })
        .collect()
}

/// A spot as rendered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueSpot {
    /// The beam's id.
    pub laser: u32,
    /// Centre, distorted pixels.
    pub u: f64,
    /// Centre, distorted pixels.
    pub v: f64,
    /// The beam–plane intersection, mm.
    pub point_mm: [f64; 3],
    /// Gaussian σ of the rendered spot, pixels.
    pub sigma_px: f64,
    /// Its total signal, counts·px.
    pub flux: f64,
}

fn true_spots(rig: &Rig, pose: &PlanePose) -> Vec<TrueSpot> {
    rig.beams
        .iter()
        .filter_map(|b| {
            let p = pose.intersect(b)?;
            let (u, v) = rig.camera.project(p)?;
            rig.camera.contains(u, v).then_some(TrueSpot {
                laser: b.id,
                u,
                v,
                point_mm: p,
                sigma_px: 0.0,
                flux: 0.0,
            })
        })
        .collect()
}

/// What a rendered scene looks like.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSettings {
    /// Total spot signal at 1 m, normal incidence, counts·px.
    pub spot_flux_at_1m: f64,
    /// Beam radius (Gaussian σ) at the rig, mm.
    pub beam_sigma_mm: f64,
    /// Growth of the beam σ with distance, mrad.
    pub divergence_mrad: f64,
    /// Optical blur, Gaussian σ, pixels.
    pub psf_sigma_px: f64,
    /// Mean background, counts.
    pub background: f64,
    /// Amplitude of the smooth background field, counts.
    pub smooth_texture: f64,
    /// Amplitude of the fine texture, counts.
    pub fine_texture: f64,
    /// Read noise σ, counts.
    pub read_noise: f64,
    /// Shot noise: variance per count of signal.
    pub shot_noise_gain: f64,
    /// Spot-like clutter blobs.
    pub clutter_spots: usize,
    /// Large clutter blobs.
    pub clutter_disks: usize,
    /// Clutter keeps at least this far from every beam's line, pixels.
    pub clutter_line_distance_px: f64,
    /// Cell of the fine texture's random grid, pixels (it is interpolated bilinearly).
    pub fine_texture_cell_px: f64,
    /// Laser speckle: the contrast (σ over mean) of the spot's intensity at the surface,
    /// before the pixels integrate it. 0: none; 1: fully developed speckle (a rough surface
    /// under a polarized laser).
    pub speckle_contrast: f64,
    /// The lens's f-number (N): with the wavelength and the pixel pitch it sets the speckle's
    /// grain on the sensor.
    pub f_number: f64,
    /// The laser's wavelength, nm.
    pub wavelength_nm: f64,
    /// The sensor's pixel pitch, µm.
    pub pixel_pitch_um: f64,
}

impl SceneSettings {
    /// Mean diameter of a speckle grain on the sensor, pixels: the Airy disk of the aperture,
    /// 2.44·λ·N, over the pixel pitch.
    pub fn speckle_grain_px(&self) -> f64 {
        2.44 * self.wavelength_nm * 1e-3 * self.f_number / self.pixel_pitch_um
    }
}

impl Default for SceneSettings {
    fn default() -> Self {
        Self {
            spot_flux_at_1m: 20_000.0,
            beam_sigma_mm: 1.5,
            divergence_mrad: 0.5,
            psf_sigma_px: 0.8,
            background: 40.0,
            smooth_texture: 25.0,
            fine_texture: 6.0,
            read_noise: 2.0,
            shot_noise_gain: 0.05,
            clutter_spots: 12,
            clutter_disks: 4,
            clutter_line_distance_px: 10.0,
            fine_texture_cell_px: 3.0,
            speckle_contrast: 0.0,
            f_number: 4.0,
            wavelength_nm: 650.0,
            pixel_pitch_um: 3.0,
        }
    }
}

/// A rendered frame and the truth behind it.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The Gray8 frame.
    pub image: Image,
    /// The spots as placed (only those inside the image).
    pub spots: Vec<TrueSpot>,
}

/// Renders the laser-on frame of `pose`.
pub fn render(rig: &Rig, pose: &PlanePose, settings: &SceneSettings, seed: u64) -> Scene {
    render_pair(rig, pose, settings, seed).0
}

/// Renders the laser-on frame and a laser-off frame of the same scene (same background and
/// clutter, independent sensor noise).
pub fn render_pair(
    rig: &Rig,
    pose: &PlanePose,
    settings: &SceneSettings,
    seed: u64,
) -> (Scene, Image) {
    let cam = &rig.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut rng = Rng::new(seed);
    let mut signal = background(w, h, settings, &mut rng);
    add_clutter(rig, &mut signal, settings, &mut rng);
    let off_signal = signal.clone();

    let mut spots = true_spots(rig, pose);
    add_spots(rig, pose, settings, &mut spots, &mut signal, seed);
    let image = expose(&signal, w, h, settings, &mut rng);
    let off = expose(&off_signal, w, h, settings, &mut rng);
    (Scene { image, spots }, off)
}

/// Renders what an observing camera without lasers (`camera`, at `pose` in the subject
/// camera's frame) sees of the subject `rig`'s spots on the plane `plane` (in the subject's
/// frame): the laser-on frame with its true spots (centres in the observer's image,
/// `point_mm` in the subject's frame), and a laser-off frame of the same scene. The surface
/// texture and the clutter are the observer's own; each spot is the beam's footprint on the
/// surface seen from the observer (Lambertian: its signal falls with the square of the
/// observer's distance and with the cosine of its viewing angle), with speckle of its own (a
/// speckle pattern depends on where it is seen from). Spots on the plane's far side or off the
/// image are not drawn.
pub fn render_observer(
    rig: &Rig,
    plane: &PlanePose,
    camera: &Intrinsics,
    pose: &Pose,
    settings: &SceneSettings,
    seed: u64,
) -> (Scene, Image) {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut rng = Rng::new(seed ^ 0x0B5E_87E0_0000_0001);
    let mut signal = background(w, h, settings, &mut rng);
    let n = nalgebra::Vector3::from(plane.normal());
    // The observer must be on the camera's side of the plane to see its spots.
    let observer_side = n.dot(&pose.position_mm) < plane.perpendicular_mm();
    let mut spots: Vec<TrueSpot> = rig
        .beams
        .iter()
        .filter_map(|b| {
            let p = plane.intersect(b)?;
            let at = nalgebra::Vector3::from(p);
            let seen = pose.to_observer(&at);
            let (u, v) = camera.project(seen.into())?;
            (observer_side && camera.contains(u, v)).then_some(TrueSpot {
                laser: b.id,
                u,
                v,
                point_mm: p,
                sigma_px: 0.0,
                flux: 0.0,
            })
        })
        .collect();
    let clear: Vec<(f64, f64)> = spots.iter().map(|t| (t.u, t.v)).collect();
    place_clutter(w, h, &clear, &mut signal, settings, &mut rng);
    let off_signal = signal.clone();
    let f = camera.fx.max(camera.fy);
    for spot in &mut spots {
        let at = nalgebra::Vector3::from(spot.point_mm);
        let along_beam = rig.beam(spot.laser).map_or(at.norm(), |b| {
            (at - nalgebra::Vector3::from(b.origin_mm)).norm()
        });
        let sigma_mm = settings.beam_sigma_mm + settings.divergence_mrad * along_beam / 1000.0;
        let to_observer = pose.position_mm - at;
        let range = to_observer.norm();
        let cos_view = (n.dot(&to_observer) / range).abs();
        spot.sigma_px = settings.psf_sigma_px.hypot(f * sigma_mm / range);
        spot.flux = settings.spot_flux_at_1m * (1000.0 / range).powi(2) * cos_view;
    }
    let speckle_seed = seed ^ 0x0B5E_87E0_5BEC_0000;
    for spot in &spots {
        draw_spot(&mut signal, w, h, spot, settings, speckle_seed);
    }
    let image = expose(&signal, w, h, settings, &mut rng);
    let off = expose(&off_signal, w, h, settings, &mut rng);
    (Scene { image, spots }, off)
}

/// What puts a wrong spot on a beam's image line, at another depth than the plane's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StrayKind {
    /// The beam meets another surface first (an edge, a post): its spot there, facing the
    /// camera, and none on the plane.
    OtherSurface,
    /// A glossy plane: a quarter of the light scatters back from the plane's spot, the rest
    /// lands on another surface that the line crosses.
    Reflection,
    /// A bright blob (a lamp, a glint) on the line, at least twice the spot's peak; the
    /// plane's spot stays.
    Clutter,
}

/// A wrong spot planted on a beam's line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stray {
    /// The beam.
    pub laser: u32,
    /// The depth (camera z) of the beam's point where the stray spot shows, mm.
    pub depth_mm: f64,
    /// What it is.
    pub kind: StrayKind,
}

/// Renders the laser-on frame of `pose` (as [`render`]) with stray spots on some beams' lines:
/// the scene (its `spots` are the plane's spots that are drawn: a beam on another surface has
/// none) and the stray spots as drawn (those inside the image).
pub fn render_with_strays(
    rig: &Rig,
    pose: &PlanePose,
    settings: &SceneSettings,
    seed: u64,
    strays: &[Stray],
) -> (Scene, Vec<TrueSpot>) {
    let cam = &rig.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut rng = Rng::new(seed);
    let mut signal = background(w, h, settings, &mut rng);
    add_clutter(rig, &mut signal, settings, &mut rng);
    let mut spots = true_spots(rig, pose);
    size_spots(rig, pose, settings, &mut spots);
    let mut drawn = Vec::new();
    let f = cam.fx.max(cam.fy);
    for stray in strays {
        let Some(beam) = rig.beam(stray.laser) else {
            continue;
        };
        let point = beam.point_at_depth(stray.depth_mm);
        let Some((u, v)) = cam.project(point).filter(|&(u, v)| cam.contains(u, v)) else {
            continue;
        };
        let z = stray.depth_mm;
        let sigma_mm = settings.beam_sigma_mm + settings.divergence_mrad * z / 1000.0;
        let mut spot = TrueSpot {
            laser: stray.laser,
            u,
            v,
            point_mm: point,
            sigma_px: settings.psf_sigma_px.hypot(f * sigma_mm / z),
            flux: settings.spot_flux_at_1m * (1000.0 / z).powi(2),
        };
        let plane = spots.iter().position(|s| s.laser == stray.laser);
        match stray.kind {
            StrayKind::OtherSurface => {
                if let Some(k) = plane {
                    spots.remove(k);
                }
            }
            StrayKind::Reflection => {
                if let Some(k) = plane {
                    spot.flux = 0.75 * spots[k].flux * (spots[k].point_mm[2] / z).powi(2);
                    spots[k].flux *= 0.25;
                }
            }
            StrayKind::Clutter => {
                spot.sigma_px = rng.range(1.0, 2.5);
                let peak_of = |s: &TrueSpot| s.flux / (std::f64::consts::TAU * s.sigma_px.powi(2));
                let spot_peak = plane.map_or(0.0, |k| peak_of(&spots[k]));
                let peak = rng.range(60.0, 250.0).max(2.0 * spot_peak);
                spot.flux = peak * std::f64::consts::TAU * spot.sigma_px.powi(2);
            }
        }
        drawn.push(spot);
    }
    for spot in &spots {
        draw_spot(&mut signal, w, h, spot, settings, seed);
    }
    for spot in &drawn {
        if spot.flux > 0.0 {
            draw_spot(&mut signal, w, h, spot, settings, seed ^ 0xA5A5_0000);
        }
    }
    let image = expose(&signal, w, h, settings, &mut rng);
    (Scene { image, spots }, drawn)
}

/// Sets each spot's width and signal (see the module) and adds it to `signal`.
fn add_spots(
    rig: &Rig,
    pose: &PlanePose,
    settings: &SceneSettings,
    spots: &mut [TrueSpot],
    signal: &mut [f32],
    seed: u64,
) {
    let cam = &rig.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    size_spots(rig, pose, settings, spots);
    for spot in spots.iter() {
        draw_spot(signal, w, h, spot, settings, seed);
    }
}

/// Adds one laser spot to `signal`: its pixel-integrated Gaussian, times its speckle (drawn
/// for the frame's `seed` and the beam).
fn draw_spot(
    signal: &mut [f32],
    w: usize,
    h: usize,
    spot: &TrueSpot,
    settings: &SceneSettings,
    seed: u64,
) {
    let Some(f) = gaussian_footprint(w, h, spot.u, spot.v, spot.sigma_px) else {
        return;
    };
    let grain = spot_speckle(&f, spot.laser, settings, seed);
    let fw = f.rect.width();
    for (j, y) in (f.rect.y0..=f.rect.y1).enumerate() {
        for (i, x) in (f.rect.x0..=f.rect.x1).enumerate() {
            let s = grain.as_ref().map_or(1.0, |g| f64::from(g[j * fw + i]));
            signal[y * w + x] += (spot.flux * f.wx[i] * f.wy[j] * s) as f32;
        }
    }
}

/// The speckle over a spot's footprint, row by row (`None` without speckle): the same for the
/// same frame seed and beam, whichever renderer draws the spot.
fn spot_speckle(
    f: &Footprint,
    laser: u32,
    settings: &SceneSettings,
    seed: u64,
) -> Option<Vec<f32>> {
    if settings.speckle_contrast <= 0.0 {
        return None;
    }
    let seed =
        seed ^ 0x5BEC_C1E0_0000_0000 ^ (u64::from(laser) + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    Some(speckle(
        f.rect.width(),
        f.rect.y1 - f.rect.y0 + 1,
        settings.speckle_grain_px(),
        settings.speckle_contrast,
        seed,
    ))
}

/// Laser speckle as a pixel array seen it, `width × height` multipliers of mean 1, row by row.
///
/// The field scattered by a rough surface is a circular complex Gaussian; the lens low-passes
/// it, so that on the sensor the intensity `|E|²` is exponentially distributed (contrast 1)
/// with grains of the aperture's Airy size. Here: white complex noise on a grid finer than the
/// pixels, convolved with a Gaussian amplitude kernel whose intensity correlation (Gaussian, σ
/// = 0.179·`grain_px`) matches the Airy pattern's half width; `|E|²` divided by its expected
/// value, so its mean is 1; mixed down to `contrast` as `1 + contrast·(I − 1)` (partly
/// developed speckle: depolarizing surfaces, several modes); then averaged over each pixel's
/// sub-samples, as the pixel integrates it (grains much smaller than a pixel average out).
pub fn speckle(width: usize, height: usize, grain_px: f64, contrast: f64, seed: u64) -> Vec<f32> {
    if contrast <= 0.0 || width == 0 || height == 0 {
        return vec![1.0; width * height];
    }
    let sigma_px = (0.179 * grain_px).max(1e-3);
    // Sub-samples per pixel and axis: about one per grain σ, at most 4.
    let sub = ((1.0 / sigma_px).ceil() as usize).clamp(1, 4);
    let s = sigma_px * sub as f64;
    let r = ((3.0 * s).ceil() as usize).max(1);
    let kernel: Vec<f64> = (0..=2 * r)
        .map(|j| {
            let d = j as f64 - r as f64;
            (-d * d / (2.0 * s * s)).exp()
        })
        .collect();
    let k2: f64 = kernel.iter().map(|k| k * k).sum();
    let norm = k2 * k2;
    let (sw, sh) = (width * sub, height * sub);
    let (gw, gh) = (sw + 2 * r, sh + 2 * r);
    let mut rng = Rng::new(seed);
    let half = std::f64::consts::FRAC_1_SQRT_2;
    let field: Vec<(f64, f64)> = (0..gw * gh)
        .map(|_| (rng.gaussian() * half, rng.gaussian() * half))
        .collect();
    // Separable convolution: rows, then columns.
    let mut rows = vec![(0.0, 0.0); sw * gh];
    for y in 0..gh {
        for x in 0..sw {
            let (mut re, mut im) = (0.0, 0.0);
            for (j, k) in kernel.iter().enumerate() {
                let (a, b) = field[y * gw + x + j];
                re += k * a;
                im += k * b;
            }
            rows[y * sw + x] = (re, im);
        }
    }
    let mut out = vec![0.0f32; width * height];
    let per_pixel = 1.0 / (sub * sub) as f64;
    for y in 0..sh {
        for x in 0..sw {
            let (mut re, mut im) = (0.0, 0.0);
            for (j, k) in kernel.iter().enumerate() {
                let (a, b) = rows[(y + j) * sw + x];
                re += k * a;
                im += k * b;
            }
            let intensity = (re * re + im * im) / norm;
            let m = 1.0 + contrast * (intensity - 1.0);
            out[(y / sub) * width + x / sub] += (m * per_pixel) as f32;
        }
    }
    out
}

/// Sets each spot's width and signal (see the module); a spot of no beam of the rig keeps
/// none.
fn size_spots(rig: &Rig, pose: &PlanePose, settings: &SceneSettings, spots: &mut [TrueSpot]) {
    let cam = &rig.camera;
    let n = pose.normal();
    for spot in spots {
        let Some(beam) = rig.beam(spot.laser) else {
            continue;
        };
        let z = spot.point_mm[2];
        let d = beam.direction;
        let cos_incidence = (n[0] * d[0] + n[1] * d[1] + n[2] * d[2]).abs();
        let sigma_mm = settings.beam_sigma_mm + settings.divergence_mrad * z / 1000.0;
        let f = cam.fx.max(cam.fy);
        spot.sigma_px = settings.psf_sigma_px.hypot(f * sigma_mm / z);
        spot.flux = settings.spot_flux_at_1m * (1000.0 / z).powi(2) * cos_incidence;
    }
}

/// Standard normal deviates a [`Renderer`] draws once.
const NOISE_TABLE_LEN: usize = 1 << 18;
/// Pixels that take their sensor noise from one stretch of the table.
const NOISE_RUN_PX: usize = 256;

/// One camera's scenes prepared for many frames, as a simulator renders them. The background
/// texture and the clutter of [`render`] do not depend on the plane, so they are drawn once:
/// the texture periodic across the frame (it wraps around at the edges without a seam), so that
/// a frame can show it shifted, as a surface slides past a moving camera; the clutter fixed in
/// the image. So is a table of Gaussian deviates that each frame's sensor noise is read from
/// (every run of [`NOISE_RUN_PX`] pixels at an offset of its own drawn from the frame's seed).
/// The spots are those of [`render`] (same placement, width and signal); the texture and the
/// noise are the same models but not the same numbers.
///
/// A frame is the texture shifted, its clutter and spots added, then exposed pixel by pixel
/// with the sensor noise of [`SceneSettings`], worked in fixed point (the level in sixteenths
/// of a count, its noise σ and the deviates finer still: well below the sensor's own noise).
/// Most pixels show the texture alone, and their level and noise σ are worked out once, here:
/// such a pixel costs one multiply-add of its noise deviate, many pixels at a time. Only the
/// pixels the clutter lights and those around each spot are exposed from their summed signal,
/// frame by frame. Either way a pixel gets the same value, to the bit, as exposing the whole
/// summed frame would give it.
///
/// The texture under a spot biases its centre a little (see the accuracy figures): a texture
/// that never moved would bias every frame of a camera moving over a flat surface the same
/// way, where a real surface sliding past averages it out. Shift it with the camera's motion.
#[derive(Debug, Clone)]
pub struct Renderer {
    rig: Rig,
    settings: SceneSettings,
    /// The background texture, periodic in both directions, the frame's size.
    texture: Vec<f32>,
    /// The clutter, `(pixel index, counts)` of the pixels it lights, in pixel order.
    clutter: Vec<(usize, f32)>,
    /// The same, as runs of neighbours in a row.
    clutter_runs: Vec<ClutterRun>,
    /// Standard normal deviates, as [`Sensor::count`] takes them.
    noise: Vec<i16>,
    /// Each texture pixel's level when nothing lies over it, as [`Sensor::count`] takes it...
    bare_level: Vec<i16>,
    /// ... and the σ of its sensor noise then.
    bare_sigma: Vec<i16>,
}

/// Clutter on pixels `x0..x0 + len` of row `y`: `clutter[first..first + len]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct ClutterRun {
    y: usize,
    x0: usize,
    len: usize,
    first: usize,
}

/// The runs of `clutter` (in pixel order) on a frame `w` pixels wide.
fn clutter_runs(clutter: &[(usize, f32)], w: usize) -> Vec<ClutterRun> {
    let mut runs: Vec<ClutterRun> = Vec::new();
    for (k, &(i, _)) in clutter.iter().enumerate() {
        let (y, x) = (i / w, i % w);
        match runs.last_mut() {
            Some(r) if r.y == y && r.x0 + r.len == x => r.len += 1,
            _ => runs.push(ClutterRun {
                y,
                x0: x,
                len: 1,
                first: k,
            }),
        }
    }
    runs
}

/// A rectangle of a frame, `x0..=x1`, `y0..=y1`, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Rect {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

impl Rect {
    fn overlaps(&self, o: &Rect) -> bool {
        self.x0 <= o.x1 && o.x0 <= self.x1 && self.y0 <= o.y1 && o.y0 <= self.y1
    }

    fn contains(&self, x: usize, y: usize) -> bool {
        (self.x0..=self.x1).contains(&x) && (self.y0..=self.y1).contains(&y)
    }

    fn union(&self, o: &Rect) -> Rect {
        Rect {
            x0: self.x0.min(o.x0),
            x1: self.x1.max(o.x1),
            y0: self.y0.min(o.y0),
            y1: self.y1.max(o.y1),
        }
    }

    fn width(&self) -> usize {
        self.x1 - self.x0 + 1
    }
}

/// Pixels around one or more spots, with their summed signal.
struct Patch {
    rect: Rect,
    /// Row by row, the rectangle's width.
    signal: Vec<f32>,
}

impl Renderer {
    /// Draws the background texture and clutter of `rig`'s frames for `seed`, and the noise
    /// table.
    pub fn new(rig: &Rig, settings: &SceneSettings, seed: u64) -> Self {
        let (w, h) = (rig.camera.width as usize, rig.camera.height as usize);
        let mut rng = Rng::new(seed);
        let texture = periodic_background(w, h, settings, &mut rng);
        let mut lit = vec![0.0f32; w * h];
        add_clutter(rig, &mut lit, settings, &mut rng);
        let clutter: Vec<(usize, f32)> = lit
            .into_iter()
            .enumerate()
            .filter(|&(_, c)| c != 0.0)
            .collect();
        let clutter_runs = clutter_runs(&clutter, w);
        let noise = (0..NOISE_TABLE_LEN)
            .map(|_| Sensor::deviate(rng.gaussian()))
            .collect();
        let sensor = Sensor::of(settings);
        let bare_level = texture.iter().map(|&e| Sensor::level(e)).collect();
        let bare_sigma = texture.iter().map(|&e| sensor.sigma(e)).collect();
        Self {
            rig: rig.clone(),
            settings: settings.clone(),
            texture,
            clutter,
            clutter_runs,
            noise,
            bare_level,
            bare_sigma,
        }
    }

    /// The rig it renders for.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Renders one frame: the spots of the beams listed in `beams` on the plane at `pose`
    /// (those off the image, behind the camera or parallel to the plane left out, as in
    /// [`render`]); the other beams draw none. No pose or no beams: a frame with the lasers
    /// off. The texture is shown shifted by `shift_px` (the frame's pixel `(x, y)` shows the
    /// texture at `(x + shift_px[0], y + shift_px[1])`, wrapping around). `seed` draws the
    /// frame's sensor noise.
    pub fn render(
        &self,
        pose: Option<&PlanePose>,
        beams: &[u32],
        shift_px: [i64; 2],
        seed: u64,
    ) -> Scene {
        let cam = &self.rig.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let mut data = vec![0u8; w * h];
        let spots = self.render_into(pose, beams, shift_px, seed, &mut data);
        let image = Image {
            width: w as u32,
            height: h as u32,
            format: PixelFormat::Gray8,
            data,
        };
        Scene { image, spots }
    }

    /// [`Renderer::render`] into `data`, the frame's Gray8 pixels row after row (`width ×
    /// height` bytes, every one written): the spots drawn.
    ///
    /// # Panics
    ///
    /// If `data` is not the frame's size.
    pub fn render_into(
        &self,
        pose: Option<&PlanePose>,
        beams: &[u32],
        shift_px: [i64; 2],
        seed: u64,
        data: &mut [u8],
    ) -> Vec<TrueSpot> {
        let cam = &self.rig.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        assert_eq!(data.len(), w * h, "a frame of {w} × {h} pixels");
        let sx = shift_px[0].rem_euclid(w as i64) as usize;
        let sy = shift_px[1].rem_euclid(h as i64) as usize;
        let mut spots = Vec::new();
        if let Some(pose) = pose {
            spots = true_spots(&self.rig, pose);
            spots.retain(|s| beams.contains(&s.laser));
            size_spots(&self.rig, pose, &self.settings, &mut spots);
        }

        // Each run of pixels reads its noise from the table at an offset of its own.
        let mut rng = Rng::new(seed);
        // (The table is NOISE_TABLE_LEN long.)
        let offsets: Vec<usize> = (0..w * h)
            .step_by(NOISE_RUN_PX)
            .map(|_| (rng.next_u64() % (NOISE_TABLE_LEN - NOISE_RUN_PX + 1) as u64) as usize)
            .collect();
        let noise_at = |i: usize| self.noise[offsets[i / NOISE_RUN_PX] + i % NOISE_RUN_PX];
        let texture_index = |x: usize, y: usize| ((y + sy) % h) * w + (x + sx) % w;

        // Every pixel as the bare texture.
        self.expose_bare(data, [sx, sy], &offsets);

        // Around the spots: the texture, the clutter and the spots summed (in that order, as
        // a whole frame sums them), in patches that each hold whole spots.
        let drawn: Vec<(&TrueSpot, Footprint)> = spots
            .iter()
            .filter(|s| self.rig.beam(s.laser).is_some())
            .filter_map(|s| Some((s, gaussian_footprint(w, h, s.u, s.v, s.sigma_px)?)))
            .collect();
        let mut rects: Vec<Rect> = Vec::new();
        for (_, f) in &drawn {
            let mut merged = f.rect;
            while let Some(k) = rects.iter().position(|r| r.overlaps(&merged)) {
                merged = merged.union(&rects.swap_remove(k));
            }
            rects.push(merged);
        }
        let mut patches: Vec<Patch> = rects
            .into_iter()
            .map(|rect| {
                let mut signal = Vec::with_capacity(rect.width() * (rect.y1 - rect.y0 + 1));
                for y in rect.y0..=rect.y1 {
                    signal.extend((rect.x0..=rect.x1).map(|x| self.texture[texture_index(x, y)]));
                }
                Patch { rect, signal }
            })
            .collect();
        let sensor = Sensor::of(&self.settings);
        let expose =
            |i: usize, e: f32| Sensor::count(Sensor::level(e), sensor.sigma(e), noise_at(i));
        for run in &self.clutter_runs {
            let (y, x0) = (run.y, run.x0);
            let lit = &self.clutter[run.first..run.first + run.len];
            let row = ((y + sy) % h) * w;
            let under_patch = patches.iter().any(|p| {
                (p.rect.y0..=p.rect.y1).contains(&y) && p.rect.x0 < x0 + run.len && x0 <= p.rect.x1
            });
            if under_patch {
                for (k, &(i, c)) in lit.iter().enumerate() {
                    let x = x0 + k;
                    match patches.iter_mut().find(|p| p.rect.contains(x, y)) {
                        Some(p) => p.signal[(y - p.rect.y0) * p.rect.width() + x - p.rect.x0] += c,
                        None => data[i] = expose(i, self.texture[texture_index(x, y)] + c),
                    }
                }
                continue;
            }
            // Stretches that read the texture and the noise table straight on.
            let mut k = 0;
            while k < run.len {
                let (x, i) = (x0 + k, y * w + x0 + k);
                let column = (x + sx) % w;
                let within = i % NOISE_RUN_PX;
                let n = (run.len - k).min(w - column).min(NOISE_RUN_PX - within);
                let texture = &self.texture[row + column..][..n];
                let z = &self.noise[offsets[i / NOISE_RUN_PX] + within..][..n];
                for (((o, &t), &(_, c)), &z) in data[i..i + n]
                    .iter_mut()
                    .zip(texture)
                    .zip(&lit[k..k + n])
                    .zip(z)
                {
                    let e = t + c;
                    *o = Sensor::count(Sensor::level(e), sensor.sigma(e), z);
                }
                k += n;
            }
        }
        for (spot, f) in &drawn {
            let Some(p) = patches
                .iter_mut()
                .find(|p| p.rect.contains(f.rect.x0, f.rect.y0))
            else {
                continue;
            };
            let pw = p.rect.width();
            let fw = f.rect.width();
            let grain = spot_speckle(f, spot.laser, &self.settings, seed);
            for (j, y) in (f.rect.y0..=f.rect.y1).enumerate() {
                let row = &mut p.signal[(y - p.rect.y0) * pw + f.rect.x0 - p.rect.x0..];
                for (i, s) in row[..fw].iter_mut().enumerate() {
                    let g = grain.as_ref().map_or(1.0, |g| f64::from(g[j * fw + i]));
                    *s += (spot.flux * f.wx[i] * f.wy[j] * g) as f32;
                }
            }
        }
        for p in &patches {
            let pw = p.rect.width();
            for (y, row) in (p.rect.y0..=p.rect.y1).zip(p.signal.chunks_exact(pw)) {
                for (x, &e) in (p.rect.x0..=p.rect.x1).zip(row) {
                    let i = y * w + x;
                    data[i] = expose(i, e);
                }
            }
        }
        spots
    }

    /// Exposes the frame (`data`) as the bare texture shifted by `shift`, each run of
    /// [`NOISE_RUN_PX`] pixels with its noise from `offsets`: a frame row is the texture row
    /// from column `shift[0]` on, then its columns before it.
    fn expose_bare(&self, data: &mut [u8], shift: [usize; 2], offsets: &[usize]) {
        let cam = &self.rig.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let [sx, sy] = shift;
        for (y, out) in data.chunks_exact_mut(w).enumerate() {
            let row = ((y + sy) % h) * w;
            let level = &self.bare_level[row..][..w];
            let sigma = &self.bare_sigma[row..][..w];
            // Frame columns `from..` show texture columns `columns`.
            for (from, columns) in [(0, sx..w), (w - sx, 0..sx)] {
                let mut x = from;
                let mut c = columns.start;
                while c < columns.end {
                    let i = y * w + x;
                    let within = i % NOISE_RUN_PX;
                    let n = (NOISE_RUN_PX - within).min(columns.end - c);
                    let z = &self.noise[offsets[i / NOISE_RUN_PX] + within..][..n];
                    for (((o, &e), &s), &z) in out[x..x + n]
                        .iter_mut()
                        .zip(&level[c..c + n])
                        .zip(&sigma[c..c + n])
                        .zip(z)
                    {
                        *o = Sensor::count(e, s, z);
                    }
                    x += n;
                    c += n;
                }
            }
        }
    }
}

/// `x`, in 0..=32767, rounded to the nearest integer (ties to even): the float's own rounding
/// of `x + 2²³`, whose last bits are then that integer. Unlike a cast, many at a time.
#[inline(always)]
fn round_small(x: f32) -> i16 {
    const TWO_23: f32 = 8_388_608.0;
    (x + TWO_23).to_bits().wrapping_sub(TWO_23.to_bits()) as i16
}

/// The sensor's noise model of [`SceneSettings`], as a [`Renderer`] exposes with it: in fixed
/// point, so that many pixels are exposed at once. A pixel of signal `e` counts, `e` taken
/// as at least 0, becomes `e + σ(e)·z` with `σ(e)² = read + gain·e` and `z` a standard normal
/// deviate, rounded to the nearest count and clipped to 0..=255. The level is in sixteenths of
/// a count (up to 2047 counts, which is white anyway), σ in 1/512 count, `z` in 1/2048.
#[derive(Debug, Clone, Copy)]
struct Sensor {
    /// Read noise variance, counts².
    read: f32,
    /// Shot noise variance per count.
    gain: f32,
}

impl Sensor {
    fn of(settings: &SceneSettings) -> Self {
        Self {
            read: (settings.read_noise * settings.read_noise) as f32,
            gain: settings.shot_noise_gain as f32,
        }
    }

    /// The level of a signal of `e` counts, in sixteenths of a count.
    #[allow(clippy::manual_clamp)] // `max` takes a NaN to 0, where `clamp` would keep it.
    fn level(e: f32) -> i16 {
        round_small(e.max(0.0).min(2047.0) * 16.0)
    }

    /// The noise σ of a signal of `e` counts, in 1/512 count.
    fn sigma(&self, e: f32) -> i16 {
        round_small(((self.read + self.gain * e.max(0.0)).sqrt() * 512.0).min(32767.0))
    }

    /// A standard normal deviate in 1/2048.
    fn deviate(z: f64) -> i16 {
        (z * 2048.0).round() as i16
    }

    /// The count of a pixel at `level` with noise σ `sigma` and deviate `z` (each as above):
    /// the noise σ·z in sixteenths of a count (rounded down), added to the level, rounded to
    /// the nearest count, clipped to 0..=255.
    #[inline(always)]
    fn count(level: i16, sigma: i16, z: i16) -> u8 {
        let noise = ((i32::from(sigma) * i32::from(z)) >> 16) as i16;
        let v = level.saturating_add(noise).saturating_add(8) >> 4;
        v.clamp(0, 255) as u8
    }
}

/// Converts a Gray8 image to YUYV (Y = gray, neutral chroma), as a YUYV camera would send it.
pub fn gray_to_yuyv(image: &Image) -> Image {
    let mut data = Vec::with_capacity(image.data.len() * 2);
    for &g in &image.data {
        data.extend_from_slice(&[g, 128]);
    }
    Image {
        width: image.width,
        height: image.height,
        format: PixelFormat::Yuyv,
        data,
    }
}

/// Converts a Gray8 image to RGB8 with the signal in `channel` (0 = red) and a dimmer copy in
/// the others, as a red laser on a grey surface looks to a colour camera.
pub fn gray_to_rgb(image: &Image, channel: usize) -> Image {
    let mut data = Vec::with_capacity(image.data.len() * 3);
    for &g in &image.data {
        for c in 0..3 {
            data.push(if c == channel { g } else { g / 2 });
        }
    }
    Image {
        width: image.width,
        height: image.height,
        format: PixelFormat::Rgb8,
        data,
    }
}

/// Bilinear interpolation of a random grid with `cell`-pixel cells, amplitude ±1.
struct ValueNoise {
    cell: f64,
    cols: usize,
    values: Vec<f32>,
}

impl ValueNoise {
    fn new(w: usize, h: usize, cell: f64, rng: &mut Rng) -> Self {
        let cols = (w as f64 / cell).ceil() as usize + 2;
        let rows = (h as f64 / cell).ceil() as usize + 2;
        let values = (0..cols * rows)
            .map(|_| (rng.uniform() * 2.0 - 1.0) as f32)
            .collect();
        Self { cell, cols, values }
    }

    fn at(&self, x: usize, y: usize) -> f32 {
        let (fx, fy) = (x as f64 / self.cell, y as f64 / self.cell);
        let (ix, iy) = (fx as usize, fy as usize);
        let (tx, ty) = ((fx - ix as f64) as f32, (fy - iy as f64) as f32);
        let i = iy * self.cols + ix;
        let (a, b) = (self.values[i], self.values[i + 1]);
        let (c, d) = (self.values[i + self.cols], self.values[i + self.cols + 1]);
        let top = a + (b - a) * tx;
        let bottom = c + (d - c) * tx;
        top + (bottom - top) * ty
    }
}

/// [`ValueNoise`] that repeats itself every `w` × `h` pixels: a whole number of cells of about
/// `cell` pixels across each, the grid wrapping around.
struct PeriodicNoise {
    cell: [f64; 2],
    cols: usize,
    rows: usize,
    values: Vec<f32>,
}

impl PeriodicNoise {
    fn new(w: usize, h: usize, cell: f64, rng: &mut Rng) -> Self {
        let cols = ((w as f64 / cell).round() as usize).max(1);
        let rows = ((h as f64 / cell).round() as usize).max(1);
        let values = (0..cols * rows)
            .map(|_| (rng.uniform() * 2.0 - 1.0) as f32)
            .collect();
        Self {
            cell: [w as f64 / cols as f64, h as f64 / rows as f64],
            cols,
            rows,
            values,
        }
    }

    fn at(&self, x: usize, y: usize) -> f32 {
        let (fx, fy) = (x as f64 / self.cell[0], y as f64 / self.cell[1]);
        let (ix, iy) = (fx as usize % self.cols, fy as usize % self.rows);
        let (tx, ty) = (fx.fract() as f32, fy.fract() as f32);
        let (jx, jy) = ((ix + 1) % self.cols, (iy + 1) % self.rows);
        let v = |i: usize, j: usize| self.values[j * self.cols + i];
        let top = v(ix, iy) + (v(jx, iy) - v(ix, iy)) * tx;
        let bottom = v(ix, jy) + (v(jx, jy) - v(ix, jy)) * tx;
        top + (bottom - top) * ty
    }
}

/// [`background`], periodic across the `w` × `h` frame.
fn periodic_background(w: usize, h: usize, s: &SceneSettings, rng: &mut Rng) -> Vec<f32> {
    let smooth = PeriodicNoise::new(w, h, 80.0, rng);
    let fine = PeriodicNoise::new(w, h, s.fine_texture_cell_px, rng);
    layered(w, h, s, |x, y| smooth.at(x, y), |x, y| fine.at(x, y))
}

fn background(w: usize, h: usize, s: &SceneSettings, rng: &mut Rng) -> Vec<f32> {
    let smooth = ValueNoise::new(w, h, 80.0, rng);
    let fine = ValueNoise::new(w, h, s.fine_texture_cell_px, rng);
    layered(w, h, s, |x, y| smooth.at(x, y), |x, y| fine.at(x, y))
}

/// The background level with the smooth and the fine texture laid over it, row by row.
fn layered(
    w: usize,
    h: usize,
    s: &SceneSettings,
    smooth: impl Fn(usize, usize) -> f32,
    fine: impl Fn(usize, usize) -> f32,
) -> Vec<f32> {
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            out.push(
                s.background as f32
                    + s.smooth_texture as f32 * smooth(x, y)
                    + s.fine_texture as f32 * fine(x, y),
            );
        }
    }
    out
}

fn add_clutter(rig: &Rig, signal: &mut [f32], s: &SceneSettings, rng: &mut Rng) {
    let (w, h) = (rig.camera.width as usize, rig.camera.height as usize);
    let lines: Vec<(f64, f64)> = rig
        .beams
        .iter()
        .flat_map(|b| rig.image_line(b, 2.0))
        .map(|(u, v, _)| (u, v))
        .collect();
    place_clutter(w, h, &lines, signal, s, rng);
}

/// Clutter blobs and disks anywhere on a `w` × `h` frame at least `clutter_line_distance_px`
/// from every point of `keep_clear`.
fn place_clutter(
    w: usize,
    h: usize,
    keep_clear: &[(f64, f64)],
    signal: &mut [f32],
    s: &SceneSettings,
    rng: &mut Rng,
) {
    let clear = |u: f64, v: f64, radius: f64| {
        keep_clear
            .iter()
            .all(|&(lu, lv)| (lu - u).hypot(lv - v) >= s.clutter_line_distance_px + radius)
    };
    let total = s.clutter_spots + s.clutter_disks;
    let mut placed = 0;
    for _ in 0..total * 50 {
        if placed == total {
            break;
        }
        let disk = placed >= s.clutter_spots;
        let u = rng.range(0.0, w as f64);
        let v = rng.range(0.0, h as f64);
        if disk {
            let radius = rng.range(8.0, 25.0);
            let level = rng.range(80.0, 200.0);
            if !clear(u, v, radius + 3.0) {
                continue;
            }
            add_disk(signal, w, h, u, v, radius, level);
        } else {
            let sigma = rng.range(1.0, 2.5);
            let peak = rng.range(60.0, 250.0);
            if !clear(u, v, 3.0 * sigma) {
                continue;
            }
            let flux = peak * std::f64::consts::TAU * sigma * sigma;
            add_gaussian(signal, w, h, u, v, sigma, flux);
        }
        placed += 1;
    }
}

fn add_disk(signal: &mut [f32], w: usize, h: usize, u: f64, v: f64, radius: f64, level: f64) {
    let r = radius + 3.0;
    let (x0, x1) = (
        ((u - r).floor().max(0.0)) as usize,
        ((u + r).ceil() as usize).min(w - 1),
    );
    let (y0, y1) = (
        ((v - r).floor().max(0.0)) as usize,
        ((v + r).ceil() as usize).min(h - 1),
    );
    for y in y0..=y1 {
        for x in x0..=x1 {
            let d = (x as f64 - u).hypot(y as f64 - v);
            // Soft edge over about 2 px.
            let a = (1.0 - (d - radius) / 2.0).clamp(0.0, 1.0);
            signal[y * w + x] += (level * a) as f32;
        }
    }
}

/// Adds a pixel-integrated Gaussian of total `flux` centred at `(u, v)`.
fn add_gaussian(signal: &mut [f32], w: usize, h: usize, u: f64, v: f64, sigma: f64, flux: f64) {
    let Some(f) = gaussian_footprint(w, h, u, v, sigma) else {
        return;
    };
    for (j, y) in (f.rect.y0..=f.rect.y1).enumerate() {
        for (i, x) in (f.rect.x0..=f.rect.x1).enumerate() {
            signal[y * w + x] += (flux * f.wx[i] * f.wy[j]) as f32;
        }
    }
}

/// Where a pixel-integrated Gaussian of σ `sigma` centred at `(u, v)` lies on a `w` × `h`
/// frame, and its weights: pixel `(x, y)` of the rectangle gets `wx[x − x0] · wy[y − y0]` of
/// its total. `None`: it lies off the frame.
struct Footprint {
    rect: Rect,
    wx: Vec<f64>,
    wy: Vec<f64>,
}

fn gaussian_footprint(w: usize, h: usize, u: f64, v: f64, sigma: f64) -> Option<Footprint> {
    let r = (4.5 * sigma).ceil() + 1.0;
    let x0 = (u - r).floor().max(0.0) as usize;
    let x1 = ((u + r).ceil().max(0.0) as usize).min(w - 1);
    let y0 = (v - r).floor().max(0.0) as usize;
    let y1 = ((v + r).ceil().max(0.0) as usize).min(h - 1);
    if x0 > x1 || y0 > y1 {
        return None;
    }
    let k = 1.0 / (std::f64::consts::SQRT_2 * sigma);
    // Pixel x covers [x − 0.5, x + 0.5]: the integral is a difference of error functions.
    let weights = |lo: usize, hi: usize, c: f64| -> Vec<f64> {
        (lo..=hi)
            .map(|i| 0.5 * (erf((i as f64 + 0.5 - c) * k) - erf((i as f64 - 0.5 - c) * k)))
            .collect()
    };
    Some(Footprint {
        rect: Rect { x0, x1, y0, y1 },
        wx: weights(x0, x1, u),
        wy: weights(y0, y1, v),
    })
}

fn expose(signal: &[f32], w: usize, h: usize, s: &SceneSettings, rng: &mut Rng) -> Image {
    let data = signal
        .iter()
        .map(|&e| {
            let e = e.max(0.0) as f64;
            let sd = (s.read_noise * s.read_noise + s.shot_noise_gain * e).sqrt();
            (e + sd * rng.gaussian()).round().clamp(0.0, 255.0) as u8
        })
        .collect();
    Image {
        width: w as u32,
        height: h as u32,
        format: PixelFormat::Gray8,
        data,
    }
}

/// The error function, to 1.2e-7 (Numerical Recipes' erfc Chebyshev fit): ample for rendering.
pub fn erf(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let erfc = t * poly.exp();
    if x >= 0.0 {
        1.0 - erfc
    } else {
        erfc - 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erf_is_accurate() {
        for &(x, e) in &[
            (0.0, 0.0),
            (0.5, 0.520_499_877_8),
            (1.0, 0.842_700_792_9),
            (-2.0, -0.995_322_265_0),
        ] {
            assert!((erf(x) - e).abs() < 2e-7, "{x}");
        }
    }

    #[test]
    fn rng_is_deterministic_and_roughly_normal() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        assert_eq!(a.next_u64(), b.next_u64());
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|_| a.gaussian()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
    }

    use crate::laser::examples::rig5 as example_rig;

    /// The brightest pixel within `r` px of `(u, v)`.
    fn peak_near(image: &Image, u: f64, v: f64, r: i64) -> u8 {
        let (w, h) = (image.width as i64, image.height as i64);
        let (cu, cv) = (u.round() as i64, v.round() as i64);
        let mut best = 0;
        for y in (cv - r).max(0)..=(cv + r).min(h - 1) {
            for x in (cu - r).max(0)..=(cu + r).min(w - 1) {
                best = best.max(image.data[(y * w + x) as usize]);
            }
        }
        best
    }

    #[test]
    fn a_renderer_places_the_spots_of_render_and_only_those_asked_for() {
        let rig = example_rig();
        let pose = PlanePose {
            distance_mm: 3000.0,
            theta_x_deg: 10.0,
            theta_y_deg: -5.0,
        };
        let settings = SceneSettings::default();
        let renderer = Renderer::new(&rig, &settings, 3);
        let all: Vec<u32> = rig.beams.iter().map(|b| b.id).collect();
        let full = renderer.render(Some(&pose), &all, [0, 0], 10);
        assert_eq!(full.spots, render(&rig, &pose, &settings, 3).spots);
        assert_eq!(full.spots.len(), 5);
        assert_eq!(
            (full.image.width, full.image.height, full.image.data.len()),
            (1280, 720, 1280 * 720)
        );

        // Beams 1 and 3 left out: their spots are neither listed nor drawn.
        let some = renderer.render(Some(&pose), &[0, 2, 4], [0, 0], 10);
        let ids: Vec<u32> = some.spots.iter().map(|s| s.laser).collect();
        assert_eq!(ids, [0, 2, 4]);
        for spot in &full.spots {
            let drawn = peak_near(&some.image, spot.u, spot.v, 2);
            let lit = peak_near(&full.image, spot.u, spot.v, 2);
            if ids.contains(&spot.laser) {
                assert_eq!(drawn, lit, "beam {}", spot.laser);
            } else {
                assert!(
                    f64::from(lit) > f64::from(drawn) + 60.0,
                    "beam {}: {lit} lit, {drawn} left out",
                    spot.laser
                );
            }
        }

        // The lasers off: the same background, no spot.
        let off = renderer.render(None, &all, [0, 0], 10);
        assert!(off.spots.is_empty());
        for spot in &full.spots {
            assert!(peak_near(&off.image, spot.u, spot.v, 2) < 120, "{spot:?}");
        }
        let mean = |i: &Image| i.data.iter().map(|&p| f64::from(p)).sum::<f64>() / 921_600.0;
        assert!(
            (mean(&off.image) - 40.0).abs() < 5.0,
            "{}",
            mean(&off.image)
        );
        // The same seed gives the same frame; another seed other noise.
        assert_eq!(renderer.render(Some(&pose), &all, [0, 0], 10), full);
        assert_ne!(
            renderer.render(Some(&pose), &all, [0, 0], 11).image,
            full.image
        );
    }

    /// A frame as [`Renderer::render`] defines it: the whole frame's signal summed (the
    /// texture shifted, the clutter, the spots), then exposed pixel by pixel, each run of
    /// [`NOISE_RUN_PX`] pixels with its noise from its own offset in the table.
    fn summed_and_exposed(
        r: &Renderer,
        pose: Option<&PlanePose>,
        beams: &[u32],
        shift_px: [i64; 2],
        seed: u64,
    ) -> Scene {
        let (w, h) = (r.rig.camera.width as usize, r.rig.camera.height as usize);
        let sx = shift_px[0].rem_euclid(w as i64) as usize;
        let sy = shift_px[1].rem_euclid(h as i64) as usize;
        let mut signal = Vec::with_capacity(w * h);
        for y in 0..h {
            let row = &r.texture[((y + sy) % h) * w..][..w];
            signal.extend_from_slice(&row[sx..]);
            signal.extend_from_slice(&row[..sx]);
        }
        for &(i, c) in &r.clutter {
            signal[i] += c;
        }
        let mut spots = Vec::new();
        if let Some(pose) = pose {
            spots = true_spots(&r.rig, pose);
            spots.retain(|s| beams.contains(&s.laser));
            add_spots(&r.rig, pose, &r.settings, &mut spots, &mut signal, seed);
        }
        let mut rng = Rng::new(seed);
        let sensor = Sensor::of(&r.settings);
        let last_offset = (r.noise.len() - NOISE_RUN_PX) as u64;
        let mut data = vec![0u8; w * h];
        for (out, e) in data
            .chunks_mut(NOISE_RUN_PX)
            .zip(signal.chunks(NOISE_RUN_PX))
        {
            let offset = (rng.next_u64() % (last_offset + 1)) as usize;
            for ((o, &e), &z) in out.iter_mut().zip(e).zip(&r.noise[offset..]) {
                *o = Sensor::count(Sensor::level(e), sensor.sigma(e), z);
            }
        }
        let image = Image {
            width: w as u32,
            height: h as u32,
            format: PixelFormat::Gray8,
            data,
        };
        Scene { image, spots }
    }

    #[test]
    fn a_renderer_exposes_every_pixel_as_the_summed_frame_does() {
        let small = Rig::parse(
            include_str!("../../tests/data/laser/rig-640x360.toml"),
            "rig-640x360.toml",
        )
        .unwrap();
        // Wide spots: their patches overlap one another and the clutter.
        let wide = SceneSettings {
            psf_sigma_px: 25.0,
            ..SceneSettings::default()
        };
        let poses = [
            PlanePose {
                distance_mm: 1200.0,
                theta_x_deg: 0.0,
                theta_y_deg: 0.0,
            },
            PlanePose {
                distance_mm: 3000.0,
                theta_x_deg: 10.0,
                theta_y_deg: -5.0,
            },
            PlanePose {
                distance_mm: 7000.0,
                theta_x_deg: -30.0,
                theta_y_deg: 20.0,
            },
        ];
        // Speckle: drawn alike by both.
        let speckled = SceneSettings {
            speckle_contrast: 1.0,
            ..SceneSettings::default()
        };
        let mut frames = 0;
        for (rig, settings) in [
            (example_rig(), SceneSettings::default()),
            (example_rig(), speckled),
            (example_rig(), wide.clone()),
            (small.clone(), SceneSettings::default()),
            (small, wide),
        ] {
            let renderer = Renderer::new(&rig, &settings, 12);
            let all: Vec<u32> = rig.beams.iter().map(|b| b.id).collect();
            for (k, pose) in poses.iter().enumerate() {
                for (beams, shift) in [
                    (&all[..], [0, 0]),
                    (&all[1..], [333, -77]),
                    (&all[..2], [-1281, 1000]),
                ] {
                    let seed = 40 + k as u64;
                    let got = renderer.render(Some(pose), beams, shift, seed);
                    let want = summed_and_exposed(&renderer, Some(pose), beams, shift, seed);
                    assert_eq!(got.spots, want.spots, "{pose:?} {beams:?} {shift:?}");
                    assert!(got.image == want.image, "{pose:?} {beams:?} {shift:?}");
                    frames += 1;
                }
            }
            let off = renderer.render(None, &all, [5, 6], 3);
            assert!(off == summed_and_exposed(&renderer, None, &all, [5, 6], 3));
        }
        assert_eq!(frames, 45);
    }

    #[test]
    fn the_fixed_point_sensor_rounds_as_the_noise_model_does() {
        let sensor = Sensor::of(&SceneSettings::default());
        let mut rng = Rng::new(5);
        let mut off = 0;
        for _ in 0..100_000 {
            let e = rng.range(-5.0, 300.0) as f32;
            let z = rng.gaussian();
            let got = Sensor::count(Sensor::level(e), sensor.sigma(e), Sensor::deviate(z));
            let e = f64::from(e.max(0.0));
            let want = (e + (4.0 + 0.05 * e).sqrt() * z).round().clamp(0.0, 255.0);
            let d = (f64::from(got) - want).abs();
            assert!(d <= 1.0, "{e} {z}: {got} for {want}");
            off += usize::from(d != 0.0);
        }
        // Only levels within a fraction of a sixteenth of a half count round otherwise.
        assert!(off < 3_000, "{off} of 100 000 off by one");
        // Without noise: the level (to a sixteenth) rounded to the nearest count, halves up.
        let quiet = Sensor {
            read: 0.0,
            gain: 0.0,
        };
        for (e, want) in [
            (0.0, 0),
            (12.45, 12),
            (12.5, 13),
            (254.6, 255),
            (900.0, 255),
        ] {
            let got = Sensor::count(Sensor::level(e), quiet.sigma(e), Sensor::deviate(1.5));
            assert_eq!(got, want, "{e}");
        }
    }

    #[test]
    fn a_renderers_frames_solve_like_renders() {
        let rig = example_rig();
        let renderer = Renderer::new(&rig, &SceneSettings::default(), 8);
        let mut detector = crate::laser::Detector::new(&rig);
        for (i, &(d, tx, ty)) in [
            (1500.0, 0.0, 0.0),
            (4000.0, 20.0, -10.0),
            (6500.0, -8.0, 15.0),
        ]
        .iter()
        .enumerate()
        {
            let pose = PlanePose {
                distance_mm: d,
                theta_x_deg: tx,
                theta_y_deg: ty,
            };
            let frame = renderer.render(Some(&pose), &[0, 1, 2, 3, 4], [0, 0], i as u64);
            detector.reset_tracking();
            let sol = detector.solve(&frame.image.as_frame()).unwrap();
            assert_eq!(sol.spots.len(), 5, "{pose:?}");
            let dz = (sol.distance_mm - d).abs();
            assert!(
                dz < 6.0 * sol.sigma_distance_mm + 0.5,
                "{pose:?}: {dz:.2} mm off (σ {:.2})",
                sol.sigma_distance_mm
            );
            assert!((sol.theta_x_deg - tx).abs() < 6.0 * sol.sigma_theta_x_deg + 0.05);
            assert!((sol.theta_y_deg - ty).abs() < 6.0 * sol.sigma_theta_y_deg + 0.05);
            // Three beams left: still a plane, from those three.
            detector.reset_tracking();
            let three = renderer.render(Some(&pose), &[0, 2, 3], [0, 0], i as u64);
            let sol = detector.solve(&three.image.as_frame()).unwrap();
            let ids: Vec<u32> = sol.spots.iter().map(|s| s.laser).collect();
            assert_eq!(ids, [0, 2, 3], "{pose:?}");
            // Two: refused.
            detector.reset_tracking();
            let two = renderer.render(Some(&pose), &[1, 4], [0, 0], i as u64);
            let refusal = detector.solve(&two.image.as_frame()).unwrap_err();
            assert_eq!(refusal.reason, crate::laser::RefusalReason::TooFewSpots);
        }
    }

    #[test]
    fn a_renderers_texture_shifts_without_a_seam_and_its_clutter_stays() {
        let rig = example_rig();
        let quiet = SceneSettings {
            read_noise: 0.0,
            shot_noise_gain: 0.0,
            ..SceneSettings::default()
        };
        let (w, h) = (1280usize, 720usize);
        let bare = Renderer::new(
            &rig,
            &SceneSettings {
                clutter_spots: 0,
                clutter_disks: 0,
                ..quiet.clone()
            },
            4,
        );
        let at = |i: &Image, x: usize, y: usize| i32::from(i.data[y * w + x]);
        let still = bare.render(None, &[], [0, 0], 1).image;
        let moved = bare.render(None, &[], [700, -30], 2).image;
        for (x, y) in [(0, 0), (579, 29), (580, 30), (1279, 719), (100, 500)] {
            let (tx, ty) = ((x + 700) % w, (y + h - 30) % h);
            assert_eq!(at(&moved, x, y), at(&still, tx, ty), "({x}, {y})");
        }
        // No seam: across the wrap the texture steps no more than within the frame.
        let step = |i: &Image, x0: usize, x1: usize, y: usize| (at(i, x0, y) - at(i, x1, y)).abs();
        let inside = (0..h).map(|y| step(&still, 640, 641, y)).max().unwrap();
        let across = (0..h).map(|y| step(&still, w - 1, 0, y)).max().unwrap();
        let down = (0..w)
            .map(|x| (at(&still, x, h - 1) - at(&still, x, 0)).abs())
            .max()
            .unwrap();
        assert!(
            across <= inside + 2 && down <= inside + 2,
            "{inside} {across} {down}"
        );

        // The clutter stays where it was drawn, off the beams' lines.
        let cluttered = Renderer::new(&rig, &quiet, 4);
        let a = cluttered.render(None, &[], [0, 0], 1).image;
        let b = cluttered.render(None, &[], [333, 77], 1).image;
        let (i, _) = cluttered
            .clutter
            .iter()
            .copied()
            .max_by(|x, y| x.1.total_cmp(&y.1))
            .unwrap();
        assert!(
            a.data[i] > 120 && b.data[i] > 120,
            "{} {}",
            a.data[i],
            b.data[i]
        );
    }

    /// The texture under a spot biases its centre: the same texture under every frame biases
    /// every plane alike (with this seed θx by about 8°, the distance by about 44 mm at 7 m);
    /// shifted from frame to frame it averages out, as over fresh scenes.
    #[test]
    fn a_shifting_texture_leaves_no_bias_in_the_planes() {
        let rig = example_rig();
        let pose = PlanePose {
            distance_mm: 7000.0,
            theta_x_deg: 45.0,
            theta_y_deg: 0.0,
        };
        let renderer = Renderer::new(&rig, &SceneSettings::default(), 6);
        let mut detector = crate::laser::Detector::new(&rig);
        let (mut theta, mut distance) = (Vec::new(), Vec::new());
        for i in 0..40i64 {
            let shift = [i * 37, i * 23];
            let frame = renderer.render(Some(&pose), &[0, 1, 2, 3, 4], shift, i as u64);
            detector.reset_tracking();
            if let Ok(sol) = detector.solve(&frame.image.as_frame()) {
                theta.push(sol.theta_x_deg);
                distance.push(sol.distance_mm);
            }
        }
        assert!(theta.len() >= 36, "{} planes", theta.len());
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let (t, d) = (mean(&theta), mean(&distance));
        assert!((t - 45.0).abs() < 2.5, "mean θx {t:.1}°: {theta:?}");
        assert!(
            (d - 7000.0).abs() < 15.0,
            "mean distance {d:.1} mm: {distance:?}"
        );
    }

    /// Mean, variance and the correlation at `lag` pixels along rows of a speckle pattern.
    fn pattern_stats(p: &[f32], w: usize, lag: usize) -> (f64, f64, f64) {
        let n = p.len() as f64;
        let mean = p.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let var = p
            .iter()
            .map(|&x| (f64::from(x) - mean).powi(2))
            .sum::<f64>()
            / n;
        let (mut c, mut k) = (0.0, 0.0);
        for row in p.chunks_exact(w) {
            for x in 0..w - lag {
                c += (f64::from(row[x]) - mean) * (f64::from(row[x + lag]) - mean);
                k += 1.0;
            }
        }
        (mean, var, c / k / var)
    }

    #[test]
    fn speckle_has_mean_one_and_its_grain_follows_the_aperture() {
        let at = |n: f64| SceneSettings {
            f_number: n,
            ..SceneSettings::default()
        };
        // f/4, 650 nm, 3 µm pixels: grains of 2.1 px diameter.
        assert!((at(4.0).speckle_grain_px() - 2.115).abs() < 0.01);
        for (seed, n) in [(1, 4.0), (2, 16.0)] {
            let p = speckle(300, 300, at(n).speckle_grain_px(), 1.0, seed);
            let (mean, _, _) = pattern_stats(&p, 300, 1);
            assert!((mean - 1.0).abs() < 0.03, "f/{n}: mean {mean}");
            assert!(p.iter().all(|&x| x >= 0.0));
        }
        // Grains much larger than a pixel: fully developed (contrast 1), correlated as the
        // aperture's Airy pattern, σ = 0.179 of the grain diameter; twice the f-number, twice
        // the grain.
        for (seed, n) in [(3, 32.0), (4, 64.0)] {
            let grain = at(n).speckle_grain_px();
            let p = speckle(400, 400, grain, 1.0, seed);
            let (_, var, corr) = pattern_stats(&p, 400, 3);
            assert!(
                (0.8..1.15).contains(&var.sqrt()),
                "f/{n}: contrast {}",
                var.sqrt()
            );
            let sigma = 3.0 / (-2.0 * corr.ln()).sqrt();
            let want = 0.179 * grain;
            assert!(
                (sigma / want - 1.0).abs() < 0.2,
                "f/{n}: correlation σ {sigma:.2} px, want {want:.2}"
            );
        }
        // Grains smaller than a pixel average out within it; a lower surface contrast scales
        // the pattern's.
        let fine = speckle(300, 300, at(1.4).speckle_grain_px(), 1.0, 5);
        let (mean, var, corr) = pattern_stats(&fine, 300, 1);
        assert!(
            (mean - 1.0).abs() < 0.03 && var.sqrt() < 0.6,
            "{mean} {var}"
        );
        assert!(corr < 0.3, "{corr}");
        let half = speckle(300, 300, at(32.0).speckle_grain_px(), 0.5, 3);
        let full = speckle(300, 300, at(32.0).speckle_grain_px(), 1.0, 3);
        let (_, vh, _) = pattern_stats(&half, 300, 1);
        let (_, vf, _) = pattern_stats(&full, 300, 1);
        assert!(((vh / vf).sqrt() - 0.5).abs() < 0.01, "{vh} {vf}");
        assert!(speckle(10, 10, 2.0, 0.0, 1).iter().all(|&x| x == 1.0));
    }

    #[test]
    fn a_speckled_spot_keeps_its_signal_on_average() {
        let rig = example_rig();
        let pose = PlanePose {
            distance_mm: 2000.0,
            theta_x_deg: 5.0,
            theta_y_deg: 5.0,
        };
        let plain = SceneSettings {
            read_noise: 0.0,
            shot_noise_gain: 0.0,
            clutter_spots: 0,
            clutter_disks: 0,
            spot_flux_at_1m: 4_000.0,
            ..SceneSettings::default()
        };
        let speckled = SceneSettings {
            speckle_contrast: 1.0,
            ..plain.clone()
        };
        // The spot's signal: the laser-on frame minus the laser-off frame around it.
        let signal = |settings: &SceneSettings, seed: u64| -> (f64, Vec<f64>) {
            let (on, off) = render_pair(&rig, &pose, settings, seed);
            let spot = on.spots[0];
            let (w, mut sum, mut pixels) = (1280usize, 0.0, Vec::new());
            let (cu, cv) = (spot.u.round() as usize, spot.v.round() as usize);
            for y in cv - 8..=cv + 8 {
                for x in cu - 8..=cu + 8 {
                    let d = f64::from(on.image.data[y * w + x]) - f64::from(off.data[y * w + x]);
                    sum += d;
                    pixels.push(d);
                }
            }
            (sum / spot.flux, pixels)
        };
        let (clean, clean_pixels) = signal(&plain, 1);
        assert!((clean - 1.0).abs() < 0.02, "{clean}");
        let n = 40;
        let mean = (0..n).map(|k| signal(&speckled, 10 + k).0).sum::<f64>() / n as f64;
        assert!(
            (mean - 1.0).abs() < 0.05,
            "speckled spots keep {mean} of their flux"
        );
        // ... but not their shape.
        let (_, grainy) = signal(&speckled, 3);
        let moved = grainy
            .iter()
            .zip(&clean_pixels)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(moved > 10.0, "{moved}");
    }

    #[test]
    fn pose_normal_follows_the_convention() {
        let p = PlanePose {
            distance_mm: 2000.0,
            theta_x_deg: 20.0,
            theta_y_deg: -10.0,
        };
        let n = p.normal();
        assert!((n[0].asin().to_degrees() + 10.0).abs() < 1e-12);
        assert!(((-n[1]).atan2(n[2]).to_degrees() - 20.0).abs() < 1e-12);
        assert!((n[0] * n[0] + n[1] * n[1] + n[2] * n[2] - 1.0).abs() < 1e-15);
    }
}
