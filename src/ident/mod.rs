//! The pure numeric core: multivariable fuzzy Takagi-Sugeno identification by Fuzzy C-Means
//! antecedents and batch fuzzy OKID/ERA consequents (Silveira Júnior, Costa, Torres; the paper in
//! `docs/` cites it). No tokio, no mavlink, no files, no clock: matrices in, matrices out.
//!
//! # Layout
//! - `fcm`: Fuzzy C-Means (eq. 6–10), seeded and deterministic
//! - `antecedent`: scheduling variables, normalisation, memberships γ (eq. 2–3)
//! - `okid`: batch fuzzy observer Markov parameters (eq. 17–22)
//! - `markov`: system Markov parameters from observer ones (eq. 23–24)
//! - `era`: fuzzy ERA (eq. 27–40), Hankel singular values for order choice
//! - `model`: FuzzyModel / StateSpace, one-step prediction and free-run simulation (eq. 1–5)
//! - `metrics`: VAF (eq. 44), fit % (NRMSE), RMSE, DaISy relative error
//! - `error`: one error variant per way user data or settings can be wrong
