//! Rule antecedents: scheduling variables, their normalisation and the normalised activations
//! γ^i(z_k) of the rules (paper eq. 2–3), with memberships of new samples from the stored FCM
//! centres (eq. 7).
//!
//! Two structures:
//! - **per-variable** (the paper, §3.1): each antecedent vector z^j is clustered on its own into
//!   c fuzzy sets, ordered by the first coordinate of their centre; rule i is
//!   "z^1 is F_1^i and … and z^p is F_p^i" with the product t-norm (eq. 2), normalised by eq. 3.
//! - **joint**: one clustering of the stacked vector; its memberships are the activations.
//!
//! Every antecedent variable is z-scored with the training mean and standard deviation before
//! clustering; the scaling is stored and applied to new samples.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::error::{IdentError, Result};
use super::fcm::{
    fuzzy_c_means, memberships_from_d2_only, point_memberships_only, Exponent, FcmSettings,
};
use super::gk::{gk_distance2, gustafson_kessel};
use super::pfcm::possibilistic_fcm;
use super::serde_rowmajor;

/// How the rule activations are built from the antecedent variables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AntecedentStructure {
    /// One FCM per antecedent vector z^j, rules = product of the i-th sets (paper eq. 2).
    PerVariable,
    /// One FCM on the stacked antecedent vector; memberships are the activations.
    Joint,
    /// No antecedent: a single rule with activation 1 (the linear OKID/ERA baseline).
    Linear,
}

/// The clustering that builds the fuzzy sets of an antecedent vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Clustering {
    /// Fuzzy C-Means (paper eq. 6–10): Euclidean distances, round fuzzy sets.
    #[default]
    Fcm,
    /// Gustafson–Kessel ([`super::gk`]): every fuzzy set has its own norm (an ellipsoid of unit
    /// volume fitted to its fuzzy covariance).
    Gk,
    /// Possibilistic FCM ([`super::pfcm`], the paper's §4 suggestion): centres weighted by
    /// membership and typicality, so points far from every cluster pull them less; the fuzzy
    /// sets are round as with FCM.
    Pfcm,
}

impl Clustering {
    /// "fcm", "gk" or "pfcm".
    pub fn as_str(self) -> &'static str {
        match self {
            Clustering::Fcm => "fcm",
            Clustering::Gk => "gk",
            Clustering::Pfcm => "pfcm",
        }
    }
}

/// One antecedent vector z^j: its variables, their z-score scaling and its fuzzy sets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AntecedentGroup {
    /// Channel names of the components of z^j, in order.
    pub variables: Vec<String>,
    /// Training mean of each variable (same units as the channel).
    pub mean: Vec<f64>,
    /// Training standard deviation of each variable (same units); z-score = (z − mean)/scale.
    pub scale: Vec<f64>,
    /// Cluster centres in z-scored coordinates, one row per fuzzy set (c × p_j).
    #[serde(with = "serde_rowmajor")]
    pub centres: DMatrix<f64>,
    /// Gustafson–Kessel norm matrices A_i (p_j × p_j, row-major, z-scored coordinates), one per
    /// fuzzy set in the order of `centres`; empty for FCM (Euclidean distances).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub norms: Vec<Vec<f64>>,
    /// Clustering iterations used (GK and PFCM: after their FCM start).
    pub iterations: usize,
    /// True when FCM converged before its iteration cap.
    pub converged: bool,
}

/// The antecedent of a fuzzy TS model: everything needed to compute γ^i(z_k) for new samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Antecedent {
    /// Structure (per-variable, joint or linear).
    pub structure: AntecedentStructure,
    /// Number of rules R.
    pub rules: usize,
    /// Fuzziness η used by eq. 7 for new samples.
    pub fuzziness: f64,
    /// The clustering the fuzzy sets came from (FCM for models written before GK existed).
    #[serde(default)]
    pub clustering: Clustering,
    /// The antecedent vectors (one for joint, p for per-variable, none for linear).
    pub groups: Vec<AntecedentGroup>,
}

impl Antecedent {
    /// The single-rule antecedent of the linear baseline.
    pub fn linear() -> Self {
        Self {
            structure: AntecedentStructure::Linear,
            rules: 1,
            fuzziness: 2.0,
            clustering: Clustering::Fcm,
            groups: Vec::new(),
        }
    }

