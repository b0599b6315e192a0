//! Excitation signals as pure functions of time.
//!
//! Every signal is a value type built once (checked, with any random or normalisation work done
//! at construction) and then evaluated with [`Signal::value`] at a time `t` in seconds measured
//! from the start of the excitation window. Nothing here reads a clock or does I/O, so the same
//! signal evaluated at the same time always gives the same value, on the ground station and in a
//! test alike.
//!
//! Values are in the unit of the axis the signal drives: radians for roll, pitch and yaw, a
//! fraction of full thrust for thrust. Degrees appear only in plans (`amplitude_deg`).

use std::f64::consts::PI;

/// One excitation signal. `value(t)` is defined for all real `t` and is zero before `t = 0`.
#[derive(Debug, Clone, PartialEq)]
pub enum Signal {
    /// No excitation on this axis (constant zero offset from trim).
    Zero,
    /// `amplitude · sin(2π f t + phase)` — the paper's input signal (eq. 42) is a sine on `u1`
    /// and a cosine (`phase = π/2`) on `u2` with `f = 1/25` per sample.
    Sine {
        /// Peak value (rad or thrust fraction).
        amplitude: f64,
        /// Frequency in Hz.
        frequency_hz: f64,
        /// Phase in rad (π/2 gives the paper's cosine).
        phase: f64,
    },
    /// Sum of harmonics of `1/period_s` with Schroeder phases, scaled so the peak over one
    /// period equals `amplitude`. See [`Multisine`].
    Multisine(Multisine),
    /// Pseudo-random binary sequence (maximal-length LFSR) of ±`amplitude`. See [`Prbs`].
    Prbs(Prbs),
    /// Logarithmic chirp with cosine fade-in/out, as ArduCopter's SystemId mode. See [`Chirp`].
    Chirp(Chirp),
    /// `+amplitude` for `pulse_s`, then `−amplitude` for `pulse_s`, then zero.
    Doublet {
        /// Pulse height (rad or thrust fraction).
        amplitude: f64,
        /// Width of each of the two pulses in seconds.
        pulse_s: f64,
    },
    /// The 3-2-1-1 manoeuvre: `+A` for 3 units, `−A` for 2, `+A` for 1, `−A` for 1, then zero.
    ThreeTwoOneOne {
        /// Pulse height (rad or thrust fraction).
        amplitude: f64,
        /// Length of one unit in seconds.
        unit_s: f64,
    },
    /// A staircase: holds `levels[i]` from `i · hold_s` for `hold_s` seconds, zero after.
    Steps {
        /// The successive levels (rad or thrust fraction).
        levels: Vec<f64>,
        /// How long each level is held, in seconds.
        hold_s: f64,
    },
}

impl Signal {
    /// The raw signal value at time `t` (seconds since the start of the excitation); zero for
    /// `t < 0`. No amplitude ramp is applied here (see [`ramp_envelope`]).
    pub fn value(&self, t: f64) -> f64 {
        if t.is_nan() || t < 0.0 {
            return 0.0;
        }
        match self {
            Signal::Zero => 0.0,
            Signal::Sine {
                amplitude,
                frequency_hz,
                phase,
            } => amplitude * (2.0 * PI * frequency_hz * t + phase).sin(),
            Signal::Multisine(m) => m.value(t),
            Signal::Prbs(p) => p.value(t),
            Signal::Chirp(c) => c.value(t),
            Signal::Doublet { amplitude, pulse_s } => {
                if t < *pulse_s {
                    *amplitude
                } else if t < 2.0 * pulse_s {
                    -amplitude
                } else {
                    0.0
                }
            }
            Signal::ThreeTwoOneOne { amplitude, unit_s } => {
                let u = t / unit_s;
                if u < 3.0 {
                    *amplitude
                } else if u < 5.0 {
                    -amplitude
                } else if u < 6.0 {
                    *amplitude
                } else if u < 7.0 {
                    -amplitude
                } else {
                    0.0
                }
            }
            Signal::Steps { levels, hold_s } => {
                let i = (t / hold_s).floor();
                if i < levels.len() as f64 {
                    levels[i as usize]
                } else {
                    0.0
                }
            }
        }
    }

    /// The largest absolute value the signal can take (rad or thrust fraction).
    pub fn peak(&self) -> f64 {
        match self {
            Signal::Zero => 0.0,
            Signal::Sine { amplitude, .. }
            | Signal::Doublet { amplitude, .. }
            | Signal::ThreeTwoOneOne { amplitude, .. } => amplitude.abs(),
            Signal::Multisine(m) => m.amplitude.abs(),
            Signal::Prbs(p) => p.amplitude.abs(),
            Signal::Chirp(c) => c.amplitude.abs(),
            Signal::Steps { levels, .. } => levels.iter().fold(0.0, |a, l| a.max(l.abs())),
        }
    }
}

