//! What an observing camera (one without lasers, [`super::view`]) sees: every bright, compact
//! spot in its frame, sub-pixel, with the 1σ of its centre. It has no beam lines to search
//! along, so the whole frame is searched. Pure: no I/O.
//!
//! The search works on cells of 2×2 pixels (a quarter of the work; a spot spans several).
//! Each cell's score is the mean of its 3×3 cells' pixels over the mean of the annulus around
//! them (6×6 pixels against the ring between 10×10 and 18×18; box sums on an integral image):
//! a spot stands out of its own surroundings, whatever the illumination and the smooth
//! texture. The frame's scatter of
//! that score (1.4826·MAD over a sparse grid: texture and noise, not the few spots) sets the
//! threshold, `min_peak_sigma` of it (the rig's `[detect]`). Local maxima of the score above it
//! are refined as the detector refines a spot on its line: the background a plane fitted to the
//! window's border, size from the area above half the peak (`min_area_px`..`max_area_px`),
//! centre from the thresholded intensity-weighted centroid, and its 1σ from the border's noise
//! and its spatial correlation, or from the spot's own asymmetry when that is larger (laser
//! speckle: the border cannot see it). A blob whose centre's 1σ exceeds half
//! `max_line_offset_px` is no spot (the edge of a lamp, a glint, a stain). A laser-off frame, when the lasers are pulsed, is subtracted
//! first: then only what the lasers lit stands out.

use super::detect::{ring_background, smoothed, Pixels};
use super::frame::Frame;
use super::rig::Rig;
use super::view::{SeenSpot, ViewRefusal};

/// Most spots reported per frame (the brightest).
pub const MAX_SEEN_SPOTS: usize = 16;
/// Half-sides of the score's inner box and of its annulus, in cells of 2×2 pixels: 6×6
/// pixels over the annulus between 10×10 and 18×18.
const INNER: usize = 1;
const ANNULUS_IN: usize = 2;
const ANNULUS_OUT: usize = 4;
/// Grid step of the score's scatter estimate, cells.
const GRID: usize = 3;
/// A score is never below this, counts (a frame of one flat level has no scatter).
const MIN_SCORE: f64 = 2.0;
/// Largest half-side of the refinement window, pixels.
const MAX_HALF: i32 = 15;
/// A dim spot stands this many σ more above its background than on a beam's line.
const LOOK_ELSEWHERE_SIGMA: f64 = 2.0;
/// Two spots closer than this are one, pixels.
const SAME_SPOT_PX: f64 = 3.0;

/// The frame's values the search reads (one channel, or laser-on minus laser-off).
struct Values<'a> {
    data: &'a [i32],
    width: usize,
}

impl Pixels for Values<'_> {
    #[inline]
    fn at(&self, x: u32, y: u32) -> i32 {
        self.data[y as usize * self.width + x as usize]
    }
}

/// The values smoothed by the 3×3 kernel, in sixteenths of a count.
struct Smoothed<'a, 'b> {
    px: &'a Values<'b>,
}

impl Pixels for Smoothed<'_, '_> {
    #[inline]
    fn at(&self, x: u32, y: u32) -> i32 {
        let (w, h) = (
            self.px.width as i32,
            (self.px.data.len() / self.px.width) as i32,
        );
        (smoothed(self.px, x as i32, y as i32, w, h) * 16.0) as i32
    }
}

/// Finds the spots in an observing camera's frames; keeps its buffers from frame to frame.
#[derive(Debug, Clone)]
pub struct Sighter {
    rig: Rig,
    values: Vec<i32>,
    integral: Vec<i64>,
    scores: Vec<f32>,
    grid: Vec<f32>,
}

impl Sighter {
    /// A sighter for frames of `rig`'s camera (its beams, if any, are not used).
    pub fn new(rig: &Rig) -> Self {
        Self {
            rig: rig.clone(),
            values: Vec::new(),
            integral: Vec::new(),
            scores: Vec::new(),
            grid: Vec::new(),
        }
    }

