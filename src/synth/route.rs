//! Where things are: the pipeline's centreline, the ROV's path along it, and the mapping of the
//! local survey frame to latitude, longitude and depth.
//!
//! The scene uses curvilinear coordinates: `s` is distance along the pipeline (m) and `n` the
//! signed offset to its left (m). Around the camera the centreline is expanded to second order
//! (curvature), which is exact enough over a field of view of a few metres. The Cartesian
//! survey frame (x east, y north, m) comes from integrating the heading along `s`.

use super::noise::Rng;

const TABLE_STEP: f64 = 0.25;
const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// A bend of the pipeline: a smooth change of heading by `angle` over `length` metres.
#[derive(Clone, Debug)]
struct Bend {
    start: f64,
    length: f64,
    angle: f64,
}

/// The pipeline's centreline and the seabed depth along it.
#[derive(Clone, Debug)]
pub struct Route {
    bends: Vec<Bend>,
    s_min: f64,
    /// Heading (radians, counter-clockwise from east), x and y at `s_min + k * TABLE_STEP`.
    table: Vec<(f64, f64, f64)>,
    pub origin_lat: f64,
    pub origin_lon: f64,
    pub depth0: f64,
    depth_slope: f64,
    pub kp0_km: f64,
    pub heading0: f64,
}

impl Route {
    pub fn new(rng: &mut Rng, length_m: f64) -> Self {
        let s_min = -30.0;
        let s_max = length_m + 60.0;
        let mut bends = Vec::new();
        let mut s = rng.range(8.0, 40.0);
        while s < s_max {
            let length = rng.range(15.0, 45.0);
            bends.push(Bend { start: s, length, angle: rng.sign() * rng.range(8.0, 30.0).to_radians() });
            s += length + rng.range(30.0, 140.0);
        }
        let heading0 = rng.range(0.0, std::f64::consts::TAU);
        let mut route = Route {
            bends,
            s_min,
            table: Vec::new(),
            origin_lat: rng.range(56.0, 61.5),
            origin_lon: rng.range(0.5, 3.5),
            depth0: rng.range(70.0, 140.0),
            depth_slope: rng.range(-0.01, 0.01),
            kp0_km: (rng.range(0.0, 40.0) * 1000.0).round() / 1000.0,
            heading0,
        };
        let n = ((s_max - s_min) / TABLE_STEP).ceil() as usize + 2;
        let (mut x, mut y) = (0.0, 0.0);
        let mut table = Vec::with_capacity(n);
        // Integrate from s_min; then shift so that s = 0 sits at the origin.
        for k in 0..n {
            let s = s_min + k as f64 * TABLE_STEP;
            let th = route.heading_at(s);
            table.push((th, x, y));
            let mid = route.heading_at(s + TABLE_STEP / 2.0);
            x += TABLE_STEP * mid.cos();
            y += TABLE_STEP * mid.sin();
        }
        let k0 = (-s_min / TABLE_STEP) as usize;
        let (x0, y0) = (table[k0].1, table[k0].2);
        for t in &mut table {
            t.1 -= x0;
            t.2 -= y0;
        }
        route.table = table;
        route
    }

    /// Curvature (1/m, positive = turning left) at `s`.
    pub fn curvature(&self, s: f64) -> f64 {
        self.bends
            .iter()
            .filter(|b| s >= b.start && s < b.start + b.length)
            .map(|b| b.angle * (1.0 - (std::f64::consts::TAU * (s - b.start) / b.length).cos()) / b.length)
            .sum()
    }

    /// Heading of the centreline (radians, counter-clockwise from east) at `s`.
    pub fn heading_at(&self, s: f64) -> f64 {
        let mut th = self.heading0;
        for b in &self.bends {
            if s >= b.start + b.length {
                th += b.angle;
            } else if s > b.start {
                let u = (s - b.start) / b.length;
                th += b.angle * (u - (std::f64::consts::TAU * u).sin() / std::f64::consts::TAU);
            }
        }
        th
    }

    /// The centreline point (x east, y north, m) at `s`.
    pub fn centre(&self, s: f64) -> (f64, f64) {
        let k = ((s - self.s_min) / TABLE_STEP).clamp(0.0, (self.table.len() - 2) as f64);
        let i = k.floor() as usize;
        let f = k - i as f64;
        let (a, b) = (self.table[i], self.table[i + 1]);
        (a.1 + (b.1 - a.1) * f, a.2 + (b.2 - a.2) * f)
    }

    /// Cartesian survey coordinates of the curvilinear point (s, n).
    pub fn to_xy(&self, s: f64, n: f64) -> (f64, f64) {
        let (cx, cy) = self.centre(s);
        let th = self.heading_at(s);
        (cx - n * th.sin(), cy + n * th.cos())
    }

    /// Latitude and longitude (degrees) of survey coordinates (x, y).
    pub fn lat_lon(&self, x: f64, y: f64) -> (f64, f64) {
        let lat = self.origin_lat + (y / EARTH_RADIUS_M).to_degrees();
        let lon = self.origin_lon + (x / (EARTH_RADIUS_M * self.origin_lat.to_radians().cos())).to_degrees();
        (lat, lon)
    }

    /// Survey coordinates (x, y) of a latitude/longitude (the inverse of [`Route::lat_lon`]).
    pub fn xy_of(&self, lat: f64, lon: f64) -> (f64, f64) {
        let y = (lat - self.origin_lat).to_radians() * EARTH_RADIUS_M;
        let x = (lon - self.origin_lon).to_radians() * EARTH_RADIUS_M * self.origin_lat.to_radians().cos();
        (x, y)
    }

