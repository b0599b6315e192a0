//! One dataset's frequency-domain analysis: the measured response of every input→output pair,
//! the band of good coherence, the figures, the cross-axis coupling, a verdict per axis, and
//! the model's responses overlaid (what `mavid analyze` prints and the report draws).

use realfft::num_complex::Complex64;
use serde::Serialize;

use super::error::FreqError;
use super::figures::{
    coherent_band, response_figures, step_figures, step_response, ResponseFigures, StepFigures,
};
use super::response::{model_responses, state_space_response, ModelKind, OperatingPoint};
use super::spectra::{
    check_finite, composite, excited_lines, line_response, CompositeSettings, MeasuredResponse,
};
use crate::data::{Channel, Dataset};
use crate::ident::FuzzyModel;

/// The coherence above which a frequency counts as measured (γ² ≥ 0.6 marks the band).
pub const GOOD_COHERENCE: f64 = 0.6;
/// The coherence over which a model is compared with the measurement.
pub const COMPARE_COHERENCE: f64 = 0.8;

/// How the measured response is estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Estimator {
    /// Lines when the input is periodic (a multisine), composite Welch otherwise.
    #[default]
    Auto,
    /// Always composite Welch.
    Welch,
    /// Always the excited lines (an input without lines is reported as not informative).
    Lines,
}

/// Settings of [`analyze`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AnalyzeSettings {
    /// Estimator choice.
    pub estimator: Estimator,
    /// Welch windows in samples (default: [`CompositeSettings::for_samples`]).
    pub windows: Option<Vec<usize>>,
    /// Operating points for the fuzzy model (default: the rule centres).
    pub points: Vec<OperatingPoint>,
    /// The band the excitation meant to cover, Hz (a flight plan's), for the verdict.
    pub intended_band_hz: Option<(f64, f64)>,
    /// Step-response length, s (default 5).
    pub step_duration_s: Option<f64>,
}

/// A model's response on the measured grid, with its figures and its error against the
/// measurement.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelOverlay {
    /// Legend label (`model`, `rule 2`, `fuzzy at centre of rule 1`).
    pub label: String,
    /// Which model.
    pub kind: ModelKind,
    /// H(f) on the pair's grid.
    #[serde(skip)]
    pub h: Vec<Complex64>,
    /// Figures over the whole grid up to the model's Nyquist frequency.
    pub figures: ResponseFigures,
    /// Largest |Δ gain| against the measurement where γ² ≥ 0.8, dB.
    pub max_gain_error_db: Option<f64>,
    /// Largest |Δ phase| against the measurement where γ² ≥ 0.8, degrees.
    pub max_phase_error_deg: Option<f64>,
    /// Step response figures (on-axis pairs of stable models).
    pub step: Option<StepFigures>,
    /// The step response itself: (times s, values).
    #[serde(skip)]
    pub step_series: Option<(Vec<f64>, Vec<f64>)>,
}

/// One input→output pair.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairAnalysis {
    /// The input (setpoint).
    pub input: Channel,
    /// The output (measurement).
    pub output: Channel,
    /// True for the input's own axis (same position when inputs and outputs pair up).
    pub on_axis: bool,
    /// The measured response.
    #[serde(skip)]
    pub measured: MeasuredResponse,
    /// Estimator used: `composite-welch` or `lines`.
    pub estimator: &'static str,
    /// Longest run of frequencies with γ² ≥ 0.6, Hz.
    pub coherent_band_hz: Option<(f64, f64)>,
    /// Figures of the measured response over its coherent points.
    pub figures: ResponseFigures,
    /// The model's responses (empty without a model or when the model lacks the pair).
    pub models: Vec<ModelOverlay>,
}

/// The verdict on one excited axis: was it informative, and over which band.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AxisVerdict {
    /// Axis name (the output of the on-axis pair).
    pub axis: String,
    /// The input.
    pub input: String,
    /// True when the axis has a coherent band at least a factor 2 wide.
    pub informative: bool,
    /// The coherent band, Hz.
    pub band_hz: Option<(f64, f64)>,
    /// The verdict in words, e.g. `roll: coherent from 0.3 to 6 Hz`.
    pub text: String,
}

/// Cross-axis coupling: an input's response on another axis.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Coupling {
    /// The input.
    pub input: String,
    /// The off-axis output.
    pub output: String,
    /// Largest |H| of the pair over the input's on-axis coherent band, dB.
    pub peak_db: Option<f64>,
    /// Where, Hz.
    pub at_hz: Option<f64>,
    /// The same relative to the on-axis |H| at that frequency, dB (0 dB: as large as on-axis).
    pub relative_db: Option<f64>,
}

