//! Spot detection: finds each beam's spot on its own image line, sub-pixel, and keeps what it
//! learnt for the next frame. Pure: no I/O.
//!
//! At construction each beam's line (the beam between the near and the far range, projected
//! through the distortion model) is sampled about one pixel apart, and the pixel positions of a
//! band a few pixels wide across it are stored: a frame is read only there (a few thousand
//! pixels of a million). Along the band the intensity, weighted towards the line's middle and
//! smoothed along it over a far spot's width (a matched filter for a spot on its line), is
//! compared with its own neighbourhood further along the line (background subtraction that
//! follows texture and illumination); the strongest local peaks are refined in a square window
//! around their brightest pixel (lightly smoothed: laser speckle breaks a spot into grains),
//! grown until its border clears the spot: background (a plane) and noise from the window's
//! border, brightness over the background (the brightest pixel at least `min_peak_dn`, or
//! the smoothed peak `min_peak_sigma` times the smoothed border's noise: then the dim spot must
//! lie within half `max_line_offset_px` of its line, and of several the one standing highest
//! above its noise is taken), size from the 4-connected area above half the peak (too small:
//! hot pixel; too large: glint or lamp), centre from the thresholded intensity-weighted centroid
//! (optionally a Gaussian fit), which must lie on the line. The centre's 1σ along the line comes
//! from the same window (noise, its spatial correlation, and the signal), so the solver weighs
//! faint far spots less. The Gaussian fit removes most of the centroid's pixel-locking bias
//! (0.009 → 0.003 px at 4 m on clean renders) but is no better once surface texture dominates,
//! so the centroid is the default. A laser-off frame, when the lasers can be pulsed, is
//! subtracted pixel by pixel instead. The previous frame's spots are searched around first.

use nalgebra::{SMatrix, SVector};

use super::frame::{ChannelView, Frame, PixelFormat};
use super::rig::{Refine, Rig};
use super::solve::{solve, PlaneSolution, Refusal, RefusalReason, SpotObservation};

/// Spacing of the line samples, pixels.
const STEP_PX: f64 = 1.0;
/// The search profile's unit: a band pixel of weight 1 in the middle of the line, counted
/// 4 times along it, is this much (so the profile stays in counts of the middle pixel).
const ACROSS_WEIGHT_UNIT: i32 = 64;

/// One sample of a beam's image line.
#[derive(Debug, Clone, Copy)]
struct LineSample {
    u: f32,
    v: f32,
    /// Unit tangent, pointing from near to far.
    tu: f32,
    tv: f32,
}

/// A beam's precomputed search line.
#[derive(Debug, Clone)]
struct BeamLine {
    id: u32,
    samples: Vec<LineSample>,
    /// `2·band_px + 1` pixel positions per sample, across the line.
    band: Vec<(u16, u16)>,
}

/// Finds spots in frames of one rig; keeps each beam's last spot to search around first.
#[derive(Debug, Clone)]
pub struct Detector {
    rig: Rig,
    lines: Vec<BeamLine>,
    band_width: usize,
    /// Weight of each band pixel across the line, in 1/[`ACROSS_WEIGHT_UNIT`] (×4 along).
    across_weights: Vec<i32>,
    raw_profile: Vec<i32>,
    /// Per beam: sample index of the last frame's spot.
    tracks: Vec<Option<usize>>,
    found: Vec<SpotObservation>,
    profile: Vec<i32>,
    prefix: Vec<i64>,
    candidates: Vec<(usize, i32)>,
    stack: Vec<(i32, i32)>,
    stamps: Vec<u32>,
    stamp: u32,
    box_half: i32,
}

/// The pixels the detector reads: one channel, or its laser-on minus laser-off difference.
pub(super) trait Pixels {
    fn at(&self, x: u32, y: u32) -> i32;
}

struct Plain<'a>(ChannelView<'a>);

impl Pixels for Plain<'_> {
    #[inline]
    fn at(&self, x: u32, y: u32) -> i32 {
        self.0.get(x, y) as i32
    }
}

/// A Gray8 frame read directly: the common case, without the per-pixel format dispatch of a
/// channel view (the detector reads a few thousand pixels a frame, 60 frames a second).
struct Gray<'a> {
    data: &'a [u8],
    stride: usize,
}

impl Pixels for Gray<'_> {
    #[inline]
    fn at(&self, x: u32, y: u32) -> i32 {
        self.data[y as usize * self.stride + x as usize] as i32
    }
}

struct LaserOff<'a> {
    on: ChannelView<'a>,
    off: ChannelView<'a>,
}