    /// Fit the antecedent: `groups[j]` holds z^j for every training sample as an N × p_j matrix
    /// (samples are rows) with `names[j]` its variable names. `structure` must be per-variable or
    /// joint (joint takes exactly one group), `clustering` FCM or Gustafson–Kessel. Returns the
    /// fitted antecedent.
    pub fn fit(
        structure: AntecedentStructure,
        groups: &[DMatrix<f64>],
        names: &[Vec<String>],
        fcm: &FcmSettings,
        normalise: bool,
        clustering: Clustering,
    ) -> Result<Self> {
        if structure == AntecedentStructure::Linear {
            return Ok(Self::linear());
        }
        fcm.validate()?;
        if groups.is_empty() || groups.len() != names.len() {
            return Err(IdentError::InvalidSetting(
                "the antecedent needs at least one variable".into(),
            ));
        }
        if structure == AntecedentStructure::Joint && groups.len() != 1 {
            return Err(IdentError::InvalidSetting(
                "a joint antecedent has exactly one group of variables".into(),
            ));
        }
        let mut out = Vec::with_capacity(groups.len());
        for (z, vars) in groups.iter().zip(names) {
            out.push(fit_group(z, vars, fcm, normalise, clustering)?);
        }
        Ok(Self {
            structure,
            rules: fcm.clusters,
            fuzziness: fcm.fuzziness,
            clustering,
            groups: out,
        })
    }

    /// Total number of antecedent values a sample needs: the groups' variables concatenated
    /// (a variable that appears in two groups appears twice).
    pub fn flat_len(&self) -> usize {
        self.groups.iter().map(|g| g.variables.len()).sum()
    }

    /// The groups' variable names concatenated, in the order [`Self::activations`] expects.
    pub fn flat_variables(&self) -> Vec<String> {
        self.groups
            .iter()
            .flat_map(|g| g.variables.iter().cloned())
            .collect()
    }

    /// Memberships (eq. 7) of raw (not normalised) values `z` of group `group` in its c fuzzy
    /// sets, written to `out` (length c).
    pub fn group_memberships(&self, group: usize, z: &[f64], out: &mut [f64]) -> Result<()> {
        let g = self.groups.get(group).ok_or_else(|| {
            IdentError::DimensionMismatch(format!("antecedent has no group {group}"))
        })?;
        if z.len() != g.variables.len() || out.len() != self.rules {
            return Err(IdentError::DimensionMismatch(format!(
                "group {group} takes {} values and gives {} memberships",
                g.variables.len(),
                self.rules
            )));
        }
        let centres = g.centres.transpose();
        let zn: Vec<f64> = z
            .iter()
            .zip(g.mean.iter().zip(&g.scale))
            .map(|(v, (m, s))| (v - m) / s)
            .collect();
        let mut d2 = vec![0.0; self.rules];
        let mut diff = vec![0.0; zn.len()];
        group_memberships_of(
            g,
            &centres,
            Exponent::new(self.fuzziness),
            &zn,
            out,
            &mut d2,
            &mut diff,
        );
        Ok(())
    }

    /// Prepared evaluator (centres transposed once) for many samples.
    pub fn evaluator(&self) -> ActivationEvaluator<'_> {
        let widest = self
            .groups
            .iter()
            .map(|g| g.variables.len())
            .max()
            .unwrap_or(0);
        ActivationEvaluator {
            ante: self,
            exponent: Exponent::new(self.fuzziness),
            centres: self.groups.iter().map(|g| g.centres.transpose()).collect(),
            zbuf: vec![0.0; widest],
            mbuf: vec![0.0; self.rules],
            d2buf: vec![0.0; self.rules],
            diffbuf: vec![0.0; widest],
        }
    }

    /// Normalised rule activations γ^i(z_k) (eq. 2–3) for one sample given its flat antecedent
    /// values `z` (see [`Self::flat_variables`]); writes R values summing to one into `out`.
    pub fn activations(&self, z: &[f64], out: &mut [f64]) {
        self.evaluator().activations(z, out);
    }

    /// Activations of many samples: `z` is N × flat_len (samples are rows); returns R × N
    /// (column k = Γ_k).
    pub fn activations_matrix(&self, z: &DMatrix<f64>) -> DMatrix<f64> {
        let n = z.nrows();
        let mut ev = self.evaluator();
        let mut out = DMatrix::zeros(self.rules, n);
        let mut row = vec![0.0; z.ncols()];
        let mut g = vec![0.0; self.rules];
        for k in 0..n {
            for (j, r) in row.iter_mut().enumerate() {
                *r = z[(k, j)];
            }
            ev.activations(&row, &mut g);
            out.column_mut(k).copy_from_slice(&g);
        }
        out
    }
}

/// Evaluates γ(z) for many samples without re-allocating (see [`Antecedent::evaluator`]).
#[derive(Debug)]
pub struct ActivationEvaluator<'a> {
    ante: &'a Antecedent,
    /// The membership exponent of the fuzziness, computed once.
    exponent: Exponent,
    centres: Vec<DMatrix<f64>>,
    zbuf: Vec<f64>,
    mbuf: Vec<f64>,
    d2buf: Vec<f64>,
    diffbuf: Vec<f64>,
}