/// Everything [`analyze`] finds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Analysis {
    /// Sample time of the data, s.
    pub sample_time_s: f64,
    /// Samples analysed.
    pub samples: usize,
    /// One entry per input × output.
    pub pairs: Vec<PairAnalysis>,
    /// One verdict per input (its on-axis pair).
    pub axes: Vec<AxisVerdict>,
    /// Off-axis pairs.
    pub coupling: Vec<Coupling>,
    /// Remarks (model/data mismatches, estimator choices).
    pub notes: Vec<String>,
}

fn column(data: &Dataset, name: &str) -> Result<(Channel, Vec<f64>), FreqError> {
    let j = data
        .index_of(name)
        .ok_or_else(|| FreqError::MissingChannel(name.to_string()))?;
    let v: Vec<f64> = data.values.column(j).iter().copied().collect();
    check_finite(name, &v)?;
    Ok((data.channels[j].clone(), v))
}

/// The frequency-domain analysis of `inputs` → `outputs` of `data`, with `model`'s responses
/// overlaid where it has the pair. Inputs and outputs pair up on-axis by position when there
/// are as many of each, otherwise each input with the output it is most coherent with.
pub fn analyze(
    data: &Dataset,
    inputs: &[String],
    outputs: &[String],
    model: Option<&FuzzyModel>,
    s: &AnalyzeSettings,
) -> Result<Analysis, FreqError> {
    if inputs.is_empty() || outputs.is_empty() {
        return Err(FreqError::ModelMismatch(
            "an analysis needs at least one input and one output".into(),
        ));
    }
    let fs = 1.0 / data.sample_time;
    let n = data.len();
    let ins = inputs
        .iter()
        .map(|c| column(data, c))
        .collect::<Result<Vec<_>, _>>()?;
    let outs = outputs
        .iter()
        .map(|c| column(data, c))
        .collect::<Result<Vec<_>, _>>()?;
    let windows = CompositeSettings {
        windows: s
            .windows
            .clone()
            .unwrap_or_else(|| CompositeSettings::for_samples(n).windows),
        ..CompositeSettings::for_samples(n)
    };
    let lines: Vec<Option<Vec<usize>>> = ins
        .iter()
        .map(|(_, x)| match s.estimator {
            Estimator::Welch => None,
            _ => excited_lines(x),
        })
        .collect();
    let all_lines: Vec<usize> = lines.iter().flatten().flatten().copied().collect();
    let mut notes = Vec::new();
    let mut pairs = Vec::new();
    for (i, (ic, x)) in ins.iter().enumerate() {
        for (oc, y) in &outs {
            let (measured, estimator) = match (&lines[i], s.estimator) {
                (Some(l), _) => (line_response(x, y, fs, l, &all_lines)?, "lines"),
                (None, Estimator::Lines) => {
                    notes.push(format!(
                        "{}: no excited lines found; used composite Welch",
                        ic.name
                    ));
                    (composite(x, y, fs, &windows)?, "composite-welch")
                }
                (None, _) => (composite(x, y, fs, &windows)?, "composite-welch"),
            };
            let band = coherent_band(&measured.freq_hz, &measured.coherence, GOOD_COHERENCE);
            let trusted: Vec<bool> = measured
                .coherence
                .iter()
                .map(|g| *g >= GOOD_COHERENCE)
                .collect();
            pairs.push(PairAnalysis {
                input: ic.clone(),
                output: oc.clone(),
                on_axis: false,
                figures: response_figures(
                    &measured.freq_hz,
                    &for_figures(&measured, &measured.h, &trusted),
                    &trusted,
                ),
                measured,
                estimator,
                coherent_band_hz: band,
                models: Vec::new(),
            });
        }
    }
    mark_on_axis(&mut pairs, inputs.len(), outputs.len());
    if let Some(m) = model {
        if (m.sample_time - data.sample_time).abs() > 1e-9 * data.sample_time {
            notes.push(format!(
                "the model's sample time ({} s) differs from the data's ({} s); its response is that of its own sample time",
                m.sample_time, data.sample_time
            ));
        }
        overlay_model(&mut pairs, m, s, &mut notes);
    }
    let axes = verdicts(&pairs, &ins, s.intended_band_hz);
    let coupling = couplings(&pairs);
    Ok(Analysis {
        sample_time_s: data.sample_time,
        samples: n,
        pairs,
        axes,
        coupling,
        notes,
    })
}

