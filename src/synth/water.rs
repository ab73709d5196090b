//! Underwater image formation: I = J·t + B·(1 − t), with per-channel transmission t = τ^d for
//! the Jerlov water types, backscatter colour B, and the falloff of the ROV's own lights.

use serde::Serialize;

/// A Jerlov water type: per-metre transmittance τ (R, G, B) and the colour of backscatter.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct WaterType {
    pub name: &'static str,
    pub tau: [f32; 3],
    pub backscatter: [f32; 3],
}

/// Oceanic types I–III and coastal types 1C–9C. τ after the per-metre transmittances commonly
/// used to synthesise underwater images from the Jerlov types (e.g. I = (0.85, 0.961, 0.982),
/// 3C = (0.71, 0.82, 0.80)); backscatter is the veiling colour seen under artificial light.
pub const WATER_TYPES: &[WaterType] = &[
    WaterType { name: "I", tau: [0.85, 0.961, 0.982], backscatter: [0.03, 0.20, 0.30] },
    WaterType { name: "IA", tau: [0.84, 0.955, 0.975], backscatter: [0.03, 0.21, 0.30] },
    WaterType { name: "IB", tau: [0.83, 0.95, 0.968], backscatter: [0.04, 0.22, 0.30] },
    WaterType { name: "II", tau: [0.80, 0.925, 0.94], backscatter: [0.05, 0.24, 0.29] },
    WaterType { name: "III", tau: [0.75, 0.885, 0.89], backscatter: [0.06, 0.26, 0.28] },
    WaterType { name: "1C", tau: [0.75, 0.885, 0.875], backscatter: [0.07, 0.27, 0.26] },
    WaterType { name: "3C", tau: [0.71, 0.82, 0.80], backscatter: [0.08, 0.28, 0.24] },
    WaterType { name: "5C", tau: [0.67, 0.73, 0.67], backscatter: [0.10, 0.27, 0.20] },
    WaterType { name: "7C", tau: [0.62, 0.61, 0.50], backscatter: [0.12, 0.24, 0.14] },
    WaterType { name: "9C", tau: [0.55, 0.46, 0.29], backscatter: [0.13, 0.20, 0.09] },
];

impl WaterType {
    pub fn by_name(name: &str) -> Option<WaterType> {
        WATER_TYPES.iter().copied().find(|w| w.name.eq_ignore_ascii_case(name))
    }

    pub fn names() -> Vec<&'static str> {
        WATER_TYPES.iter().map(|w| w.name).collect()
    }

    /// Log of τ per channel, so that t = exp(ln τ · d) costs one exp.
    pub fn ln_tau(&self) -> [f32; 3] {
        self.tau.map(f32::ln)
    }
}

/// Per-channel colour seen by the camera for a surface of reflectance `albedo` at range `d`
/// (m), lit by the ROV's lights with relative irradiance `light` (1 at the centre of the beam
/// at the nominal altitude). Light travels out and back, so the attenuation path is 2·d for the
/// direct signal; backscatter grows with the same path.
#[inline]
pub fn form(albedo: [f32; 3], light: f32, d: f32, ln_tau: &[f32; 3], backscatter: &[f32; 3], exposure: f32) -> [f32; 3] {
    let mut out = [0.0; 3];
    for c in 0..3 {
        let t = (ln_tau[c] * 2.0 * d).exp();
        out[c] = exposure * (albedo[c] * light * t + backscatter[c] * (1.0 - t));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn far_surfaces_fade_into_backscatter() {
        let w = WaterType::by_name("3c").unwrap();
        let near = form([0.8, 0.2, 0.2], 1.0, 0.1, &w.ln_tau(), &w.backscatter, 1.0);
        let far = form([0.8, 0.2, 0.2], 1.0, 40.0, &w.ln_tau(), &w.backscatter, 1.0);
        assert!(near[0] > 0.7);
        for c in 0..3 {
            assert!((far[c] - w.backscatter[c]).abs() < 0.01);
        }
        // Red is lost first.
        let mid = form([0.8, 0.8, 0.8], 1.0, 3.0, &w.ln_tau(), &[0.0; 3], 1.0);
        assert!(mid[0] < mid[1]);
    }
}