    /// Of two frames of a camera watching pulsed lasers, whether `a` is the one with the
    /// lasers on: the spots make the larger difference between them somewhere in the frame
    /// (on every other row and column: a spot spans several). `None` when the frames are
    /// not the rig's size.
    pub fn laser_on_in_first(&self, a: &Frame<'_>, b: &Frame<'_>) -> Option<bool> {
        let cam = &self.rig.camera;
        if !a.fits(cam) || !b.fits(cam) {
            return None;
        }
        let channel = self.rig.detect.channel;
        let (va, vb) = (a.channel(channel), b.channel(channel));
        let (mut up, mut down) = (i32::MIN, i32::MIN);
        for y in (0..cam.height).step_by(2) {
            for x in (0..cam.width).step_by(2) {
                let d = i32::from(va.get(x, y)) - i32::from(vb.get(x, y));
                up = up.max(d);
                down = down.max(-d);
            }
        }
        Some(up >= down)
    }

    /// The spots of `frame`, the brightest first, with `laser_off` (a frame of the same scene
    /// with the lasers off) subtracted when given.
    pub fn sight(
        &mut self,
        frame: &Frame<'_>,
        laser_off: Option<&Frame<'_>>,
    ) -> Result<Vec<SeenSpot>, ViewRefusal> {
        let cam = &self.rig.camera;
        if !frame.fits(cam) || laser_off.is_some_and(|f| !f.fits(cam)) {
            return Err(ViewRefusal::FrameSizeMismatch);
        }
        let (w, h) = (cam.width as usize, cam.height as usize);
        self.fill(frame, laser_off, w, h);
        self.score(w, h);
        Ok(self.peaks(w, h))
    }

