//! Serde helpers: a `DMatrix<f64>` as row-major nested arrays `[[a11, a12], [a21, a22]]`, so that
//! model files are readable by other people's scripts (not nalgebra's internal layout).
//! A 0 × k matrix is written as `[]` and read back as 0 × 0.

use nalgebra::DMatrix;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Serialize `m` as a list of rows.
pub fn serialize<S: Serializer>(m: &DMatrix<f64>, s: S) -> Result<S::Ok, S::Error> {
    let rows: Vec<Vec<f64>> = (0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect())
        .collect();
    rows.serialize(s)
}

/// Deserialize a list of equally long rows.
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<DMatrix<f64>, D::Error> {
    let rows: Vec<Vec<f64>> = Vec::deserialize(d)?;
    let nrows = rows.len();
    let ncols = rows.first().map_or(0, |r| r.len());
    if rows.iter().any(|r| r.len() != ncols) {
        return Err(serde::de::Error::custom(
            "matrix rows have different lengths",
        ));
    }
    Ok(DMatrix::from_fn(nrows, ncols, |i, j| rows[i][j]))
}

/// The same for a list of matrices.
pub mod vec {
    use super::*;

    /// Serialize each matrix as a list of rows.
    pub fn serialize<S: Serializer>(ms: &[DMatrix<f64>], s: S) -> Result<S::Ok, S::Error> {
        let all: Vec<Vec<Vec<f64>>> = ms
            .iter()
            .map(|m| {
                (0..m.nrows())
                    .map(|i| m.row(i).iter().copied().collect())
                    .collect()
            })
            .collect();
        all.serialize(s)
    }

    /// Deserialize a list of row lists.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<DMatrix<f64>>, D::Error> {
        let all: Vec<Vec<Vec<f64>>> = Vec::deserialize(d)?;
        all.into_iter()
            .map(|rows| {
                let nrows = rows.len();
                let ncols = rows.first().map_or(0, |r| r.len());
                if rows.iter().any(|r| r.len() != ncols) {
                    return Err(serde::de::Error::custom(
                        "matrix rows have different lengths",
                    ));
                }
                Ok(DMatrix::from_fn(nrows, ncols, |i, j| rows[i][j]))
            })
            .collect()
    }
}
