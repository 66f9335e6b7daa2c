//! Plant-model mismatch as data: how the cell being charged differs from the model its
//! controller and estimator run. A [`Mismatch`] is a set of multipliers (1 = as the model)
//! and an OCV shift, applied to a copy of the model's parameter set to make the plant's;
//! [`MismatchRanges`] draws them uniformly within ± half-widths, seeded (the Monte Carlo).

use crate::error::{in_range, Invalid};
use crate::params::CellParameters;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// The plant's parameters relative to the model's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Mismatch {
    /// Factor on both electrodes' solid diffusivity D_s.
    pub solid_diffusivity: f64,
    /// Factor on both electrodes' reaction rate constant k.
    pub rate_constant: f64,
    /// Factor on both electrodes' film resistance R_f.
    pub film_resistance: f64,
    /// Factor on the usable capacity (the electrodes' thicknesses scale with it).
    pub capacity: f64,
    /// Factor on the core-to-surface thermal resistance R_in.
    pub r_in: f64,
    /// Factor on the core heat capacity C_c.
    pub core_heat_capacity: f64,
    /// Factor on the surface heat capacity C_s.
    pub surface_heat_capacity: f64,
    /// Shift of the cell's OCV, V: added to the positive electrode's OCP (the anode's curve,
    /// and so φ⁻, unchanged).
    pub ocv_shift_v: f64,
}

impl Default for Mismatch {
    fn default() -> Self {
        Self::NONE
    }
}

/// Largest factor a multiplier may take (and 1/it the smallest): a plausibility bound chosen
/// here, far beyond any cell-to-cell spread.
const MAX_FACTOR: f64 = 10.0;

impl Mismatch {
    /// The plant is the model.
    pub const NONE: Self = Self {
        solid_diffusivity: 1.0,
        rate_constant: 1.0,
        film_resistance: 1.0,
        capacity: 1.0,
        r_in: 1.0,
        core_heat_capacity: 1.0,
        surface_heat_capacity: 1.0,
        ocv_shift_v: 0.0,
    };

    /// The multipliers by name, in a fixed order (tables, CSV columns).
    pub fn factors(&self) -> [(&'static str, f64); 7] {
        [
            ("solid_diffusivity", self.solid_diffusivity),
            ("rate_constant", self.rate_constant),
            ("film_resistance", self.film_resistance),
            ("capacity", self.capacity),
            ("r_in", self.r_in),
            ("core_heat_capacity", self.core_heat_capacity),
            ("surface_heat_capacity", self.surface_heat_capacity),
        ]
    }

    /// Every multiplier in [1/10, 10] (> 0: a factor ≤ 0 is no cell), the shift within ±0.2 V.
    pub fn validate(&self) -> Result<(), Invalid> {
        for (name, v) in self.factors() {
            in_range(&format!("mismatch.{name}"), v, 1.0 / MAX_FACTOR, MAX_FACTOR)?;
        }
        in_range("mismatch.ocv_shift_v", self.ocv_shift_v, -0.2, 0.2)?;
        Ok(())
    }

    /// The plant's parameter set: `model`'s with this mismatch applied.
    pub fn apply(&self, model: &CellParameters) -> Result<CellParameters, Invalid> {
        self.validate()?;
        let mut p = model.clone();
        for e in [&mut p.negative, &mut p.positive] {
            e.diffusivity.multiplier *= self.solid_diffusivity;
            e.rate_constant.multiplier *= self.rate_constant;
            e.film_resistance_ohm_m2 *= self.film_resistance;
        }
        p.positive.ocp_shift_v += self.ocv_shift_v;
        p.capacity.capacity_ah *= self.capacity;
        let t = &mut p.thermal;
        let before = t.core_heat_capacity_j_per_k + t.surface_heat_capacity_j_per_k;
        t.r_in_k_per_w *= self.r_in;
        t.core_heat_capacity_j_per_k *= self.core_heat_capacity;
        t.surface_heat_capacity_j_per_k *= self.surface_heat_capacity;
        // the whole cell's heat capacity follows its two nodes'
        t.whole_cell_heat_capacity_j_per_k *=
            (t.core_heat_capacity_j_per_k + t.surface_heat_capacity_j_per_k) / before;
        Ok(p)
    }
}

/// Half-widths of uniform draws around the model: a multiplier is drawn in [1 − w, 1 + w],
/// the OCV shift in [−w, w] V.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MismatchRanges {
    pub solid_diffusivity: f64,
    pub rate_constant: f64,
    pub film_resistance: f64,
    pub capacity: f64,
    pub r_in: f64,
    pub core_heat_capacity: f64,
    pub surface_heat_capacity: f64,
    pub ocv_shift_v: f64,
}