    /// The frame's values, row by row: its channel, or laser-on minus laser-off (8-bit gray
    /// frames read straight from their rows).
    fn fill(&mut self, frame: &Frame<'_>, off: Option<&Frame<'_>>, w: usize, h: usize) {
        self.values.clear();
        self.values.reserve(w * h);
        let gray = |f: &Frame<'_>| f.format == super::PixelFormat::Gray8;
        fn row<'a>(f: &Frame<'a>, y: usize, w: usize) -> &'a [u8] {
            &f.data[y * f.stride..y * f.stride + w]
        }
        match off {
            Some(off) if gray(frame) && gray(off) => {
                for y in 0..h {
                    let (a, b) = (row(frame, y, w), row(off, y, w));
                    self.values
                        .extend(a.iter().zip(b).map(|(&a, &b)| i32::from(a) - i32::from(b)));
                }
            }
            None if gray(frame) => {
                for y in 0..h {
                    self.values
                        .extend(row(frame, y, w).iter().map(|&a| i32::from(a)));
                }
            }
            _ => {
                let channel = self.rig.detect.channel;
                let on = frame.channel(channel);
                let off = off.map(|f| f.channel(channel));
                for y in 0..h as u32 {
                    for x in 0..w as u32 {
                        let b = off.as_ref().map_or(0, |o| i32::from(o.get(x, y)));
                        self.values.push(i32::from(on.get(x, y)) - b);
                    }
                }
            }
        }
    }

    /// The score of every cell of 2×2 pixels (0 within the annulus of the border), from an
    /// integral image of the cells' sums.
    fn score(&mut self, w: usize, h: usize) {
        let (bw, bh) = (w / 2, h / 2);
        let stride = bw + 1;
        self.integral.clear();
        self.integral.resize(stride * (bh + 1), 0);
        for by in 0..bh {
            let (r0, r1) = (&self.values[2 * by * w..], &self.values[(2 * by + 1) * w..]);
            let mut run = 0i64;
            for bx in 0..bw {
                let x = 2 * bx;
                run += i64::from(r0[x] + r0[x + 1] + r1[x] + r1[x + 1]);
                self.integral[(by + 1) * stride + bx + 1] =
                    self.integral[by * stride + bx + 1] + run;
            }
        }
        let ii = &self.integral;
        let boxed = |x: usize, y: usize, r: usize| {
            let (x0, y0, x1, y1) = (x - r, y - r, x + r + 1, y + r + 1);
            ii[y1 * stride + x1] - ii[y0 * stride + x1] - ii[y1 * stride + x0]
                + ii[y0 * stride + x0]
        };
        // Per pixel: a cell sums 4.
        let inner_n = (4 * (2 * INNER + 1) * (2 * INNER + 1)) as f32;
        let annulus_n = (4 * ((2 * ANNULUS_OUT + 1).pow(2) - (2 * ANNULUS_IN + 1).pow(2))) as f32;
        self.scores.clear();
        self.scores.resize(bw * bh, 0.0);
        let m = ANNULUS_OUT;
        if bw <= 2 * m || bh <= 2 * m {
            return;
        }
        for y in m..bh - m {
            for x in m..bw - m {
                let inner = boxed(x, y, INNER) as f32 / inner_n;
                let outer = boxed(x, y, ANNULUS_OUT);
                let annulus = (outer - boxed(x, y, ANNULUS_IN)) as f32 / annulus_n;
                self.scores[y * bw + x] = inner - annulus;
            }
        }
    }

    /// The refined local maxima of the score above the frame's threshold.
    fn peaks(&mut self, w: usize, h: usize) -> Vec<SeenSpot> {
        let (bw, bh) = (w / 2, h / 2);
        let m = ANNULUS_OUT;
        if bw <= 2 * m + 2 || bh <= 2 * m + 2 {
            return Vec::new();
        }
        // The score's scatter over a sparse grid: median and MAD.
        self.grid.clear();
        for y in (m..bh - m).step_by(GRID) {
            for x in (m..bw - m).step_by(GRID) {
                self.grid.push(self.scores[y * bw + x]);
            }
        }
        let median = median_of(&mut self.grid);
        for g in &mut self.grid {
            *g = (*g - median).abs();
        }
        let sigma = 1.4826 * f64::from(median_of(&mut self.grid));
        let d = &self.rig.detect;
        let threshold = (f64::from(median) + d.min_peak_sigma * sigma).max(MIN_SCORE) as f32;
        let mut candidates: Vec<(f32, usize, usize)> = Vec::new();
        for y in m + 1..bh - m - 1 {
            for x in m + 1..bw - m - 1 {
                let s = self.scores[y * bw + x];
                if s < threshold {
                    continue;
                }
                // A local maximum of its 3×3 cells (ties go to the first in raster order).
                let mut top = true;
                'n: for yy in y - 1..=y + 1 {
                    for xx in x - 1..=x + 1 {
                        let o = self.scores[yy * bw + xx];
                        let earlier = (yy, xx) < (y, x);
                        if o > s || (earlier && o == s) {
                            top = false;
                            break 'n;
                        }
                    }
                }
                if top {
                    candidates.push((s, x, y));
                }
            }
        }
        candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
        candidates.truncate(4 * MAX_SEEN_SPOTS);
        let values = Values {
            data: &self.values,
            width: w,
        };
        let mut spots: Vec<SeenSpot> = Vec::new();
        for &(_, x, y) in &candidates {
            // The cell's pixels and their neighbours.
            let (px, py) = (2 * x as i32, 2 * y as i32);
            let Some(spot) = refine(&self.rig, &values, (px, py), w as i32, h as i32) else {
                continue;
            };
            if spots
                .iter()
                .any(|s| (s.u - spot.u).hypot(s.v - spot.v) < SAME_SPOT_PX)
            {
                continue;
            }
            spots.push(spot);
            if spots.len() == MAX_SEEN_SPOTS {
                break;
            }
        }
        spots.sort_by(|a, b| b.peak.total_cmp(&a.peak));
        spots
    }
}