impl Pixels for LaserOff<'_> {
    #[inline]
    fn at(&self, x: u32, y: u32) -> i32 {
        self.on.get(x, y) as i32 - self.off.get(x, y) as i32
    }
}

/// A refined candidate.
struct Found {
    u: f64,
    v: f64,
    sigma_px: f64,
    sample: usize,
    /// A spot below `min_peak_dn`: its peak over the smoothed background's noise.
    dim_snr: Option<f64>,
}

impl Detector {
    /// Precomputes every beam's search line for the rig.
    pub fn new(rig: &Rig) -> Self {
        let cam = &rig.camera;
        let h = rig.detect.band_px as i32;
        let (w, ht) = (cam.width as i32, cam.height as i32);
        let lines = rig
            .beams
            .iter()
            .map(|beam| {
                let dense = rig.image_line(beam, STEP_PX / 4.0);
                // Resample at STEP_PX of arc length, inside the image.
                let mut samples = Vec::new();
                let mut travelled = f64::INFINITY;
                for win in dense.windows(2) {
                    let (u0, v0, _) = win[0];
                    let (u1, v1, _) = win[1];
                    let seg = (u1 - u0).hypot(v1 - v0);
                    travelled += seg;
                    if travelled >= STEP_PX && cam.contains(u0, v0) && seg > 0.0 {
                        travelled = 0.0;
                        samples.push(LineSample {
                            u: u0 as f32,
                            v: v0 as f32,
                            tu: ((u1 - u0) / seg) as f32,
                            tv: ((v1 - v0) / seg) as f32,
                        });
                    }
                }
                let mut band = Vec::with_capacity(samples.len() * (2 * h as usize + 1));
                for s in &samples {
                    for j in -h..=h {
                        let x = (s.u - j as f32 * s.tv).round() as i32;
                        let y = (s.v + j as f32 * s.tu).round() as i32;
                        band.push((x.clamp(0, w - 1) as u16, y.clamp(0, ht - 1) as u16));
                    }
                }
                BeamLine {
                    id: beam.id,
                    samples,
                    band,
                }
            })
            .collect::<Vec<_>>();
        let box_half = ((rig.detect.max_area_px as f64).sqrt().ceil() as i32 + 2)
            .max(rig.detect.window_px as i32);
        let side = (2 * box_half + 1) as usize;
        // Across the line: a Gaussian of a far spot's width, or wider for a wide band.
        let s = (h as f64 / 2.0).max(1.5);
        let across_weights = (-h..=h)
            .map(|j| {
                (f64::from(ACROSS_WEIGHT_UNIT / 4) * (-(j * j) as f64 / (2.0 * s * s)).exp())
                    .round() as i32
            })
            .collect();
        Self {
            band_width: 2 * h as usize + 1,
            across_weights,
            raw_profile: Vec::new(),
            tracks: vec![None; lines.len()],
            found: Vec::with_capacity(lines.len()),
            profile: Vec::new(),
            prefix: Vec::new(),
            candidates: Vec::new(),
            stack: Vec::new(),
            stamps: vec![0; side * side],
            stamp: 0,
            box_half,
            lines,
            rig: rig.clone(),
        }
    }

    /// The rig it detects for.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Forgets the previous frame's spots (after a jump, or between unrelated images).
    pub fn reset_tracking(&mut self) {
        self.tracks.iter_mut().for_each(|t| *t = None);
    }

    /// Finds the spots in `frame` (minus `laser_off`, a frame with the lasers off, where given).
    /// At most one spot per beam, in rig order.
    pub fn detect(
        &mut self,
        frame: &Frame<'_>,
        laser_off: Option<&Frame<'_>>,
    ) -> Result<&[SpotObservation], RefusalReason> {
        let cam = &self.rig.camera;
        if !frame.fits(cam) || laser_off.is_some_and(|f| !f.fits(cam)) {
            return Err(RefusalReason::FrameSizeMismatch);
        }
        let channel = self.rig.detect.channel;
        match laser_off {
            None if frame.format == PixelFormat::Gray8 => self.detect_in(&Gray {
                data: frame.data,
                stride: frame.stride,
            }),
            None => self.detect_in(&Plain(frame.channel(channel))),
            Some(off) => self.detect_in(&LaserOff {
                on: frame.channel(channel),
                off: off.channel(channel),
            }),
        }
        Ok(&self.found)
    }

    /// Detects and solves one frame.
    pub fn solve(&mut self, frame: &Frame<'_>) -> Result<PlaneSolution, Refusal> {
        self.solve_pair(frame, None)
    }