/// Raised-cosine amplitude ramp: rises from 0 to 1 over `ramp_s` after `t = 0`, stays 1, and falls
/// back to 0 over the last `ramp_s` before `duration_s`; zero outside `[0, duration_s]`.
/// `ramp_s = 0` gives a rectangular window.
pub fn ramp_envelope(t: f64, duration_s: f64, ramp_s: f64) -> f64 {
    if t.is_nan() || t < 0.0 || t > duration_s {
        return 0.0;
    }
    if ramp_s <= 0.0 {
        return 1.0;
    }
    let edge = t.min(duration_s - t);
    if edge >= ramp_s {
        1.0
    } else {
        0.5 - 0.5 * (PI * edge / ramp_s).cos()
    }
}

/// A multisine: `Σ_k a · sin(2π k f₀ t + φ_k)` over a set of harmonics `k` of the base
/// frequency `f₀ = 1 / period_s`, with Schroeder phases `φ_k = −π k (k − 1) / K` (K = number of
/// harmonics, k counted 1..K in the set) for a low crest factor. The common scale `a` is chosen
/// at construction so that the peak over one period equals `amplitude`.
///
/// Axes excited together get disjoint harmonic sets (axis `j` of `J` takes the harmonics
/// `k ≡ j (mod J)`), so over a whole number of periods their inputs are orthogonal.
#[derive(Debug, Clone, PartialEq)]
pub struct Multisine {
    /// Peak value over one period (rad or thrust fraction).
    pub amplitude: f64,
    /// Period of the multisine (s); the base frequency is its inverse.
    pub period_s: f64,
    /// The harmonic numbers used (frequencies `k / period_s`).
    pub harmonics: Vec<u32>,
    /// Schroeder phase of each harmonic, rad.
    pub phases: Vec<f64>,
    /// Per-harmonic amplitude giving the requested peak.
    scale: f64,
}

impl Multisine {
    /// Build the multisine on the harmonics of `1/period_s` between `f_min_hz` and `f_max_hz`
    /// that belong to grid `grid_index` of `grid_count` (`k ≡ grid_index (mod grid_count)`).
    /// Returns `None` when no harmonic falls in the band (the plan validator reports that).
    pub fn new(
        amplitude: f64,
        period_s: f64,
        f_min_hz: f64,
        f_max_hz: f64,
        grid_index: u32,
        grid_count: u32,
    ) -> Option<Self> {
        let count = grid_count.max(1);
        let k_min = (f_min_hz * period_s).ceil().max(1.0) as u32;
        let k_max = (f_max_hz * period_s).floor() as u32;
        let harmonics: Vec<u32> = (k_min..=k_max)
            .filter(|k| k % count == grid_index % count)
            .collect();
        if harmonics.is_empty() {
            return None;
        }
        let n = harmonics.len() as f64;
        let phases: Vec<f64> = (1..=harmonics.len())
            .map(|i| {
                let i = i as f64;
                -PI * i * (i - 1.0) / n
            })
            .collect();
        let mut m = Multisine {
            amplitude,
            period_s,
            harmonics,
            phases,
            scale: 1.0,
        };
        // Normalise the peak over one period on a grid of 128 points per period of the highest
        // harmonic; the sampled maximum is within 0.1 % of the true one, and a 0.2 % margin
        // keeps the true peak at or below `amplitude`.
        let k_top = *m.harmonics.last().unwrap_or(&1) as usize;
        let samples = (k_top * 128).clamp(4096, 400_000);
        let mut peak: f64 = 0.0;
        for i in 0..samples {
            let t = period_s * i as f64 / samples as f64;
            peak = peak.max(m.unit_sum(t).abs());
        }
        m.scale = if peak > 0.0 {
            amplitude / (1.002 * peak)
        } else {
            0.0
        };
        Some(m)
    }

    fn unit_sum(&self, t: f64) -> f64 {
        let w0 = 2.0 * PI / self.period_s;
        self.harmonics
            .iter()
            .zip(&self.phases)
            .map(|(k, p)| (w0 * f64::from(*k) * t + p).sin())
            .sum()
    }

    /// Value at `t` seconds (periodic with `period_s`).
    pub fn value(&self, t: f64) -> f64 {
        self.scale * self.unit_sum(t)
    }

    /// The excited frequencies in Hz.
    pub fn frequencies_hz(&self) -> Vec<f64> {
        self.harmonics
            .iter()
            .map(|k| f64::from(*k) / self.period_s)
            .collect()
    }
}