impl Default for MismatchRanges {
    /// Issue 10's spread: ±15 % D_s, ±20 % k, ±20 % R_f, ±3 % capacity, ±20 % R_in and heat
    /// capacities, no OCV shift.
    fn default() -> Self {
        Self {
            solid_diffusivity: 0.15,
            rate_constant: 0.20,
            film_resistance: 0.20,
            capacity: 0.03,
            r_in: 0.20,
            core_heat_capacity: 0.20,
            surface_heat_capacity: 0.20,
            ocv_shift_v: 0.0,
        }
    }
}

impl MismatchRanges {
    /// No spread: every draw is [`Mismatch::NONE`].
    pub const ZERO: Self = Self {
        solid_diffusivity: 0.0,
        rate_constant: 0.0,
        film_resistance: 0.0,
        capacity: 0.0,
        r_in: 0.0,
        core_heat_capacity: 0.0,
        surface_heat_capacity: 0.0,
        ocv_shift_v: 0.0,
    };

    fn widths(&self) -> [(&'static str, f64); 7] {
        [
            ("solid_diffusivity", self.solid_diffusivity),
            ("rate_constant", self.rate_constant),
            ("film_resistance", self.film_resistance),
            ("capacity", self.capacity),
            ("r_in", self.r_in),
            ("core_heat_capacity", self.core_heat_capacity),
            ("surface_heat_capacity", self.surface_heat_capacity),
        ]
    }

    /// Half-widths in [0, 0.9] (a multiplier stays > 0; capacity [0, 0.5]), the shift's within
    /// [0, 0.2] V. Errors name `mismatch.<field>` (the spec's key and the CLI flag).
    pub fn validate(&self) -> Result<(), Invalid> {
        for (name, w) in self.widths() {
            // capacity: the model's capacity check refuses a cell below half its capacity
            let max = if name == "capacity" { 0.5 } else { 0.9 };
            in_range(&format!("mismatch.{name}"), w, 0.0, max)?;
        }
        in_range("mismatch.ocv_shift_v", self.ocv_shift_v, 0.0, 0.2)?;
        Ok(())
    }

    /// Parses `name=width,...` over the defaults (names as the fields: solid_diffusivity,
    /// rate_constant, film_resistance, capacity, r_in, core_heat_capacity,
    /// surface_heat_capacity, ocv_shift_v); `none` for no spread.
    pub fn parse(s: &str) -> Result<Self, Invalid> {
        if s.trim() == "none" {
            return Ok(Self::ZERO);
        }
        let mut r = Self::default();
        let names = "solid_diffusivity, rate_constant, film_resistance, capacity, r_in, core_heat_capacity, surface_heat_capacity, ocv_shift_v";
        for part in s.split(',').filter(|p| !p.trim().is_empty()) {
            let (k, v) = part
                .split_once('=')
                .ok_or_else(|| Invalid::new("mismatch", format!("{part:?}"), "name=half-width"))?;
            let v: f64 = v.trim().parse().map_err(|_| {
                Invalid::new(
                    format!("mismatch.{}", k.trim()),
                    format!("{v:?}"),
                    "a number",
                )
            })?;
            let slot = match k.trim() {
                "solid_diffusivity" => &mut r.solid_diffusivity,
                "rate_constant" => &mut r.rate_constant,
                "film_resistance" => &mut r.film_resistance,
                "capacity" => &mut r.capacity,
                "r_in" => &mut r.r_in,
                "core_heat_capacity" => &mut r.core_heat_capacity,
                "surface_heat_capacity" => &mut r.surface_heat_capacity,
                "ocv_shift_v" => &mut r.ocv_shift_v,
                other => return Err(Invalid::new("mismatch", format!("{other:?}"), names)),
            };
            *slot = v;
        }
        r.validate()?;
        Ok(r)
    }

    /// One draw (uniform in each range, in the fixed order of the fields).
    pub fn draw(&self, rng: &mut impl Rng) -> Mismatch {
        let mut f = |w: f64| 1.0 + w * (2.0 * rng.random::<f64>() - 1.0);
        Mismatch {
            solid_diffusivity: f(self.solid_diffusivity),
            rate_constant: f(self.rate_constant),
            film_resistance: f(self.film_resistance),
            capacity: f(self.capacity),
            r_in: f(self.r_in),
            core_heat_capacity: f(self.core_heat_capacity),
            surface_heat_capacity: f(self.surface_heat_capacity),
            ocv_shift_v: self.ocv_shift_v * (2.0 * rng.random::<f64>() - 1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn none_is_the_model_and_factors_apply() {
        let p = CellParameters::vtc5a();
        assert_eq!(Mismatch::NONE.apply(&p).unwrap(), p);
        let m = Mismatch {
            solid_diffusivity: 0.85,
            film_resistance: 1.2,
            capacity: 0.97,
            ocv_shift_v: 0.005,
            ..Mismatch::NONE
        };
        let q = m.apply(&p).unwrap();
        let r = q.negative.diffusivity.multiplier / p.negative.diffusivity.multiplier;
        assert!((r - 0.85).abs() < 1e-12);
        assert!(
            (q.negative.film_resistance_ohm_m2 / p.negative.film_resistance_ohm_m2 - 1.2).abs()
                < 1e-12
        );
        assert!((q.usable_capacity_ah() / p.usable_capacity_ah() - 0.97).abs() < 1e-12);
        assert_eq!(q.positive.ocp_shift_v, 0.005);
        assert_eq!(q.negative.ocp_shift_v, 0.0);
        q.validate().unwrap();
    }

    #[test]
    fn draws_stay_in_range_and_repeat_with_the_seed() {
        let r = MismatchRanges::default();
        let mut a = ChaCha8Rng::seed_from_u64(4);
        let mut b = ChaCha8Rng::seed_from_u64(4);
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for _ in 0..2000 {
            let m = r.draw(&mut a);
            assert_eq!(m, r.draw(&mut b));
            assert!((0.85..=1.15).contains(&m.solid_diffusivity));
            assert!((0.97..=1.03).contains(&m.capacity));
            lo = lo.min(m.rate_constant);
            hi = hi.max(m.rate_constant);
        }
        // the draws fill their range
        assert!(lo < 0.81 && hi > 1.19, "{lo} {hi}");
        assert_eq!(MismatchRanges::ZERO.draw(&mut a), Mismatch::NONE);
    }

    #[test]
    fn bad_mismatch_is_named() {
        let e = Mismatch {
            rate_constant: 0.0,
            ..Mismatch::NONE
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.field, "mismatch.rate_constant");
        let e = MismatchRanges {
            r_in: -0.1,
            ..MismatchRanges::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.field, "mismatch.r_in");
        assert!(e.to_string().contains("value"), "{e}");
        let r = MismatchRanges::parse("r_in=0.1, ocv_shift_v=0.005").unwrap();
        assert_eq!((r.r_in, r.ocv_shift_v, r.capacity), (0.1, 0.005, 0.03));
        assert_eq!(MismatchRanges::parse("none").unwrap(), MismatchRanges::ZERO);
        for (bad, field) in [
            ("r_in=-1", "mismatch.r_in"),
            ("rin=0.1", "mismatch"),
            ("capacity=x", "mismatch.capacity"),
        ] {
            assert_eq!(
                MismatchRanges::parse(bad).unwrap_err().field,
                field,
                "{bad}"
            );
        }
    }
}