    /// Detects and solves a laser-on frame against a laser-off frame of the same scene.
    pub fn solve_with_laser_off(
        &mut self,
        on: &Frame<'_>,
        off: &Frame<'_>,
    ) -> Result<PlaneSolution, Refusal> {
        self.solve_pair(on, Some(off))
    }

    /// Of two frames of a camera whose lasers are pulsed, whether `a` is the one with the
    /// lasers on: the spots make the larger difference between them somewhere on the beams'
    /// search bands. `None` when the frames differ in size.
    pub fn laser_on_in_first(&self, a: &Frame<'_>, b: &Frame<'_>) -> Option<bool> {
        let cam = &self.rig.camera;
        if !a.fits(cam) || !b.fits(cam) {
            return None;
        }
        let channel = self.rig.detect.channel;
        let (va, vb) = (a.channel(channel), b.channel(channel));
        let (mut up, mut down) = (i32::MIN, i32::MIN);
        for line in &self.lines {
            for &(x, y) in &line.band {
                let d = va.get(x as u32, y as u32) as i32 - vb.get(x as u32, y as u32) as i32;
                up = up.max(d);
                down = down.max(-d);
            }
        }
        Some(up >= down)
    }

    fn solve_pair(
        &mut self,
        frame: &Frame<'_>,
        off: Option<&Frame<'_>>,
    ) -> Result<PlaneSolution, Refusal> {
        if let Err(reason) = self.detect(frame, off) {
            return Err(Refusal {
                reason,
                laser: None,
                spots: Vec::new(),
            });
        }
        let result = solve(&self.rig, &self.found);
        // An outlier must not be tracked: the next frame searches its whole line again.
        if let Ok(sol) = &result {
            for spot in sol.spots.iter().filter(|s| !s.inlier) {
                if let Some(i) = self.lines.iter().position(|l| l.id == spot.laser) {
                    self.tracks[i] = None;
                }
            }
        }
        result
    }

    fn detect_in<P: Pixels>(&mut self, px: &P) {
        self.found.clear();
        let track_samples = (self.rig.detect.track_radius_px / STEP_PX).ceil() as usize;
        for i in 0..self.lines.len() {
            let n = self.lines[i].samples.len();
            let mut hit = None;
            if let Some(k) = self.tracks[i] {
                let lo = k.saturating_sub(track_samples);
                let hi = (k + track_samples + 1).min(n);
                hit = self.search(i, px, lo, hi);
            }
            if hit.is_none() {
                hit = self.search(i, px, 0, n);
            }
            self.tracks[i] = hit.as_ref().map(|f| f.sample);
            if let Some(f) = hit {
                self.found.push(SpotObservation {
                    laser: self.lines[i].id,
                    u: f.u,
                    v: f.v,
                    sigma_px: f.sigma_px,
                });
            }
        }
    }