/// A maximal-length pseudo-random binary sequence: a Fibonacci LFSR of `register_bits` bits,
/// started from a state derived from `seed`, clocked every `clock_period_s`; output `+amplitude`
/// for a 1 bit and `−amplitude` for a 0 bit. The sequence repeats after `2^bits − 1` clocks.
#[derive(Debug, Clone, PartialEq)]
pub struct Prbs {
    /// Level (rad or thrust fraction).
    pub amplitude: f64,
    /// Time between bit changes (s).
    pub clock_period_s: f64,
    /// Register length (5..=16 bits).
    pub register_bits: u32,
    /// The seed the start state came from (recorded for reproduction).
    pub seed: u64,
    bits: Vec<bool>,
}

/// Feedback taps (1-based bit positions) of maximal-length LFSRs, from the standard tables
/// (Xilinx XAPP052), indexed by register length.
fn lfsr_taps(bits: u32) -> Option<&'static [u32]> {
    Some(match bits {
        5 => &[5, 3],
        6 => &[6, 5],
        7 => &[7, 6],
        8 => &[8, 6, 5, 4],
        9 => &[9, 5],
        10 => &[10, 7],
        11 => &[11, 9],
        12 => &[12, 6, 4, 1],
        13 => &[13, 4, 3, 1],
        14 => &[14, 5, 3, 1],
        15 => &[15, 14],
        16 => &[16, 15, 13, 4],
        _ => return None,
    })
}

/// SplitMix64: turns a seed into well-mixed bits (used to pick the LFSR start state).
pub fn splitmix64(seed: u64) -> u64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Prbs {
    /// Build the sequence. Returns `None` for an unsupported `register_bits` (allowed 5..=16).
    pub fn new(amplitude: f64, clock_period_s: f64, register_bits: u32, seed: u64) -> Option<Self> {
        let taps = lfsr_taps(register_bits)?;
        let mask = (1u32 << register_bits) - 1;
        let mut state = (splitmix64(seed) as u32) & mask;
        if state == 0 {
            state = 1;
        }
        let len = mask as usize;
        let mut bits = Vec::with_capacity(len);
        for _ in 0..len {
            bits.push(state & 1 == 1);
            let fb = taps
                .iter()
                .fold(0u32, |acc, tap| acc ^ (state >> (register_bits - tap)) & 1);
            state = ((state >> 1) | (fb << (register_bits - 1))) & mask;
        }
        Some(Prbs {
            amplitude,
            clock_period_s,
            register_bits,
            seed,
            bits,
        })
    }

    /// Value at `t` seconds.
    pub fn value(&self, t: f64) -> f64 {
        let n = (t / self.clock_period_s).floor() as usize % self.bits.len();
        if self.bits[n] {
            self.amplitude
        } else {
            -self.amplitude
        }
    }

    /// Length of one period of the sequence in clocks (`2^bits − 1`).
    pub fn period_clocks(&self) -> usize {
        self.bits.len()
    }
}

/// Logarithmic chirp as in ArduPilot's `AP_Math/chirp.cpp`: the angular frequency rises
/// exponentially from `2π f_start` to `2π f_stop` over `record_s`, after `const_freq_s` at the
/// start frequency (two cycles of it by default); the output is windowed by a raised-cosine
/// fade-in over `fade_in_s` and fade-out over the last `fade_out_s`.
///
/// With `B = ln(ω_max/ω_min)` and `T = record_s − const_freq_s`:
/// `y = w(t) A sin(ω_min (t − t_c))` for `t ≤ t_c`, and
/// `y = w(t) A sin(ω_min T / B · (exp(B (t − t_c)/T) − 1))` for `t_c < t ≤ record_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct Chirp {
    /// Peak value (rad or thrust fraction).
    pub amplitude: f64,
    /// Start frequency, Hz.
    pub f_start_hz: f64,
    /// Stop frequency, Hz.
    pub f_stop_hz: f64,
    /// Total length of the chirp, s.
    pub record_s: f64,
    /// Fade-in time, s.
    pub fade_in_s: f64,
    /// Fade-out time, s.
    pub fade_out_s: f64,
    /// Time at constant start frequency before the sweep, s.
    pub const_freq_s: f64,
}

