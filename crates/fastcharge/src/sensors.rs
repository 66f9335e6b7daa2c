//! Sensors as data: what a BMS measures of the cell — terminal voltage, surface temperature,
//! current, ambient — with noise, bias, quantisation and a sample period, seeded and
//! reproducible. A controller that sees the cell only through these (and an estimator) is
//! issue 10's closed loop; this module is its first piece.
//!
//! Each channel reads `quantise(true + bias + N(0, σ²))`; voltage and surface temperature are
//! sampled every `sample_period_s` and held in between (zero-order hold), current and ambient
//! are read at every call. A current-sensor offset integrates into the
//! SOC error of coulomb counting (test `current_offset_integrates_into_soc_error`).

use crate::error::{in_range, Invalid};
use crate::model::{Inputs, Outputs};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// One channel's errors, in the channel's unit (V, K or A).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Channel {
    /// Standard deviation of the white noise.
    #[serde(default)]
    pub sigma: f64,
    /// Constant offset added to every reading.
    #[serde(default)]
    pub bias: f64,
    /// Resolution: readings are rounded to multiples of it (0: none).
    #[serde(default)]
    pub quantum: f64,
}

impl Channel {
    /// A channel with noise σ and no bias or quantisation.
    pub fn noisy(sigma: f64) -> Self {
        Self {
            sigma,
            ..Default::default()
        }
    }

    fn check(&self, name: &str, max: f64) -> Result<(), Invalid> {
        in_range(&format!("sensors.{name}.sigma"), self.sigma, 0.0, max)?;
        in_range(&format!("sensors.{name}.bias"), self.bias, -max, max)?;
        in_range(&format!("sensors.{name}.quantum"), self.quantum, 0.0, max)?;
        Ok(())
    }

    fn read(&self, value: f64, noise: &Normal<f64>, rng: &mut ChaCha8Rng) -> f64 {
        let mut v = value + self.bias;
        if self.sigma > 0.0 {
            v += self.sigma * noise.sample(rng);
        }
        if self.quantum > 0.0 {
            v = (v / self.quantum).round() * self.quantum;
        }
        v
    }
}

/// The sensors of a cell: one channel each, the sample period and the seed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpec {
    /// Terminal voltage, V.
    #[serde(default)]
    pub voltage: Channel,
    /// Surface (can) temperature, K.
    #[serde(default)]
    pub surface_temperature: Channel,
    /// Current, A (> 0 charges); its bias is the offset that coulomb counting integrates.
    #[serde(default)]
    pub current: Channel,
    /// Ambient (coolant) temperature, K.
    #[serde(default)]
    pub ambient: Channel,
    /// Time between samples of voltage and surface temperature, s (held in between; current
    /// and ambient are read at every control interval).
    pub sample_period_s: f64,
    /// Seed of the noise: the same seed gives the same readings.
    #[serde(default)]
    pub seed: u64,
}

impl Default for SensorSpec {
    /// Ideal sensors sampled every second.
    fn default() -> Self {
        Self {
            voltage: Channel::default(),
            surface_temperature: Channel::default(),
            current: Channel::default(),
            ambient: Channel::default(),
            sample_period_s: 1.0,
            seed: 0,
        }
    }
}

impl SensorSpec {
    /// Issue 10's BMS sensors, sampled every second: σ_U = 2 mV, σ_T = 0.2 K, a current sensor
    /// with σ = 10 mA and a 20 mA offset, an exact ambient, seed 0 (values chosen for the
    /// study, typical of an automotive BMS front end's order of magnitude).
    pub fn noisy_bms() -> Self {
        Self {
            voltage: Channel::noisy(2e-3),
            surface_temperature: Channel::noisy(0.2),
            current: Channel {
                sigma: 0.01,
                bias: 0.02,
                quantum: 0.0,
            },
            ..Self::default()
        }
    }

    /// Checks every channel (field, value and range named; the bounds are plausibility bounds
    /// chosen here: 1 V, 50 K, 50 A).
    pub fn validate(&self) -> Result<(), Invalid> {
        self.voltage.check("voltage", 1.0)?;
        self.surface_temperature
            .check("surface_temperature", 50.0)?;
        self.current.check("current", 50.0)?;
        self.ambient.check("ambient", 50.0)?;
        in_range(
            "sensors.sample_period_s",
            self.sample_period_s,
            1e-3,
            3600.0,
        )?;
        Ok(())
    }
}

/// What the sensors report at one instant: only measurable quantities, SI units.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize)]
pub struct Reading {
    /// Time of the sample the values come from, s.
    pub sampled_at_s: f64,
    pub voltage_v: f64,
    pub surface_temperature_k: f64,
    pub current_a: f64,
    pub ambient_k: f64,
}

/// The sensors in operation: their random stream and the sample they hold.
#[derive(Clone, Debug)]
pub struct Sensors {
    spec: SensorSpec,
    rng: ChaCha8Rng,
    noise: Normal<f64>,
    held: Option<Reading>,
}

impl Sensors {
    pub fn new(spec: SensorSpec) -> Result<Self, Invalid> {
        spec.validate()?;
        Ok(Self {
            rng: ChaCha8Rng::seed_from_u64(spec.seed),
            // a unit normal (σ = 1 is valid): scaled per channel
            noise: Normal::new(0.0, 1.0).expect("unit normal"),
            spec,
            held: None,
        })
    }

    pub fn spec(&self) -> &SensorSpec {
        &self.spec
    }