/// The spot around `(x, y)`, as the detector refines one (see the module's description).
fn refine(rig: &Rig, px: &Values<'_>, (x, y): (i32, i32), w: i32, h: i32) -> Option<SeenSpot> {
    let d = &rig.detect;
    // The brightest smoothed pixel of the cell at (x, y) and its neighbours.
    let (mut bx, mut by, mut peak) = (x, y, f64::MIN);
    for yy in (y - 1).max(0)..=(y + 2).min(h - 1) {
        for xx in (x - 1).max(0)..=(x + 2).min(w - 1) {
            let v = smoothed(px, xx, yy, w, h);
            if v > peak {
                (bx, by, peak) = (xx, yy, v);
            }
        }
    }
    // The window grows until its border is background.
    let mut half = (d.window_px / 2) as i32;
    for _ in 0..4 {
        let ring = ring_background(px, bx, by, half, w, h)?;
        let level = (ring.mean + peak) / 2.0;
        let area = count_above(px, bx, by, half, level, true);
        let sigma = (area as f64 / (2.0 * std::f64::consts::PI * 2f64.ln()) - 0.5)
            .max(0.25)
            .sqrt();
        let want = ((3.5 * sigma).ceil() as i32).clamp(half, MAX_HALF);
        if want <= half {
            break;
        }
        half = want;
    }
    let ring = ring_background(px, bx, by, half, w, h)?;
    let noise = ring.noise.max(0.5);
    let amplitude = peak - ring.mean;
    if amplitude <= 0.0 {
        return None;
    }
    // Bright enough: the brightest pixel `min_peak_dn` over the background, or the smoothed
    // peak far above the smoothed border's noise. The whole frame is searched, some 10⁴ times
    // the pixels of a beam's band, so a dim spot must stand `LOOK_ELSEWHERE_SIGMA` higher than
    // the detector asks on a line.
    let raw_peak = (by - 1..=by + 1)
        .flat_map(|yy| (bx - 1..=bx + 1).map(move |xx| (xx, yy)))
        .map(|(xx, yy)| px.at(xx as u32, yy as u32))
        .max()
        .unwrap_or(i32::MIN);
    if f64::from(raw_peak) - ring.mean < f64::from(d.min_peak_dn) {
        let smooth = ring_background(&Smoothed { px }, bx, by, half, w, h)?;
        let noise_s = (smooth.noise / 16.0).max(0.5);
        if amplitude < (d.min_peak_sigma + LOOK_ELSEWHERE_SIGMA) * noise_s {
            return None;
        }
    }
    let lit = count_above(px, bx, by, half, ring.mean + amplitude / 2.0, false);
    let blob = count_above(px, bx, by, half, ring.mean + amplitude / 2.0, true);
    if lit < d.min_area_px as usize || blob > d.max_area_px as usize {
        return None;
    }
    // A blob that fills its window to the border is not a spot (an edge, a lamp).
    if blob as f64 > 0.5 * f64::from((2 * half + 1) * (2 * half + 1)) {
        return None;
    }
    let cut = (3.0 * noise).max(0.2 * amplitude);
    let weight =
        |xx: i32, yy: i32| px.at(xx as u32, yy as u32) as f64 - ring.at(xx - bx, yy - by) - cut;
    let (mut sw, mut sx, mut sy, mut weighted) = (0.0, 0.0, 0.0, 0usize);
    for yy in by - half..=by + half {
        for xx in bx - half..=bx + half {
            let wv = weight(xx, yy);
            if wv > 0.0 {
                sw += wv;
                sx += wv * xx as f64;
                sy += wv * yy as f64;
                weighted += 1;
            }
        }
    }
    if sw <= 0.0 || weighted < d.min_area_px as usize {
        return None;
    }
    let (cu, cv) = (sx / sw, sy / sw);
    // The centroid's variance, the mean of its two axes': Σ r²/2 · σ_n² (+ shot noise) / W².
    let (mut var_bg, mut var_shot) = (0.0, 0.0);
    for yy in by - half..=by + half {
        for xx in bx - half..=bx + half {
            let wv = weight(xx, yy);
            if wv > 0.0 {
                let r2 = ((xx as f64 - cu).powi(2) + (yy as f64 - cv).powi(2)) / 2.0;
                var_bg += r2;
                var_shot += r2 * (wv + cut);
            }
        }
    }
    let background_var = (noise * ring.texture_factor()).powi(2) * var_bg;
    let model_sigma = (background_var + d.shot_noise_gain * var_shot).sqrt() / sw;
    let sigma_px = model_sigma.max(asymmetry_sigma(
        px,
        &ring,
        (bx, by, half),
        (cu, cv),
        cut,
        sw,
    ));
    // A blob whose centre is this uncertain is no laser spot (the edge of a lamp or a glint,
    // a lit stain): a spot's centre is known to a fraction of a pixel.
    if sigma_px > d.max_line_offset_px / 2.0 {
        return None;
    }
    Some(SeenSpot {
        u: cu,
        v: cv,
        sigma_px,
        peak: amplitude,
    })
}