    /// Searches samples `lo..hi` of line `i`.
    fn search<P: Pixels>(&mut self, i: usize, px: &P, lo: usize, hi: usize) -> Option<Found> {
        let d = &self.rig.detect;
        let gap = (d.window_px / 2 + 1) as usize;
        let width = d.window_px as usize;
        let line = &self.lines[i];
        let n = line.samples.len();
        if lo >= hi {
            return None;
        }
        // Profile over lo..hi plus the background margins.
        let p0 = lo.saturating_sub(gap + width);
        let p1 = (hi + gap + width).min(n);
        self.profile.clear();
        // Each sample: the band across the line weighted towards its middle, where a spot's
        // light is (a matched filter across the line that still takes spots off it by the
        // calibration's error), then smoothed along the line over a far spot's width.
        let across = &self.across_weights;
        self.raw_profile.clear();
        for k in p0..p1 {
            let band = &line.band[k * self.band_width..(k + 1) * self.band_width];
            let sum: i32 = band
                .iter()
                .zip(across)
                .map(|(&(x, y), &wt)| wt * px.at(x as u32, y as u32))
                .sum();
            self.raw_profile.push(sum);
        }
        let raw = &self.raw_profile;
        let last = raw.len().saturating_sub(1);
        self.profile.clear();
        for k in 0..raw.len() {
            let (a, b) = (raw[k.saturating_sub(1)], raw[(k + 1).min(last)]);
            self.profile.push((a + 2 * raw[k] + b) / ACROSS_WEIGHT_UNIT);
        }
        self.prefix.clear();
        self.prefix.push(0);
        let mut acc = 0i64;
        for &p in &self.profile {
            acc += p as i64;
            self.prefix.push(acc);
        }
        let len = self.profile.len();
        let window_sum = |a: usize, b: usize| self.prefix[b] - self.prefix[a];
        let contrast = |j: usize| -> i32 {
            // Mean of the profile gap..gap+width samples before and after j.
            let (mut s, mut c) = (0i64, 0i64);
            if j > gap {
                let a = j.saturating_sub(gap + width);
                let b = j - gap;
                s += window_sum(a, b);
                c += (b - a) as i64;
            }
            if j + gap < len {
                let a = j + gap;
                let b = (j + gap + width).min(len);
                s += window_sum(a, b);
                c += (b - a) as i64;
            }
            if c == 0 {
                return 0;
            }
            self.profile[j] - (s / c) as i32
        };
        self.candidates.clear();
        let min_peak = d.min_peak_dn as i32;
        let nms = gap.max(2);
        for j in (lo - p0)..(hi - p0) {
            let pj = self.profile[j];
            // Local maximum of the raw profile over ±nms (first of equal values wins).
            let a = j.saturating_sub(nms);
            let b = (j + nms + 1).min(len);
            let is_max = (a..b)
                .all(|m| m == j || (self.profile[m] < pj || (self.profile[m] == pj && m > j)));
            if !is_max {
                continue;
            }
            let c = contrast(j);
            if c >= min_peak {
                self.candidates.push((j + p0, c));
            }
        }
        self.candidates
            .sort_unstable_by_key(|c| std::cmp::Reverse(c.1));
        self.candidates.truncate(d.max_candidates as usize);
        let candidates = std::mem::take(&mut self.candidates);
        // The first candidate bright enough by `min_peak_dn` is the spot; failing that, of the
        // dimmer ones that pass by `min_peak_sigma`, the one standing highest above its noise.
        let mut result: Option<Found> = None;
        for &(k, _) in &candidates {
            if let Some(f) = self.refine(i, px, k) {
                if f.dim_snr.is_none() {
                    result = Some(f);
                    break;
                }
                if result.as_ref().is_none_or(|r| r.dim_snr < f.dim_snr) {
                    result = Some(f);
                }
            }
        }
        self.candidates = candidates;
        result
    }