    /// The reading at `time_s` of a cell with outputs `y` under inputs `u`: a new sample of
    /// voltage and surface temperature when a sample period has passed since the held one (or
    /// none is held), else the held ones; current and ambient are read at every call.
    pub fn read(&mut self, time_s: f64, y: &Outputs, u: &Inputs) -> Reading {
        let s = self.spec;
        if let Some(h) = self.held {
            if time_s < h.sampled_at_s + s.sample_period_s - 1e-9 {
                // the slow channels hold; the current and the ambient are read every call
                // (a BMS samples its shunt far faster than its voltage and thermistor loops)
                let (n, rng) = (&self.noise, &mut self.rng);
                return Reading {
                    current_a: s.current.read(u.current_a, n, rng),
                    ambient_k: s.ambient.read(u.ambient_k, n, rng),
                    ..h
                };
            }
        }
        let (n, rng) = (&self.noise, &mut self.rng);
        let r = Reading {
            sampled_at_s: time_s,
            voltage_v: s.voltage.read(y.voltage_v, n, rng),
            surface_temperature_k: s.surface_temperature.read(y.surface_temperature_k, n, rng),
            current_a: s.current.read(u.current_a, n, rng),
            ambient_k: s.ambient.read(u.ambient_k, n, rng),
        };
        self.held = Some(r);
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn y() -> Outputs {
        Outputs {
            voltage_v: 3.9,
            surface_temperature_k: 300.0,
            ..Default::default()
        }
    }

    const U: Inputs = Inputs {
        current_a: 5.0,
        r_out_k_per_w: 14.0,
        ambient_k: 293.15,
    };

    fn noisy(seed: u64) -> SensorSpec {
        SensorSpec {
            voltage: Channel {
                sigma: 2e-3,
                bias: 1e-3,
                quantum: 0.0,
            },
            surface_temperature: Channel::noisy(0.2),
            current: Channel {
                sigma: 0.01,
                bias: 0.02,
                quantum: 0.0,
            },
            seed,
            ..Default::default()
        }
    }

    #[test]
    fn ideal_sensors_read_the_truth() {
        let mut s = Sensors::new(SensorSpec::default()).unwrap();
        let r = s.read(0.0, &y(), &U);
        assert_eq!(
            (
                r.voltage_v,
                r.surface_temperature_k,
                r.current_a,
                r.ambient_k
            ),
            (3.9, 300.0, 5.0, 293.15)
        );
    }

    #[test]
    fn noise_has_its_bias_and_sigma_and_repeats_with_its_seed() {
        let n = 20_000;
        let mut s = Sensors::new(noisy(7)).unwrap();
        let v: Vec<f64> = (0..n)
            .map(|k| s.read(k as f64, &y(), &U).voltage_v)
            .collect();
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        assert!((mean - 3.901).abs() < 5e-5, "mean {mean}");
        assert!((sd / 2e-3 - 1.0).abs() < 0.03, "sd {sd}");
        let mut again = Sensors::new(noisy(7)).unwrap();
        let w: Vec<f64> = (0..n)
            .map(|k| again.read(k as f64, &y(), &U).voltage_v)
            .collect();
        assert_eq!(v, w, "the same seed gives the same readings");
        let mut other = Sensors::new(noisy(8)).unwrap();
        assert_ne!(other.read(0.0, &y(), &U).voltage_v, v[0]);
    }

    #[test]
    fn readings_are_quantised_and_held_between_samples() {
        let spec = SensorSpec {
            voltage: Channel {
                sigma: 0.0,
                bias: 0.0,
                quantum: 0.01,
            },
            sample_period_s: 5.0,
            ..Default::default()
        };
        let mut s = Sensors::new(spec).unwrap();
        let mut yy = y();
        yy.voltage_v = 3.9047;
        let r0 = s.read(0.0, &yy, &U);
        assert!((r0.voltage_v - 3.90).abs() < 1e-12);
        yy.voltage_v = 3.95;
        assert_eq!(s.read(4.0, &yy, &U), r0, "held until the next sample");
        // the current is read every call
        let u2 = Inputs {
            current_a: 7.0,
            ..U
        };
        assert_eq!(s.read(4.5, &yy, &u2).current_a, 7.0);
        assert_eq!(s.read(4.5, &yy, &u2).voltage_v, r0.voltage_v);
        let r5 = s.read(5.0, &yy, &U);
        assert!((r5.voltage_v - 3.95).abs() < 1e-12 && r5.sampled_at_s == 5.0);
    }

    /// A 20 mA current offset, counted for an hour on a 2.5 A h cell: 0.8 % SOC error.
    #[test]
    fn current_offset_integrates_into_soc_error() {
        let mut s = Sensors::new(SensorSpec {
            current: Channel {
                sigma: 0.0,
                bias: 0.02,
                quantum: 0.0,
            },
            ..Default::default()
        })
        .unwrap();
        let counted: f64 = (0..3600)
            .map(|k| s.read(k as f64, &y(), &U).current_a)
            .sum::<f64>()
            / 3600.0;
        let true_ah = 5.0;
        let err_soc = (counted - true_ah) / 2.5;
        assert!((err_soc - 0.008).abs() < 1e-9, "{err_soc}");
    }

    #[test]
    fn bad_settings_are_named() {
        let mut spec = noisy(1);
        spec.voltage.sigma = f64::NAN;
        let e = Sensors::new(spec).unwrap_err().to_string();
        assert!(e.contains("sensors.voltage.sigma"), "{e}");
        let mut spec = noisy(1);
        spec.sample_period_s = 0.0;
        assert!(Sensors::new(spec)
            .unwrap_err()
            .to_string()
            .contains("sensors.sample_period_s"));
        let t: Result<SensorSpec, _> = toml::from_str("sample_period_s = 1\n[voltage]\nsigmaa = 1");
        assert!(t.unwrap_err().to_string().contains("sigmaa"));
    }
}