/// The centroid's 1σ from the spot's own asymmetry: what moves a centroid is the part of the
/// spot that is not symmetric about its centre (laser speckle, texture and noise under it),
/// which the border's noise does not see. Each pixel's deviation is half its difference from
/// the pixel opposite it through the centre (bilinear), `e`; as the difference of two
/// independent samples, the pixel's variance is `2e²`. Summed as the centroid's sandwich
/// variance, `Σ r²/2 · 2e² / W²`, and inflated by the AR(1) factor of the deviations'
/// neighbour correlation (a speckle grain spans pixels). Only pixels that carry weight count.
fn asymmetry_sigma(
    px: &Values<'_>,
    ring: &super::detect::Ring,
    (bx, by, half): (i32, i32, i32),
    (cu, cv): (f64, f64),
    cut: f64,
    sw: f64,
) -> f64 {
    let (w, h) = (px.width as i32, (px.data.len() / px.width) as i32);
    let value = |x: f64, y: f64| -> Option<f64> {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (xi, yi) = (x0 as i32, y0 as i32);
        if xi < 0 || yi < 0 || xi + 1 >= w || yi + 1 >= h {
            return None;
        }
        let at = |dx: i32, dy: i32| {
            let (x, y) = (xi + dx, yi + dy);
            f64::from(px.at(x as u32, y as u32)) - ring.at(x - bx, y - by)
        };
        Some(
            (1.0 - fy) * ((1.0 - fx) * at(0, 0) + fx * at(1, 0))
                + fy * ((1.0 - fx) * at(0, 1) + fx * at(1, 1)),
        )
    };
    let side = (2 * half + 1) as usize;
    let mut dev = vec![f64::NAN; side * side];
    let mut sum = 0.0;
    for yy in by - half..=by + half {
        for xx in bx - half..=bx + half {
            let v = f64::from(px.at(xx as u32, yy as u32)) - ring.at(xx - bx, yy - by);
            if v - cut <= 0.0 {
                continue;
            }
            let Some(opposite) = value(2.0 * cu - xx as f64, 2.0 * cv - yy as f64) else {
                continue;
            };
            let e = (v - opposite) / 2.0;
            dev[((yy - by + half) as usize) * side + (xx - bx + half) as usize] = e;
            let r2 = ((xx as f64 - cu).powi(2) + (yy as f64 - cv).powi(2)) / 2.0;
            sum += r2 * 2.0 * e * e;
        }
    }
    let (mut prod, mut sq) = (0.0, 0.0);
    for y in 0..side {
        for x in 0..side {
            let e = dev[y * side + x];
            if e.is_nan() {
                continue;
            }
            sq += e * e;
            if x + 1 < side && !dev[y * side + x + 1].is_nan() {
                prod += e * dev[y * side + x + 1];
            }
            if y + 1 < side && !dev[(y + 1) * side + x].is_nan() {
                prod += e * dev[(y + 1) * side + x];
            }
        }
    }
    // Two neighbours per pixel in the products.
    let rho = if sq > 0.0 {
        (prod / sq / 2.0).clamp(0.0, 0.9)
    } else {
        0.0
    };
    (sum * (1.0 + rho) / (1.0 - rho)).sqrt() / sw
}