/// The measured response smoothed for reading figures off it: gain (dB) and unwrapped phase
/// averaged over ±3 neighbouring trusted points (±0.075 decade on the default 40-per-decade
/// grid), so the −3 dB and phase crossings do not follow the estimate's ripple.
fn smoothed(h: &[Complex64], trusted: &[bool]) -> Vec<Complex64> {
    let idx: Vec<usize> = (0..h.len())
        .filter(|&k| trusted[k] && h[k].norm().is_finite() && h[k].norm() > 0.0)
        .collect();
    let sub: Vec<Complex64> = idx.iter().map(|&k| h[k]).collect();
    let mag: Vec<f64> = sub.iter().map(|v| super::figures::db(*v)).collect();
    let ph = super::figures::unwrapped_phase_deg(&sub);
    let mut out = h.to_vec();
    for (i, &k) in idx.iter().enumerate() {
        let (a, b) = (i.saturating_sub(3), (i + 4).min(idx.len()));
        let n = (b - a) as f64;
        let m = mag[a..b].iter().sum::<f64>() / n;
        let p = ph[a..b].iter().sum::<f64>() / n;
        out[k] = Complex64::from_polar(10f64.powf(m / 20.0), p.to_radians());
    }
    out
}

/// `h` (of the measured response `m`) as figures are read off it: smoothed for a Welch
/// estimate; as it is for lines, which are exact at their frequencies and may lie far apart.
fn for_figures(m: &MeasuredResponse, h: &[Complex64], trusted: &[bool]) -> Vec<Complex64> {
    match m.method {
        super::spectra::Method::Lines { .. } => h.to_vec(),
        _ => smoothed(h, trusted),
    }
}

fn mean_coherence(p: &PairAnalysis) -> f64 {
    let c = &p.measured.coherence;
    if c.is_empty() {
        0.0
    } else {
        c.iter().sum::<f64>() / c.len() as f64
    }
}

/// Pairs are input-major (r × m); mark each input's on-axis pair.
fn mark_on_axis(pairs: &mut [PairAnalysis], r: usize, m: usize) {
    for i in 0..r {
        let j = if r == m {
            i
        } else {
            (0..m)
                .max_by(|a, b| {
                    mean_coherence(&pairs[i * m + a]).total_cmp(&mean_coherence(&pairs[i * m + b]))
                })
                .unwrap_or(0)
        };
        pairs[i * m + j].on_axis = true;
    }
}

/// Axis name for the verdict: the output name.
fn axis_name(p: &PairAnalysis) -> String {
    p.output.name.clone()
}