    /// Water depth (m) of the seabed at `s`.
    pub fn seabed_depth(&self, s: f64) -> f64 {
        self.depth0 + self.depth_slope * s + 0.4 * (s / 37.0).sin()
    }

    /// Compass heading (degrees clockwise from north) of a direction given counter-clockwise
    /// from east.
    pub fn compass(math_heading: f64) -> f64 {
        (90.0 - math_heading.to_degrees()).rem_euclid(360.0)
    }
}

/// Pose of the ROV camera at one instant, in the curvilinear frame.
#[derive(Clone, Copy, Debug)]
pub struct Pose {
    pub s: f64,
    pub n: f64,
    /// Heading relative to the pipeline's local direction (radians, positive = left).
    pub yaw: f64,
    /// Camera height above the seabed (m).
    pub altitude: f64,
    /// Forward tilt of the optical axis from straight down (radians).
    pub tilt: f64,
}

/// The ROV's motion along the route: survey speed with surges, lateral and heading wobble,
/// altitude changes. Smooth sums of sines with random phases, so poses are a pure function of t.
#[derive(Clone, Debug)]
pub struct Trajectory {
    pub speed: f64,
    surge: (f64, f64, f64),
    lateral: [(f64, f64, f64); 2],
    yaw: [(f64, f64, f64); 2],
    alt0: f64,
    alt: [(f64, f64, f64); 2],
    tilt0: f64,
}

fn wave(rng: &mut Rng, amp: (f64, f64), period: (f64, f64)) -> (f64, f64, f64) {
    (rng.range(amp.0, amp.1), std::f64::consts::TAU / rng.range(period.0, period.1), rng.range(0.0, std::f64::consts::TAU))
}

#[inline]
fn sine(w: (f64, f64, f64), t: f64) -> f64 {
    w.0 * (w.1 * t + w.2).sin()
}

impl Trajectory {
    pub fn new(rng: &mut Rng) -> Self {
        Trajectory {
            speed: rng.range(0.3, 0.55),
            surge: wave(rng, (0.08, 0.18), (30.0, 70.0)),
            lateral: [wave(rng, (0.12, 0.3), (18.0, 40.0)), wave(rng, (0.03, 0.08), (5.0, 9.0))],
            yaw: [wave(rng, (0.05, 0.12), (20.0, 45.0)), wave(rng, (0.01, 0.035), (4.0, 8.0))],
            alt0: rng.range(2.3, 2.9),
            alt: [wave(rng, (0.2, 0.45), (25.0, 60.0)), wave(rng, (0.04, 0.1), (6.0, 11.0))],
            tilt0: rng.range(8.0, 16.0).to_radians(),
        }
    }

    /// The same motion about another nominal altitude (m) and forward tilt of the camera
    /// (degrees from straight down), each where given (nothing else drawn moves).
    pub fn with_nominal(mut self, altitude_m: Option<f64>, tilt_deg: Option<f64>) -> Self {
        if let Some(a) = altitude_m {
            self.alt0 = a;
        }
        if let Some(t) = tilt_deg {
            self.tilt0 = t.to_radians();
        }
        self
    }

    /// Distance along the route at time t (the integral of the surging speed).
    pub fn s_at(&self, t: f64) -> f64 {
        let (a, w, p) = self.surge;
        self.speed * (t - a / w * ((w * t + p).cos() - p.cos()))
    }

    pub fn pose(&self, t: f64) -> Pose {
        Pose {
            s: self.s_at(t),
            n: sine(self.lateral[0], t) + sine(self.lateral[1], t),
            yaw: sine(self.yaw[0], t) + sine(self.yaw[1], t),
            altitude: self.alt0 + sine(self.alt[0], t) + sine(self.alt[1], t),
            tilt: self.tilt0 + 0.3 * sine(self.yaw[1], t * 0.7),
        }
    }

    /// The time at which the camera passes `s` (by bisection; s_at is increasing).
    pub fn time_at(&self, s: f64) -> f64 {
        let (mut lo, mut hi) = (-100.0, 1.0e6);
        for _ in 0..80 {
            let mid = 0.5 * (lo + hi);
            if self.s_at(mid) < s {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centreline_heading_matches_integrated_path() {
        let mut rng = Rng::new(11);
        let route = Route::new(&mut rng, 400.0);
        for s in [5.0, 80.0, 200.0, 333.0] {
            let (x0, y0) = route.centre(s);
            let (x1, y1) = route.centre(s + 1.0);
            let dir = (y1 - y0).atan2(x1 - x0);
            let th = route.heading_at(s + 0.5);
            let diff = (dir - th + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            assert!(diff.abs() < 1e-3, "s={s}: path {dir} vs heading {th}");
            assert!(((x1 - x0).hypot(y1 - y0) - 1.0).abs() < 1e-3);
        }
        let (lat, lon) = route.lat_lon(123.0, -45.0);
        let (x, y) = route.xy_of(lat, lon);
        assert!((x - 123.0).abs() < 1e-6 && (y + 45.0).abs() < 1e-6);
    }

    #[test]
    fn rov_moves_forward_at_survey_speed() {
        let mut rng = Rng::new(3);
        let tr = Trajectory::new(&mut rng);
        let mut prev = tr.s_at(0.0);
        assert!(prev.abs() < 1e-9);
        for i in 1..600 {
            let s = tr.s_at(i as f64 * 0.5);
            assert!(s > prev);
            prev = s;
        }
        let v = tr.s_at(300.0) / 300.0;
        assert!((0.2..0.7).contains(&v), "{v}");
        assert!((tr.time_at(tr.s_at(42.0)) - 42.0).abs() < 1e-6);
    }
}
