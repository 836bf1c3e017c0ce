//! Camera geometry of the Matterport3D simulator's 36 discretized views.
//!
//! View `ix` in 0..36 looks at heading `(ix % 12) · 30°` (clockwise from +y) and elevation
//! `(ix / 12 − 1) · 30°`. Each view is 640x480 with a vertical field of view of 60°, so
//! the focal length is `240 / tan 30°` pixels. Pixel (u right, v down) has the ray
//! `forward + ((u − 320)/f)·right − ((v − 240)/f)·up` with
//! `forward = (sin h cos e, cos h cos e, sin e)`, `right = (cos h, −sin h, 0)` and
//! `up = right × forward`.

use nalgebra::Vector3;

/// Number of discretized views.
pub const NUM_VIEWS: usize = 36;
/// View image width in pixels.
pub const VIEW_WIDTH: f64 = 640.0;
/// View image height in pixels.
pub const VIEW_HEIGHT: f64 = 480.0;

/// The focal length of a view in pixels.
pub fn focal_length() -> f64 {
    (VIEW_HEIGHT / 2.0) / (30f64).to_radians().tan()
}

/// Heading of view `ix` in radians.
pub fn view_heading(ix: usize) -> f64 {
    ((ix % 12) as f64 * 30.0).to_radians()
}

/// Elevation of view `ix` in radians.
pub fn view_elevation(ix: usize) -> f64 {
    (((ix / 12) as f64 - 1.0) * 30.0).to_radians()
}

/// The camera frame of a view: forward, right, up (unit vectors, world coordinates).
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    /// Viewing direction.
    pub forward: Vector3<f64>,
    /// Image +u direction.
    pub right: Vector3<f64>,
    /// Image −v direction.
    pub up: Vector3<f64>,
}

impl Camera {
    /// The camera looking at `heading`, `elevation`.
    pub fn new(heading: f64, elevation: f64) -> Self {
        let (sh, ch) = heading.sin_cos();
        let (se, ce) = elevation.sin_cos();
        let forward = Vector3::new(sh * ce, ch * ce, se);
        let right = Vector3::new(ch, -sh, 0.0);
        let up = right.cross(&forward);
        Camera { forward, right, up }
    }

    /// The camera of discretized view `ix`.
    pub fn of_view(ix: usize) -> Self {
        Self::new(view_heading(ix), view_elevation(ix))
    }

    /// The (unnormalised) ray through pixel (u, v).
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let f = focal_length();
        self.forward + self.right * ((u - VIEW_WIDTH / 2.0) / f)
            - self.up * ((v - VIEW_HEIGHT / 2.0) / f)
    }

    /// Projects a direction (camera at the origin) to pixel (u, v); `None` behind the camera.
    pub fn project(&self, dir: &Vector3<f64>) -> Option<(f64, f64)> {
        let z = dir.dot(&self.forward);
        if z <= 1e-9 {
            return None;
        }
        let f = focal_length();
        let u = VIEW_WIDTH / 2.0 + f * dir.dot(&self.right) / z;
        let v = VIEW_HEIGHT / 2.0 - f * dir.dot(&self.up) / z;
        Some((u, v))
    }
}

/// Heading (clockwise from +y, in [0, 2π)) and elevation of a direction.
pub fn heading_elevation(dir: &Vector3<f64>) -> (f64, f64) {
    let heading = dir.x.atan2(dir.y).rem_euclid(std::f64::consts::TAU);
    let elevation = dir.z.atan2(dir.x.hypot(dir.y));
    (heading, elevation)
}

/// The unit direction of a heading and elevation.
pub fn direction(heading: f64, elevation: f64) -> Vector3<f64> {
    Camera::new(heading, elevation).forward
}

/// The discretized view closest to a direction (nearest heading step, nearest elevation
/// row).
pub fn nearest_view(heading: f64, elevation: f64) -> usize {
    let h = (heading.rem_euclid(std::f64::consts::TAU).to_degrees() / 30.0).round() as usize % 12;
    let e = ((elevation.to_degrees() / 30.0).round() + 1.0).clamp(0.0, 2.0) as usize;
    e * 12 + h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_pixel_is_forward_and_projection_inverts_ray() {
        for ix in 0..NUM_VIEWS {
            let cam = Camera::of_view(ix);
            let c = cam.ray(320.0, 240.0);
            assert!((c - cam.forward).norm() < 1e-12);
            let (u, v) = cam.project(&cam.ray(100.0, 400.0)).unwrap();
            assert!((u - 100.0).abs() < 1e-9 && (v - 400.0).abs() < 1e-9);
        }
    }

    #[test]
    fn up_points_up_and_right_is_clockwise() {
        let cam = Camera::new(0.0, 0.0);
        assert!((cam.up - Vector3::z()).norm() < 1e-12);
        // Heading 0 looks along +y; right is +x, i.e. a clockwise turn seen from above.
        assert!((cam.right - Vector3::x()).norm() < 1e-12);
        let (h, e) = heading_elevation(&Vector3::new(1.0, 0.0, 0.0));
        assert!((h - std::f64::consts::FRAC_PI_2).abs() < 1e-12 && e.abs() < 1e-12);
    }

    #[test]
    fn nearest_view_matches_view_angles() {
        for ix in 0..NUM_VIEWS {
            assert_eq!(nearest_view(view_heading(ix), view_elevation(ix)), ix);
        }
        assert_eq!(nearest_view(-0.1, 0.0), 12);
        assert_eq!(nearest_view(0.0, 1.5), 24);
    }
}
