//! A camera's intrinsics, the lens model of the rig: pinhole with Brown–Conrady distortion
//! `[k1, k2, p1, p2, k3]` on normalized coordinates (OpenCV's convention: x right, y down,
//! z forward; pixel centres at integer coordinates). Forward projection, its Jacobian, and the
//! iterative inverse that turns a distorted pixel back into a normalized ray. Pure: no I/O.
//!
//! Not to be confused with where a camera sits ([`crate::body`]) or where its frames come
//! from (`laser/source/`).

/// Intrinsics of one camera, as calibrated (OpenCV model without skew).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// OpenCV distortion coefficients `[k1, k2, p1, p2, k3]`.
    pub distortion: [f64; 5],
}

impl Intrinsics {
    /// Applies the distortion to a normalized point `(x, y) = (X/Z, Y/Z)`.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        (xd, yd)
    }

    /// Jacobian of [`Intrinsics::distort`] at `(x, y)`, row-major `[[dxd/dx, dxd/dy], [dyd/dx, dyd/dy]]`.
    pub fn distort_jacobian(&self, x: f64, y: f64) -> [[f64; 2]; 2] {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        // d(radial)/d(r2)
        let dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
        let dxx = radial + x * dradial * 2.0 * x + 2.0 * p1 * y + p2 * 6.0 * x;
        let dxy = x * dradial * 2.0 * y + 2.0 * p1 * x + p2 * 2.0 * y;
        let dyx = y * dradial * 2.0 * x + p1 * 2.0 * x + 2.0 * p2 * y;
        let dyy = radial + y * dradial * 2.0 * y + p1 * 6.0 * y + 2.0 * p2 * x;
        [[dxx, dxy], [dyx, dyy]]
    }

    /// Normalized (undistorted) point to distorted pixel coordinates.
    pub fn normalized_to_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        let (xd, yd) = self.distort(x, y);
        (self.fx * xd + self.cx, self.fy * yd + self.cy)
    }

    /// Camera-frame point (mm) to distorted pixel coordinates; `None` at or behind the camera.
    pub fn project(&self, p: [f64; 3]) -> Option<(f64, f64)> {
        if p[2] <= 0.0 || !p[2].is_finite() {
            return None;
        }
        Some(self.normalized_to_pixel(p[0] / p[2], p[1] / p[2]))
    }

    /// Jacobian of [`Intrinsics::normalized_to_pixel`] (pixels per normalized unit).
    pub fn pixel_jacobian(&self, x: f64, y: f64) -> [[f64; 2]; 2] {
        let j = self.distort_jacobian(x, y);
        [
            [self.fx * j[0][0], self.fx * j[0][1]],
            [self.fy * j[1][0], self.fy * j[1][1]],
        ]
    }

    /// Distorted pixel to the normalized undistorted point `(X/Z, Y/Z)` of its ray: the inverse
    /// of Brown–Conrady by Newton's method from the distorted point (converges to machine
    /// precision in a few steps wherever the model is invertible, which the rig check ensures
    /// over the image). `None` if it does not converge.
    pub fn pixel_to_normalized(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..30 {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-15 && ey.abs() < 1e-15 {
                return Some((x, y));
            }
            let j = self.distort_jacobian(x, y);
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            if det.abs() < 1e-12 || !det.is_finite() {
                return None;
            }
            x -= (j[1][1] * ex - j[0][1] * ey) / det;
            y -= (-j[1][0] * ex + j[0][0] * ey) / det;
        }
        let (fx, fy) = self.distort(x, y);
        ((fx - xd).abs() < 1e-12 && (fy - yd).abs() < 1e-12).then_some((x, y))
    }

    /// Whether pixel coordinates lie inside the image (pixel centres span `0..width-1`).
    pub fn contains(&self, u: f64, v: f64) -> bool {
        u >= -0.5 && v >= -0.5 && u < self.width as f64 - 0.5 && v < self.height as f64 - 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Intrinsics {
        Intrinsics {
            width: 1280,
            height: 720,
            fx: 1400.0,
            fy: 1400.0,
            cx: 646.3,
            cy: 355.8,
            distortion: [-0.20, 0.08, 0.0005, -0.0003, 0.0],
        }
    }

    #[test]
    fn undistort_inverts_distort_over_the_image() {
        let c = camera();
        for &(x, y) in &[
            (0.0, 0.0),
            (0.3, -0.2),
            (-0.46, 0.26),
            (0.1, 0.25),
            (-0.45, -0.25),
        ] {
            let (u, v) = c.normalized_to_pixel(x, y);
            let (xb, yb) = c.pixel_to_normalized(u, v).unwrap();
            assert!(
                (xb - x).abs() < 1e-13 && (yb - y).abs() < 1e-13,
                "{x} {y} -> {xb} {yb}"
            );
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let c = camera();
        let (x, y) = (0.31, -0.17);
        let j = c.distort_jacobian(x, y);
        let h = 1e-7;
        let (a, b) = c.distort(x + h, y);
        let (a0, b0) = c.distort(x - h, y);
        assert!(((a - a0) / (2.0 * h) - j[0][0]).abs() < 1e-7);
        assert!(((b - b0) / (2.0 * h) - j[1][0]).abs() < 1e-7);
        let (a, b) = c.distort(x, y + h);
        let (a0, b0) = c.distort(x, y - h);
        assert!(((a - a0) / (2.0 * h) - j[0][1]).abs() < 1e-7);
        assert!(((b - b0) / (2.0 * h) - j[1][1]).abs() < 1e-7);
    }
}