/// Pixels of the window at or above `level`: all of them, or (`smooth`) those whose 3×3
/// smoothed value is.
fn count_above(px: &Values<'_>, bx: i32, by: i32, half: i32, level: f64, smooth: bool) -> usize {
    let (w, h) = (px.width as i32, (px.data.len() / px.width) as i32);
    let mut n = 0;
    for yy in by - half..=by + half {
        for xx in bx - half..=bx + half {
            let v = if smooth {
                smoothed(px, xx, yy, w, h)
            } else {
                f64::from(px.at(xx as u32, yy as u32))
            };
            if v >= level {
                n += 1;
            }
        }
    }
    n
}

fn median_of(v: &mut [f32]) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let k = v.len() / 2;
    *v.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laser::synth::{render_observer, PlanePose, SceneSettings};
    use crate::laser::view::Pose;
    use nalgebra::{Rotation3, Vector3};

    use crate::laser::examples::rig5;

    fn observer_at(offset_mm: [f64; 3], yaw_deg: f64) -> Pose {
        Pose {
            rotation: *Rotation3::from_axis_angle(&Vector3::y_axis(), yaw_deg.to_radians())
                .matrix(),
            position_mm: Vector3::from(offset_mm),
        }
    }

    /// Every rendered spot is found within a fraction of a pixel, with nothing else, on a
    /// textured, cluttered surface with the lasers' off frame subtracted.
    #[test]
    fn the_spots_an_observer_sees_are_found() {
        let rig = rig5();
        let plane = PlanePose {
            distance_mm: 2000.0,
            theta_x_deg: 5.0,
            theta_y_deg: -10.0,
        };
        let pose = observer_at([500.0, 0.0, 0.0], -14.0);
        let settings = SceneSettings::default();
        let mut sighter = Sighter::new(&rig);
        for seed in 0..4 {
            let (scene, off) = render_observer(&rig, &plane, &rig.camera, &pose, &settings, seed);
            assert_eq!(scene.spots.len(), 5);
            let seen = sighter
                .sight(&scene.image.as_frame(), Some(&off.as_frame()))
                .unwrap();
            assert_eq!(seen.len(), 5, "seed {seed}: {seen:?}");
            for t in &scene.spots {
                let near = seen
                    .iter()
                    .map(|s| (s.u - t.u).hypot(s.v - t.v))
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    near < 0.3,
                    "seed {seed}: spot {} off by {near:.2} px",
                    t.laser
                );
            }
        }
    }

    /// Without the laser-off frame, the clutter's bright blobs are seen too, but every laser
    /// spot is among what is seen.
    #[test]
    fn without_a_laser_off_frame_the_spots_are_among_the_bright_blobs() {
        let rig = rig5();
        let plane = PlanePose {
            distance_mm: 1500.0,
            theta_x_deg: 0.0,
            theta_y_deg: 0.0,
        };
        let pose = observer_at([400.0, 0.0, 0.0], -15.0);
        let (scene, _) = render_observer(
            &rig,
            &plane,
            &rig.camera,
            &pose,
            &SceneSettings::default(),
            11,
        );
        let seen = Sighter::new(&rig)
            .sight(&scene.image.as_frame(), None)
            .unwrap();
        assert!(seen.len() > 5, "{}", seen.len());
        for t in &scene.spots {
            assert!(seen.iter().any(|s| (s.u - t.u).hypot(s.v - t.v) < 0.5));
        }
    }

    #[test]
    fn a_frame_of_another_size_is_refused() {
        let rig = rig5();
        let image = crate::laser::Image {
            width: 64,
            height: 48,
            format: crate::laser::PixelFormat::Gray8,
            data: vec![0; 64 * 48],
        };
        assert_eq!(
            Sighter::new(&rig).sight(&image.as_frame(), None),
            Err(ViewRefusal::FrameSizeMismatch)
        );
    }
}
