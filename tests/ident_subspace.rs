//! Subspace identification (N4SID, PO-MOESP, CVA; `ident::subspace`) on the DaISy sets against
//! the published figures of Favoreel et al., *Subspace model identification of MIMO
//! processes*, SLICOT Working Note 1998-6, Table 4 (the table of ../shared/data/README.md).
//!
//! Protocol of the README: each channel's mean over the whole file removed, identification on
//! the first part, a free run from the inputs alone over the validation part, error
//! % = 100·(1/m)·Σ_i ‖y_i − ŷ_i‖/‖y_i‖, block rows i and order n chosen on the validation part
//! (as the published table is). The report does not say how the initial state was set, so the
//! free run starts from x₀ = 0 at the start of the validation part and from x₀ estimated on it
//! (`subspace::estimate_x0`). Skipped when ../shared/data/daisy is absent.

use mavid::data::Dataset;
use mavid::experiments::daisy;
use mavid::ident::subspace::{self, SubspaceMethod};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

#[path = "common/skip.rs"]
mod skip;

/// How our best figure (x₀ estimated on the validation part) relates to the published one.
#[derive(Clone, Copy, Debug)]
enum Outcome {
    /// Within [`REPRODUCED`] points of it.
    Reproduced,
    /// Lower than it by more than [`REPRODUCED`] points.
    Better,
    /// Higher than it by more than [`REPRODUCED`] points, but by at most this many.
    Worse(f64),
}
use Outcome::{Better, Reproduced, Worse};

/// "Within about one point".
const REPRODUCED: f64 = 1.0;

/// A DaISy set: file, inputs, identification samples, validation samples, published
/// (N4SID, MOESP, CVA) error % and how ours compares (measured with [`BLOCK_ROWS`]).
/// ball_and_beam is validated on its identification data.
struct Set {
    file: &'static str,
    r: usize,
    n_id: usize,
    n_val: usize,
    published: [f64; 3],
    outcome: [Outcome; 3],
}

const SETS: [Set; 10] = [
    set(
        "ball_and_beam.csv",
        1,
        1000,
        1000,
        [74.92, 72.35, 100.00],
        [Better; 3],
    ),
    set(
        "cd_player_arm.csv",
        2,
        1500,
        548,
        [23.57, 18.00, 19.68],
        [Better, Worse(4.0), Reproduced],
    ),
    set("cstr.csv", 1, 3000, 979, [55.84, 55.61, 55.65], [Better; 3]),
    set(
        "dryer.csv",
        1,
        750,
        250,
        [7.89, 7.90, 7.51],
        [Reproduced, Reproduced, Worse(2.0)],
    ),
    set(
        "dryer2.csv",
        3,
        600,
        267,
        [49.47, 50.38, 49.23],
        [Better; 3],
    ),
    set(
        "evaporator.csv",
        3,
        5000,
        1305,
        [42.92, 37.42, 43.03],
        [Better; 3],
    ),
    set(
        "heat_exchanger.csv",
        1,
        3000,
        1000,
        [32.57, 32.84, 32.59],
        [Better; 3],
    ),
    set(
        "ph_neutralization.csv",
        2,
        1500,
        501,
        [100.00, 100.00, 100.00],
        [Better; 3],
    ),
    set(
        "robot_arm.csv",
        1,
        800,
        224,
        [3.53, 3.95, 5.78],
        [Reproduced, Reproduced, Better],
    ),
    set(
        "thermic_wall.csv",
        2,
        1000,
        680,
        [14.92, 14.84, 14.82],
        [Reproduced; 3],
    ),
];

const fn set(
    file: &'static str,
    r: usize,
    n_id: usize,
    n_val: usize,
    published: [f64; 3],
    outcome: [Outcome; 3],
) -> Set {
    Set {
        file,
        r,
        n_id,
        n_val,
        published,
        outcome,
    }
}

/// Block rows tried (the published table minimises over i as well). A coarse grid keeps the
/// run short; the outcomes above were measured with it (every i of 5..=20 lowers some figures).
const BLOCK_ROWS: [usize; 4] = [5, 10, 15, 20];
/// The sets a debug-profile build checks (the mavid crate is not optimised there, and the
/// whole table takes minutes): the small ones, among them the three reproduced ones. The
/// release profile (`scripts/test`) checks all ten in seconds.
const DEBUG_SETS: [&str; 4] = [
    "ball_and_beam.csv",
    "dryer.csv",
    "robot_arm.csv",
    "thermic_wall.csv",
];

/// Orders tried: 1 ..= MAX_ORDER.
const MAX_ORDER: usize = 10;

/// The best figure over the grid and where it was found.
#[derive(Clone, Copy, Debug)]
struct Best {
    error_pct: f64,
    block_rows: usize,
    order: usize,
}

impl Best {
    const NONE: Best = Best {
        error_pct: f64::INFINITY,
        block_rows: 0,
        order: 0,
    };
    fn offer(&mut self, error_pct: f64, block_rows: usize, order: usize) {
        if error_pct < self.error_pct {
            *self = Best {
                error_pct,
                block_rows,
                order,
            };
        }
    }
}