    /// Refines the candidate at sample `k` of line `i`; `None` if it is no spot of this beam.
    fn refine<P: Pixels>(&mut self, i: usize, px: &P, k: usize) -> Option<Found> {
        let d = self.rig.detect.clone();
        let (w, h) = (self.rig.camera.width as i32, self.rig.camera.height as i32);
        let line = &self.lines[i];
        let n = line.samples.len();
        // Brightest band pixel around the candidate, lightly smoothed: laser speckle breaks a
        // spot into grains, and one bright grain is no measure of the spot.
        let (mut bx, mut by, mut peak, mut raw_peak) = (0i32, 0i32, f64::MIN, i32::MIN);
        for kk in k.saturating_sub(2)..(k + 3).min(n) {
            for &(x, y) in &line.band[kk * self.band_width..(kk + 1) * self.band_width] {
                let v = smoothed(px, x as i32, y as i32, w, h);
                if v > peak {
                    (bx, by, peak) = (x as i32, y as i32, v);
                }
                raw_peak = raw_peak.max(px.at(x as u32, y as u32));
            }
        }
        // The window grows with the spot: its border must be background, not the spot's tails
        // (a near, saturated spot spans many pixels). Size from the area above half the peak
        // over the border's minimum, until it settles.
        let min_half = (d.window_px / 2) as i32;
        let mut half = min_half;
        for _ in 0..4 {
            let ring = ring_background(px, bx, by, half, w, h)?;
            // (On a bright textured surface the border's minimum lies far below a dim spot's
            // background: then from its mean.)
            let (area, _) = self
                .area(px, bx, by, (ring.min + peak) / 2.0)
                .or_else(|| self.area(px, bx, by, (ring.mean + peak) / 2.0))?;
            let sigma = (area as f64 / HALF_MAX_AREA_PER_SIGMA2 - SMOOTHING_VAR)
                .max(0.25)
                .sqrt();
            let want = ((3.5 * sigma).ceil() as i32).clamp(min_half, MAX_WINDOW_HALF);
            if want <= half {
                break;
            }
            half = want;
        }
        let ring = ring_background(px, bx, by, half, w, h)?;
        let (x0, x1, y0, y1) = (bx - half, bx + half, by - half, by + half);
        let noise = ring.noise.max(0.5);
        let amplitude = peak - ring.mean;
        // Bright enough: the brightest pixel `min_peak_dn` above the background, or the
        // smoothed peak `min_peak_sigma` times the noise of the smoothed border (a dim far spot
        // on a quiet or finely textured surface).
        let mut dim_snr = None;
        if f64::from(raw_peak) - ring.mean < d.min_peak_dn as f64 {
            let smooth = ring_background(&Smoothed { px, w, h }, bx, by, half, w, h)?;
            let noise_s = (smooth.noise / 16.0).max(MIN_SMOOTHED_NOISE);
            dim_snr = Some(amplitude / noise_s);
            if amplitude < d.min_peak_sigma * noise_s {
                return None;
            }
        }
        // Area above half the peak, 4-connected on the smoothed image (speckle grains do not
        // split it), bounded; the pixels of it that are themselves above half the peak must be
        // more than a hot pixel's one.
        let (blob, lit) = self.area(px, bx, by, ring.mean + amplitude / 2.0)?;
        if lit < d.min_area_px as usize || blob > d.max_area_px as usize {
            return None;
        }
        let line = &self.lines[i];
        // Thresholded centroid over the background plane: the threshold contour is symmetric
        // about a symmetric spot, so cutting there keeps the centre unbiased, and noise far
        // from the spot gets no weight.
        let cut = (3.0 * noise).max(0.2 * amplitude);
        let weight =
            |x: i32, y: i32| px.at(x as u32, y as u32) as f64 - ring.at(x - bx, y - by) - cut;
        let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let wv = weight(x, y);
                if wv > 0.0 {
                    sw += wv;
                    sx += wv * x as f64;
                    sy += wv * y as f64;
                }
            }
        }
        if sw <= 0.0 {
            return None;
        }
        let (mut cu, mut cv) = (sx / sw, sy / sw);
        // Nearest line sample and the centre's distance across the line.
        let near = |cu: f64, cv: f64| {
            let lo = k.saturating_sub(3 * half as usize + 3);
            let hi = (k + 3 * half as usize + 4).min(n);
            (lo..hi)
                .map(|m| {
                    let sm = &line.samples[m];
                    (m, (cu - sm.u as f64).powi(2) + (cv - sm.v as f64).powi(2))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(m, _)| m)
                .unwrap_or(k)
        };
        let mut m = near(cu, cv);
        let tangent = |m: usize| (line.samples[m].tu as f64, line.samples[m].tv as f64);
        let (mut tu, mut tv) = tangent(m);
        // Centroid variance along the line: Σ a²·(σ_n² + g·S)/W², a = (x − x̂)·t, S the pixel's
        // signal over the background (shot noise, g the camera's variance per count).
        let (mut var_along, mut var_shot) = (0.0, 0.0);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let wv = weight(x, y);
                if wv > 0.0 {
                    let a = (x as f64 - cu) * tu + (y as f64 - cv) * tv;
                    var_along += a * a;
                    var_shot += a * a * (wv + cut);
                }
            }
        }
        // Correlated background (texture) moves the centroid more than white noise of the same
        // variance: inflate the variance by the AR(1) factor (1 + ρ)/(1 − ρ) of the border's
        // neighbour correlation (checked against rendered scenes in benches/laser_accuracy.rs).
        let texture = ring.texture_factor();
        let background_var = (noise * texture).powi(2) * var_along;
        let mut sigma = (background_var + d.shot_noise_gain * var_shot).sqrt() / sw;
        if d.refine == Refine::Gaussian {
            let start = (cu, cv, amplitude, blob);
            if let Some((gu, gv, gs)) =
                gaussian_fit(px, &ring, (bx, by, half), start, noise, (tu, tv))
            {
                (cu, cv, sigma) = (gu, gv, gs);
                m = near(cu, cv);
                (tu, tv) = tangent(m);
            }
        }
        let sm = &line.samples[m];
        let across = -(cu - sm.u as f64) * tv + (cv - sm.v as f64) * tu;
        // A dim spot must lie closer to its line: the background's own bumps lie anywhere in
        // the band.
        let max_offset = if dim_snr.is_some() {
            d.max_line_offset_px / 2.0
        } else {
            d.max_line_offset_px
        };
        if across.abs() > max_offset {
            return None;
        }
        Some(Found {
            u: cu,
            v: cv,
            sigma_px: sigma,
            sample: m,
            dim_snr,
        })
    }

    /// The blob at `(x, y)`: its 4-connected pixels whose smoothed value is at or above
    /// `level`, and how many of them are at or above it themselves; `None` when the blob is
    /// larger than `max_area_px` or the search box.
    fn area<P: Pixels>(&mut self, px: &P, x: i32, y: i32, level: f64) -> Option<(usize, usize)> {
        let max_area = self.rig.detect.max_area_px as usize;
        let (w, h) = (self.rig.camera.width as i32, self.rig.camera.height as i32);
        let r = self.box_half;
        let side = 2 * r + 1;
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.stamps.iter_mut().for_each(|s| *s = 0);
            self.stamp = 1;
        }
        let stamp = self.stamp;
        self.stack.clear();
        self.stack.push((x, y));
        self.stamps[(r * side + r) as usize] = stamp;
        let (mut count, mut lit) = (0usize, 0usize);
        while let Some((cx, cy)) = self.stack.pop() {
            count += 1;
            if count > max_area {
                return None;
            }
            lit += usize::from(px.at(cx as u32, cy as u32) as f64 >= level);
            for (nx, ny) in [(cx + 1, cy), (cx - 1, cy), (cx, cy + 1), (cx, cy - 1)] {
                let (lx, ly) = (nx - x + r, ny - y + r);
                if lx < 0 || ly < 0 || lx >= side || ly >= side {
                    // Touches the search box: larger than anything a spot can be.
                    if smoothed(px, nx.clamp(0, w - 1), ny.clamp(0, h - 1), w, h) >= level {
                        return None;
                    }
                    continue;
                }
                if nx < 0 || ny < 0 || nx >= w || ny >= h {
                    continue;
                }
                let idx = (ly * side + lx) as usize;
                if self.stamps[idx] != stamp && smoothed(px, nx, ny, w, h) >= level {
                    self.stamps[idx] = stamp;
                    self.stack.push((nx, ny));
                }
            }
        }
        Some((count, lit))
    }
}