/// Memberships of the z-scored values `zn` of group `g` (centres transposed: p × c) in its
/// fuzzy sets: Euclidean distances for FCM, the stored norms for Gustafson–Kessel.
fn group_memberships_of(
    g: &AntecedentGroup,
    centres_t: &DMatrix<f64>,
    exponent: Exponent,
    zn: &[f64],
    out: &mut [f64],
    d2: &mut [f64],
    diff: &mut [f64],
) {
    if g.norms.is_empty() {
        point_memberships_only(centres_t, exponent, zn, out);
        return;
    }
    let p = zn.len();
    let cs = centres_t.as_slice();
    for (i, (d, a)) in d2.iter_mut().zip(&g.norms).enumerate() {
        // Row-major and symmetric: the same slice serves as column-major.
        *d = gk_distance2(a, &cs[i * p..(i + 1) * p], zn, &mut diff[..p]);
    }
    let c = d2.len();
    out[..c].copy_from_slice(d2);
    memberships_from_d2_only(exponent, &mut out[..c]);
}

impl ActivationEvaluator<'_> {
    /// γ(z) for one sample (flat raw antecedent values), eq. 2–3, into `out` (length R).
    pub fn activations(&mut self, z: &[f64], out: &mut [f64]) {
        let r = self.ante.rules;
        if self.ante.groups.is_empty() {
            out.iter_mut().take(r).for_each(|o| *o = 1.0 / r as f64);
            return;
        }
        out.iter_mut().take(r).for_each(|o| *o = 1.0);
        let mut offset = 0;
        for (g, centres) in self.ante.groups.iter().zip(&self.centres) {
            let p = g.variables.len();
            for q in 0..p {
                self.zbuf[q] = (z[offset + q] - g.mean[q]) / g.scale[q];
            }
            offset += p;
            group_memberships_of(
                g,
                centres,
                self.exponent,
                &self.zbuf[..p],
                &mut self.mbuf,
                &mut self.d2buf,
                &mut self.diffbuf,
            );
            // product t-norm (eq. 2)
            for (o, m) in out.iter_mut().zip(&self.mbuf) {
                *o *= m;
            }
        }
        let sum: f64 = out.iter().take(r).sum();
        if sum > 0.0 && sum.is_finite() {
            out.iter_mut().take(r).for_each(|o| *o /= sum);
        } else {
            // Every product underflowed: no rule is preferred.
            out.iter_mut().take(r).for_each(|o| *o = 1.0 / r as f64);
        }
    }
}

fn fit_group(
    z: &DMatrix<f64>,
    vars: &[String],
    fcm: &FcmSettings,
    normalise: bool,
    clustering: Clustering,
) -> Result<AntecedentGroup> {
    let (n, p) = z.shape();
    if p != vars.len() || p == 0 {
        return Err(IdentError::DimensionMismatch(format!(
            "antecedent group has {p} columns and {} names",
            vars.len()
        )));
    }
    let mut mean = Vec::with_capacity(p);
    let mut scale = Vec::with_capacity(p);
    for (q, name) in vars.iter().enumerate() {
        let col = z.column(q);
        let m = col.mean();
        let var = col.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n.max(1) as f64;
        let sd = var.sqrt();
        if sd.is_nan() || sd <= 1e-12 * m.abs().max(1e-300) || !sd.is_finite() {
            return Err(IdentError::ConstantChannel {
                channel: name.clone(),
                value: m,
                context: "the antecedent training data".into(),
                why: "its z-score is undefined and it cannot separate rules".into(),
            });
        }
        if normalise {
            mean.push(m);
            scale.push(sd);
        } else {
            mean.push(0.0);
            scale.push(1.0);
        }
    }
    // p × N points, columns are samples.
    let mut pts = DMatrix::zeros(p, n);
    for k in 0..n {
        for q in 0..p {
            pts[(q, k)] = (z[(k, q)] - mean[q]) / scale[q];
        }
    }
    let (res_centres, res_norms, iterations, converged) = match clustering {
        Clustering::Fcm => {
            let r = fuzzy_c_means(&pts, fcm)?;
            (r.centres, Vec::new(), r.iterations, r.converged)
        }
        Clustering::Gk => {
            let r = gustafson_kessel(&pts, fcm)?;
            (r.centres, r.norms, r.iterations, r.converged)
        }
        Clustering::Pfcm => {
            let r = possibilistic_fcm(&pts, fcm)?;
            (r.centres, Vec::new(), r.iterations, r.converged)
        }
    };
    // Order the fuzzy sets by the first coordinate of their centres (deterministic pairing).
    let c = res_centres.ncols();
    let mut order: Vec<usize> = (0..c).collect();
    order.sort_by(|&a, &b| {
        let (va, vb) = (res_centres.column(a), res_centres.column(b));
        va.iter()
            .zip(vb.iter())
            .map(|(x, y)| x.total_cmp(y))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let mut centres = DMatrix::zeros(c, p);
    for (row, &i) in order.iter().enumerate() {
        for q in 0..p {
            centres[(row, q)] = res_centres[(q, i)];
        }
    }
    // Norms in the same order, row-major (they are symmetric).
    let norms = order
        .iter()
        .filter_map(|&i| res_norms.get(i))
        .map(|a: &DMatrix<f64>| a.transpose().as_slice().to_vec())
        .collect();
    Ok(AntecedentGroup {
        variables: vars.to_vec(),
        mean,
        scale,
        centres,
        norms,
        iterations,
        converged,
    })
}