/// DaISy error % of `yhat` against `y`: 100·(1/m)·Σ_i ‖y_i − ŷ_i‖/‖y_i‖.
fn error_pct(y: &DMatrix<f64>, yhat: &DMatrix<f64>) -> f64 {
    let m = y.ncols();
    let sum: f64 = (0..m)
        .map(|c| (y.column(c) - yhat.column(c)).norm() / y.column(c).norm())
        .sum();
    100.0 * sum / m as f64
}

fn load(dir: &std::path::Path, s: &Set) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut data: Dataset = mavid::data::csv::read_csv(&dir.join(s.file), Some(1.0)).unwrap();
    if let Some(k) = data.index_of("k") {
        data.channels.remove(k);
        data.values = data.values.clone().remove_column(k);
    }
    daisy::remove_means(&mut data);
    let r = s.r;
    let u = data.values.columns(0, r).into_owned();
    let y = data.values.columns(r, data.values.ncols() - r).into_owned();
    (u, y)
}

/// Best validation errors of one set per method and start: [x₀ = 0 at the start of the
/// validation part, x₀ estimated on it, the run from the start of the file from the initial
/// state fitted with B and D].
fn grid(dir: &std::path::Path, s: &Set, block_rows: &[usize]) -> [[Best; 3]; 3] {
    let (u, y) = load(dir, s);
    let from = if s.n_val == s.n_id { 0 } else { s.n_id };
    let (u_id, y_id) = (
        u.rows(0, s.n_id).into_owned(),
        y.rows(0, s.n_id).into_owned(),
    );
    let (u_val, y_val) = (
        u.rows(from, s.n_val).into_owned(),
        y.rows(from, s.n_val).into_owned(),
    );
    let u_all = u.rows(0, from + s.n_val).into_owned();
    let mut best = [[Best::NONE; 3]; 3];
    for &i in block_rows {
        let first = subspace::decompose(&u_id, &y_id, SubspaceMethod::N4sid, i).unwrap();
        for (mi, method) in SubspaceMethod::ALL.into_iter().enumerate() {
            let dec = first.with_method(method).unwrap();
            let orders: Vec<usize> = (1..=MAX_ORDER.min(dec.max_order())).collect();
            let errors: Vec<[Option<f64>; 3]> = orders
                .par_iter()
                .map(|&n| validation_errors(&dec, n, &u_val, &y_val, &u_all, from))
                .collect();
            for (n, e) in orders.iter().zip(errors) {
                for (k, e) in e.iter().enumerate() {
                    if let Some(e) = e {
                        best[mi][k].offer(*e, i, *n);
                    }
                }
            }
        }
    }
    best
}

/// Validation error % of the model of order `n` per start (as [`grid`]); `None` where the
/// realization or the free run failed.
fn validation_errors(
    dec: &subspace::SubspaceDecomposition,
    n: usize,
    u_val: &DMatrix<f64>,
    y_val: &DMatrix<f64>,
    u_all: &DMatrix<f64>,
    from: usize,
) -> [Option<f64>; 3] {
    let Ok((ss, x0_id)) = dec.realize_with_initial_state(n) else {
        return [None; 3];
    };
    let run = |x0: &DVector<f64>| subspace::simulate(&ss, x0, u_val).ok();
    let zero = run(&DVector::zeros(n)).map(|sim| error_pct(y_val, &sim));
    let estimated = subspace::estimate_x0(&ss, u_val, y_val)
        .ok()
        .and_then(|x0| run(&x0))
        .map(|sim| error_pct(y_val, &sim));
    let from_start = subspace::simulate(&ss, &x0_id, u_all)
        .ok()
        .map(|sim| error_pct(y_val, &sim.rows(from, y_val.nrows()).into_owned()));
    [zero, estimated, from_start]
}

#[test]
fn daisy_table_4_of_the_slicot_working_note() {
    let Some(dir) = daisy::daisy_dir(None) else {
        skip::skip(
            "ident_subspace/daisy_table_4_of_the_slicot_working_note",
            "no ../shared/data/daisy (set MAVID_SHARED_DATA)",
        );
        return;
    };
    println!(
        "set method published | x0 zero (i, n) | x0 estimated (i, n) | from file start (i, n)"
    );
    let mut failures = Vec::new();
    for s in &SETS {
        if cfg!(debug_assertions) && !DEBUG_SETS.contains(&s.file) {
            println!(
                "{}: not checked in a debug build (slow there; the release run checks it)",
                s.file
            );
            continue;
        }
        let best = grid(&dir, s, &BLOCK_ROWS);
        for (mi, method) in SubspaceMethod::ALL.into_iter().enumerate() {
            let cell = |b: Best| format!("{:.2} ({}, {})", b.error_pct, b.block_rows, b.order);
            println!(
                "{} {method} {:.2} | {} | {} | {}",
                s.file,
                s.published[mi],
                cell(best[mi][0]),
                cell(best[mi][1]),
                cell(best[mi][2])
            );
            let (ours, published) = (best[mi][1].error_pct, s.published[mi]);
            let diff = ours - published;
            let holds = match s.outcome[mi] {
                Reproduced => diff.abs() <= REPRODUCED,
                Better => diff < -REPRODUCED,
                Worse(bound) => diff > REPRODUCED && diff <= bound,
            };
            if !holds {
                failures.push(format!(
                    "{} {method}: {ours:.2} % against the published {published:.2} % is not {:?}",
                    s.file, s.outcome[mi]
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