/// Variance of the smoothing kernel of [`smoothed`] along each axis, pixels².
const SMOOTHING_VAR: f64 = 0.5;
/// Floor of the smoothed border's noise σ (counts) in the `min_peak_sigma` test: the 8-bit
/// rounding of a flat background.
const MIN_SMOOTHED_NOISE: f64 = 0.5;

/// The pixels smoothed by [`smoothed`], times 16 (exact in integers).
struct Smoothed<'a, P> {
    px: &'a P,
    w: i32,
    h: i32,
}

impl<P: Pixels> Pixels for Smoothed<'_, P> {
    #[inline]
    fn at(&self, x: u32, y: u32) -> i32 {
        (smoothed(self.px, x as i32, y as i32, self.w, self.h) * 16.0) as i32
    }
}

/// The pixel at `(x, y)` smoothed by the 3×3 kernel `[1 2 1]ᵀ[1 2 1]/16` (edges clamped).
#[inline]
pub(super) fn smoothed<P: Pixels>(px: &P, x: i32, y: i32, w: i32, h: i32) -> f64 {
    let (xl, xr) = ((x - 1).max(0) as u32, (x + 1).min(w - 1) as u32);
    let (yt, yb) = ((y - 1).max(0) as u32, (y + 1).min(h - 1) as u32);
    let (xc, yc) = (x as u32, y as u32);
    let row = |y: u32| px.at(xl, y) + 2 * px.at(xc, y) + px.at(xr, y);
    f64::from(row(yt) + 2 * row(yc) + row(yb)) / 16.0
}

/// Gauss–Newton fit of `B + A·exp(−|p − c|²/(2s²))` over the background plane to the
/// unsaturated pixels of the window, started from the centroid. Returns the centre and its 1σ
/// along `t`, or `None` when it does not settle near the centroid.
fn gaussian_fit<P: Pixels>(
    px: &P,
    ring: &Ring,
    (bx, by, half): (i32, i32, i32),
    (cu, cv, amplitude, area): (f64, f64, f64, usize),
    noise: f64,
    (tu, tv): (f64, f64),
) -> Option<(f64, f64, f64)> {
    let s0 = (area as f64 / HALF_MAX_AREA_PER_SIGMA2)
        .sqrt()
        .clamp(0.5, 8.0);
    let mut p = SVector::<f64, 5>::new(0.0, amplitude, cu, cv, s0);
    let mut jtj = SMatrix::<f64, 5, 5>::zeros();
    for _ in 0..8 {
        jtj = SMatrix::zeros();
        let mut jtr = SVector::<f64, 5>::zeros();
        let (b, a, u, v, s) = (p[0], p[1], p[2], p[3], p[4]);
        let inv2s2 = 1.0 / (2.0 * s * s);
        let mut used = 0;
        for y in (by - half)..=(by + half) {
            for x in (bx - half)..=(bx + half) {
                let raw = px.at(x as u32, y as u32);
                if raw >= 255 {
                    continue; // saturated: the model does not hold there
                }
                let val = raw as f64 - ring.at(x - bx, y - by);
                let (dx, dy) = (x as f64 - u, y as f64 - v);
                let r2 = dx * dx + dy * dy;
                let e = (-r2 * inv2s2).exp();
                let res = val - (b + a * e);
                let j = SVector::<f64, 5>::new(
                    1.0,
                    e,
                    a * e * dx / (s * s),
                    a * e * dy / (s * s),
                    a * e * r2 / (s * s * s),
                );
                jtj += j * j.transpose();
                jtr += j * res;
                used += 1;
            }
        }
        if used < 8 {
            return None;
        }
        let step = jtj.cholesky()?.solve(&jtr);
        p += step;
        if !p.iter().all(|v| v.is_finite()) || p[4] < 0.3 || p[4] > 12.0 || p[1] <= 0.0 {
            return None;
        }
        if step[2].abs() < 1e-4 && step[3].abs() < 1e-4 {
            break;
        }
    }
    if (p[2] - cu).hypot(p[3] - cv) > 1.5 {
        return None;
    }
    let texture = ring.texture_factor();
    let cov = jtj.try_inverse()? * (noise * noise * texture * texture);
    let var = tu * tu * cov[(2, 2)] + 2.0 * tu * tv * cov[(2, 3)] + tv * tv * cov[(3, 3)];
    Some((p[2], p[3], var.max(0.0).sqrt()))
}