fn hz(v: f64) -> String {
    if v >= 10.0 {
        format!("{v:.0}")
    } else if v >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// The verdict on each input's on-axis pair.
fn verdicts(
    pairs: &[PairAnalysis],
    ins: &[(Channel, Vec<f64>)],
    intended: Option<(f64, f64)>,
) -> Vec<AxisVerdict> {
    pairs
        .iter()
        .filter(|p| p.on_axis)
        .map(|p| {
            let x = &ins
                .iter()
                .find(|(c, _)| c.name == p.input.name)
                .map(|(_, v)| v.clone())
                .unwrap_or_default();
            verdict(p, x, intended)
        })
        .collect()
}

/// True when the band of good coherence reaches the axis's dynamics: over it the measured gain
/// falls 3 dB below its low-frequency value or the phase lags by 45° or more. A band where the
/// output just follows its setpoint (a pilot's slow stick inputs) says nothing about them.
fn shows_dynamics(p: &PairAnalysis, band: (f64, f64)) -> bool {
    let m = &p.measured;
    let idx: Vec<usize> = (0..m.freq_hz.len())
        .filter(|&k| (band.0..=band.1).contains(&m.freq_hz[k]) && m.h[k].norm() > 0.0)
        .collect();
    let h = for_figures(
        m,
        &idx.iter().map(|&k| m.h[k]).collect::<Vec<_>>(),
        &vec![true; idx.len()],
    );
    let (Some(first), true) = (h.first(), h.len() >= 3) else {
        return false;
    };
    let ref_db = super::figures::db(*first);
    let ph = super::figures::unwrapped_phase_deg(&h);
    h.iter().any(|v| super::figures::db(*v) <= ref_db - 3.0)
        || ph.iter().any(|p| *p - ph[0] <= -45.0)
}

fn verdict(p: &PairAnalysis, x: &[f64], intended: Option<(f64, f64)>) -> AxisVerdict {
    let axis = axis_name(p);
    let (lo, hi) = x
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    let constant = hi - lo <= 1e-9 * (1.0 + hi.abs().max(lo.abs())) || hi < lo;
    let band = p.coherent_band_hz;
    let (informative, text) = if constant {
        (
            false,
            format!("{axis}: not informative — {} is constant", p.input.name),
        )
    } else {
        match band {
            None => (
                false,
                format!("{axis}: not informative — no frequency with coherence ≥ {GOOD_COHERENCE}"),
            ),
            Some((a, b)) if b < 2.0 * a => (
                false,
                format!(
                    "{axis}: not informative — coherent only from {} to {} Hz",
                    hz(a),
                    hz(b)
                ),
            ),
            Some((a, b)) if !shows_dynamics(p, (a, b)) => (
                false,
                format!(
                    "{axis}: not informative — coherent from {} to {} Hz, where it only follows its setpoint \
                     (less than 3 dB and 45° lost): excite up to its bandwidth",
                    hz(a),
                    hz(b)
                ),
            ),
            Some((a, b)) => {
                let mut t = format!("{axis}: coherent from {} to {} Hz", hz(a), hz(b));
                if let Some((ia, ib)) = intended {
                    if b < 0.8 * ib {
                        t = format!(
                            "{t}; not excited above {} Hz — fly longer or raise the amplitude",
                            hz(b)
                        );
                    } else if a > 1.5 * ia {
                        t = format!("{t}; not excited below {} Hz — fly longer", hz(a));
                    }
                }
                (true, t)
            }
        }
    };
    AxisVerdict {
        axis,
        input: p.input.name.clone(),
        informative,
        band_hz: band,
        text,
    }
}

/// Off-axis pairs: their peak |H| over the input's on-axis coherent band.
fn couplings(pairs: &[PairAnalysis]) -> Vec<Coupling> {
    pairs
        .iter()
        .filter(|p| !p.on_axis)
        .map(|p| {
            let on = pairs
                .iter()
                .find(|q| q.on_axis && q.input.name == p.input.name);
            let band = on.and_then(|q| q.coherent_band_hz);
            let best = band.and_then(|(a, b)| {
                (0..p.measured.freq_hz.len())
                    .filter(|&k| (a..=b).contains(&p.measured.freq_hz[k]))
                    .max_by(|&j, &k| p.measured.h[j].norm().total_cmp(&p.measured.h[k].norm()))
            });
            let peak = best.map(|k| super::figures::db(p.measured.h[k]));
            let rel = best.and_then(|k| {
                let on = on?;
                let r = super::figures::db(p.measured.h[k])
                    - super::figures::db(*on.measured.h.get(k)?);
                r.is_finite().then_some(r)
            });
            Coupling {
                input: p.input.name.clone(),
                output: p.output.name.clone(),
                peak_db: peak.filter(|v| v.is_finite()),
                at_hz: best.map(|k| p.measured.freq_hz[k]),
                relative_db: rel,
            }
        })
        .collect()
}

/// Wrapped phase difference of two responses, degrees in (−180, 180].
fn phase_diff_deg(a: Complex64, b: Complex64) -> f64 {
    (a / b).arg().to_degrees()
}

/// Put the model's responses on every pair it has.
fn overlay_model(
    pairs: &mut [PairAnalysis],
    model: &FuzzyModel,
    s: &AnalyzeSettings,
    notes: &mut Vec<String>,
) {
    let dt = model.sample_time;
    let responses = model_responses(model, &s.points);
    let mut matched = 0;
    for p in pairs.iter_mut() {
        let (Some(i), Some(j)) = (
            model.inputs.iter().position(|c| c.name == p.input.name),
            model.outputs.iter().position(|c| c.name == p.output.name),
        ) else {
            continue;
        };
        matched += 1;
        for r in &responses {
            let h: Vec<Complex64> = state_space_response(&r.state_space, dt, &p.measured.freq_hz)
                .iter()
                .map(|m| m[(j, i)])
                .collect();
            let ok: Vec<bool> = h.iter().map(|v| v.norm().is_finite()).collect();
            let good: Vec<usize> = (0..h.len())
                .filter(|&k| p.measured.coherence[k] >= COMPARE_COHERENCE && ok[k])
                .collect();
            let gain_err = good
                .iter()
                .map(|&k| (super::figures::db(h[k]) - super::figures::db(p.measured.h[k])).abs())
                .fold(None, |a: Option<f64>, v| Some(a.map_or(v, |a| a.max(v))));
            let phase_err = good
                .iter()
                .map(|&k| phase_diff_deg(h[k], p.measured.h[k]).abs())
                .fold(None, |a: Option<f64>, v| Some(a.map_or(v, |a| a.max(v))));
            let (step, series) = if p.on_axis {
                let (t, y) =
                    step_response(&r.state_space, dt, i, j, s.step_duration_s.unwrap_or(5.0));
                (step_figures(&r.state_space, dt, i, j, &t, &y), Some((t, y)))
            } else {
                (None, None)
            };
            p.models.push(ModelOverlay {
                label: r.label.clone(),
                kind: r.kind.clone(),
                figures: response_figures(&p.measured.freq_hz, &h, &ok),
                h,
                max_gain_error_db: gain_err,
                max_phase_error_deg: phase_err,
                step,
                step_series: series,
            });
        }
    }
    if matched == 0 {
        notes.push(
            "the model has none of the analysed input→output pairs; no model response is shown"
                .into(),
        );
    }
}