impl Chirp {
    /// Value at `t` seconds; zero after `record_s`.
    pub fn value(&self, t: f64) -> f64 {
        let record = self.record_s;
        if t <= 0.0 || t > record {
            return 0.0;
        }
        let window = if t <= self.fade_in_s {
            0.5 - 0.5 * (PI * t / self.fade_in_s).cos()
        } else if t <= record - self.fade_out_s {
            1.0
        } else {
            0.5 - 0.5 * (PI * (t - record) / self.fade_out_s + PI).cos()
        };
        let w_min = 2.0 * PI * self.f_start_hz;
        let w_max = 2.0 * PI * self.f_stop_hz;
        let b = (w_max / w_min).ln();
        let tc = self.const_freq_s;
        if t <= tc {
            window * self.amplitude * (w_min * t - w_min * tc).sin()
        } else {
            let span = record - tc;
            window
                * self.amplitude
                * ((w_min * span / b) * ((b * (t - tc) / span).exp() - 1.0)).sin()
        }
    }

    /// Instantaneous frequency at `t`, Hz.
    pub fn frequency_hz(&self, t: f64) -> f64 {
        if t <= self.const_freq_s {
            return self.f_start_hz;
        }
        let b = (self.f_stop_hz / self.f_start_hz).ln();
        let span = self.record_s - self.const_freq_s;
        self.f_start_hz * (b * (t.min(self.record_s) - self.const_freq_s) / span).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multisine_peak_is_amplitude_and_grids_are_disjoint() {
        let a = Multisine::new(0.1, 20.0, 0.1, 2.0, 0, 3).unwrap();
        let b = Multisine::new(0.1, 20.0, 0.1, 2.0, 1, 3).unwrap();
        for k in &a.harmonics {
            assert!(!b.harmonics.contains(k));
        }
        let n = 20_000;
        let mut peak: f64 = 0.0;
        let mut dot = 0.0;
        let mut ea = 0.0;
        for i in 0..n {
            let t = 20.0 * i as f64 / n as f64;
            peak = peak.max(a.value(t).abs());
            dot += a.value(t) * b.value(t);
            ea += a.value(t) * a.value(t);
        }
        assert!(peak <= 0.1 && peak > 0.099, "peak {peak}");
        assert!(dot.abs() / ea < 1e-6, "correlated: {}", dot / ea);
    }

    #[test]
    fn prbs_is_maximal_length_and_balanced() {
        let p = Prbs::new(1.0, 0.1, 9, 7).unwrap();
        assert_eq!(p.period_clocks(), 511);
        let ones = (0..511)
            .filter(|i| p.value(*i as f64 * 0.1 + 0.05) > 0.0)
            .count();
        assert_eq!(ones, 256, "a maximal-length sequence has 2^(n-1) ones");
        let q = Prbs::new(1.0, 0.1, 9, 8).unwrap();
        let differs = (0..511).any(|i| p.value(i as f64 * 0.1) != q.value(i as f64 * 0.1));
        assert!(differs, "different seeds give shifted sequences");
    }

    #[test]
    fn chirp_sweeps_from_start_to_stop() {
        let c = Chirp {
            amplitude: 1.0,
            f_start_hz: 0.5,
            f_stop_hz: 8.0,
            record_s: 30.0,
            fade_in_s: 3.0,
            fade_out_s: 1.0,
            const_freq_s: 4.0,
        };
        assert!((c.frequency_hz(2.0) - 0.5).abs() < 1e-12);
        assert!((c.frequency_hz(30.0) - 8.0).abs() < 1e-9);
        assert_eq!(c.value(31.0), 0.0);
        assert!(c.value(0.01).abs() < 1e-3, "fades in");
        let peak = (0..30_000).fold(0.0f64, |m, i| m.max(c.value(i as f64 * 1e-3).abs()));
        assert!(peak > 0.99 && peak <= 1.0);
    }

    #[test]
    fn three_two_one_one_has_zero_mean_over_its_length() {
        let s = Signal::ThreeTwoOneOne {
            amplitude: 1.0,
            unit_s: 0.5,
        };
        let n = 7000;
        let mean: f64 = (0..n)
            .map(|i| s.value(i as f64 * 3.5 / n as f64))
            .sum::<f64>()
            / n as f64;
        assert!((mean - 1.0 / 7.0).abs() < 1e-3);
        assert_eq!(s.value(3.6), 0.0);
    }

    #[test]
    fn ramp_envelope_rises_and_falls() {
        assert_eq!(ramp_envelope(-1.0, 10.0, 2.0), 0.0);
        assert_eq!(ramp_envelope(0.0, 10.0, 2.0), 0.0);
        assert!((ramp_envelope(1.0, 10.0, 2.0) - 0.5).abs() < 1e-12);
        assert_eq!(ramp_envelope(5.0, 10.0, 2.0), 1.0);
        assert!(ramp_envelope(9.999, 10.0, 2.0) < 1e-5);
    }
}