/// Area above half maximum of a Gaussian of σ = 1: 2π·ln 2.
const HALF_MAX_AREA_PER_SIGMA2: f64 = 2.0 * std::f64::consts::PI * std::f64::consts::LN_2;
/// Largest half-side of the refinement window, pixels.
const MAX_WINDOW_HALF: i32 = 15;

/// The background around a spot: a plane fitted to the border of its window.
pub(super) struct Ring {
    pub(super) min: f64,
    pub(super) mean: f64,
    /// Slopes per pixel from the window centre.
    gx: f64,
    gy: f64,
    /// Standard deviation of the border about the plane.
    pub(super) noise: f64,
    /// Correlation of neighbouring border pixels about the plane (texture), 0..=0.9.
    rho: f64,
}

impl Ring {
    /// σ multiplier for spatially correlated background.
    pub(super) fn texture_factor(&self) -> f64 {
        ((1.0 + self.rho) / (1.0 - self.rho)).sqrt()
    }

    #[inline]
    pub(super) fn at(&self, dx: i32, dy: i32) -> f64 {
        self.mean + self.gx * dx as f64 + self.gy * dy as f64
    }
}

/// Fits the background plane to the border of the `(2·half+1)²` window at `(bx, by)`; `None`
/// when the window leaves the image.
pub(super) fn ring_background<P: Pixels>(
    px: &P,
    bx: i32,
    by: i32,
    half: i32,
    w: i32,
    h: i32,
) -> Option<Ring> {
    if bx - half < 0 || by - half < 0 || bx + half >= w || by + half >= h {
        return None;
    }
    let mut ring = Ring {
        min: f64::INFINITY,
        mean: 0.0,
        gx: 0.0,
        gy: 0.0,
        noise: 0.0,
        rho: 0.0,
    };
    // The border is symmetric about the centre, so mean and the two slopes decouple.
    let (mut s, mut sx, mut sy, mut sxx, mut syy, mut s2, mut c) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let mut visit = |dx: i32, dy: i32| {
        let v = px.at((bx + dx) as u32, (by + dy) as u32) as f64;
        ring.min = ring.min.min(v);
        s += v;
        s2 += v * v;
        sx += v * dx as f64;
        sy += v * dy as f64;
        sxx += (dx * dx) as f64;
        syy += (dy * dy) as f64;
        c += 1.0;
    };
    for d in -half..=half {
        visit(d, -half);
        visit(d, half);
    }
    for d in (-half + 1)..half {
        visit(-half, d);
        visit(half, d);
    }
    ring.mean = s / c;
    ring.gx = sx / sxx;
    ring.gy = sy / syy;
    // Residual variance about the plane: total minus what the slopes explain.
    let var = s2 / c - ring.mean * ring.mean - (ring.gx * sx + ring.gy * sy) / c;
    ring.noise = var.max(0.0).sqrt();
    // Lag-1 correlation of the residuals along the border: texture is correlated noise.
    let r = |dx: i32, dy: i32| px.at((bx + dx) as u32, (by + dy) as u32) as f64 - ring.at(dx, dy);
    let (mut prod, mut pairs) = (0.0, 0.0);
    for d in -half..half {
        prod += r(d, -half) * r(d + 1, -half) + r(d, half) * r(d + 1, half);
        prod += r(-half, d) * r(-half, d + 1) + r(half, d) * r(half, d + 1);
        pairs += 4.0;
    }
    if var > 0.0 {
        ring.rho = (prod / pairs / var).clamp(0.0, 0.9);
    }
    Some(ring)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laser::synth::{erf, render_pair, PlanePose, SceneSettings, TrueSpot};

    use crate::laser::examples::rig5;

    /// The rendered spot's peak pixel over the background, counts.
    fn peak(t: &TrueSpot) -> f64 {
        let k = 1.0 / (std::f64::consts::SQRT_2 * t.sigma_px);
        let w = |c: f64| {
            let i = c.round();
            0.5 * (erf((i + 0.5 - c) * k) - erf((i - 0.5 - c) * k))
        };
        t.flux * w(t.u) * w(t.v)
    }

    /// A dim laser at 7 m on a bright, finely textured surface: each spot peaks 12-19 counts
    /// over a background of 100 ± 8 (3-5σ of it), under the fixed `min_peak_dn` of 20 that
    /// alone used to decide. The smoothed peak's σ test finds spots the fixed threshold loses
    /// (about a third more, at the range limit), and no background bump on a line.
    #[test]
    fn dim_far_spots_on_a_bright_textured_surface_are_found() {
        let rig = rig5();
        let dim = SceneSettings {
            spot_flux_at_1m: 10_000.0,
            background: 100.0,
            fine_texture: 8.0,
            ..SceneSettings::default()
        };
        // Only the fixed threshold: the σ test out of reach.
        let mut fixed_rig = rig.clone();
        fixed_rig.detect.min_peak_sigma = 100.0;
        let mut detector = Detector::new(&rig);
        let mut fixed = Detector::new(&fixed_rig);
        let (mut spots, mut found, mut found_fixed, mut wrong) = (0, 0, 0, 0);
        let poses = [
            (0.0, 0.0),
            (10.0, -8.0),
            (-15.0, 5.0),
            (5.0, 20.0),
            (-20.0, -12.0),
            (18.0, 10.0),
            (-5.0, -25.0),
            (25.0, 2.0),
        ];
        for (i, &(tx, ty)) in poses.iter().enumerate() {
            let pose = PlanePose {
                distance_mm: 7000.0,
                theta_x_deg: tx,
                theta_y_deg: ty,
            };
            let (scene, _) = render_pair(&rig, &pose, &dim, 60 + i as u64);
            detector.reset_tracking();
            fixed.reset_tracking();
            let got = detector
                .detect(&scene.image.as_frame(), None)
                .unwrap()
                .to_vec();
            let old = fixed
                .detect(&scene.image.as_frame(), None)
                .unwrap()
                .to_vec();
            let hit = |list: &[SpotObservation], t: &TrueSpot| {
                list.iter()
                    .any(|s| s.laser == t.laser && (s.u - t.u).hypot(s.v - t.v) <= 1.5)
            };
            for t in &scene.spots {
                let p = peak(t);
                assert!((12.0..19.0).contains(&p), "{t:?}: peak {p:.1}");
                spots += 1;
                found += usize::from(hit(&got, t));
                found_fixed += usize::from(hit(&old, t));
            }
            wrong += got
                .iter()
                .filter(|s| {
                    scene
                        .spots
                        .iter()
                        .all(|t| (s.u - t.u).hypot(s.v - t.v) > 3.0)
                })
                .count();
        }
        assert_eq!(spots, 40);
        assert!(found >= 20, "{found} of 40 found");
        assert!(
            found >= found_fixed + 5,
            "{found} of 40 found, {found_fixed} by the fixed threshold alone"
        );
        assert_eq!(wrong, 0);
    }

    /// A speckled spot is grains, one of them much brighter than the rest: still one spot
    /// (its area is taken on the lightly smoothed image), not a hot pixel.
    #[test]
    fn a_speckled_spot_is_not_a_hot_pixel() {
        let rig = rig5();
        let speckled = SceneSettings {
            speckle_contrast: 1.0,
            ..SceneSettings::default()
        };
        let mut detector = Detector::new(&rig);
        let mut found = 0;
        for (i, d) in [2000.0, 3500.0, 5000.0, 6500.0].into_iter().enumerate() {
            let pose = PlanePose {
                distance_mm: d,
                theta_x_deg: 8.0,
                theta_y_deg: -12.0,
            };
            let (scene, _) = render_pair(&rig, &pose, &speckled, 80 + i as u64);
            detector.reset_tracking();
            let got = detector.detect(&scene.image.as_frame(), None).unwrap();
            found += scene
                .spots
                .iter()
                .filter(|t| {
                    got.iter()
                        .any(|s| s.laser == t.laser && (s.u - t.u).hypot(s.v - t.v) <= 1.5)
                })
                .count();
        }
        assert_eq!(found, 20);
    }
}
