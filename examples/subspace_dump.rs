//! mavid's subspace identification of one DaISy set as JSON, for the independent numpy check
//! `scripts/checks/moesp_numpy.py` (not a user command).
//!
//! Usage: `subspace_dump FILE.csv INPUTS N_ID FROM N_VAL METHOD BLOCK_ROWS ORDER`
//!
//! The CSV has the DaISy header `k,u1..ur,y1..ym`; every channel's mean over the whole file is
//! removed, the model is identified on rows 0..N_ID and simulated on rows FROM..FROM+N_VAL from
//! x₀ = 0 and from x₀ estimated there. Prints one JSON object: `singular_values`, the model
//! (`a`, `b`, `c`, `d` row-major nested arrays), `x0_identification`, and per initial state
//! (`zero`, `estimated`) the `x0`, the simulated output `yhat` (rows are samples) and the
//! DaISy `error_pct`.

use std::process::ExitCode;

use mavid::ident::subspace::{self, SubspaceMethod};
use nalgebra::{DMatrix, DVector};
use serde_json::{json, Value};

fn rows(m: &DMatrix<f64>) -> Value {
    Value::from(
        (0..m.nrows())
            .map(|i| m.row(i).iter().copied().collect::<Vec<f64>>())
            .collect::<Vec<_>>(),
    )
}

fn error_pct(y: &DMatrix<f64>, yhat: &DMatrix<f64>) -> f64 {
    let m = y.ncols();
    let sum: f64 = (0..m)
        .map(|c| (y.column(c) - yhat.column(c)).norm() / y.column(c).norm())
        .sum();
    100.0 * sum / m as f64
}

fn run(args: &[String]) -> Result<Value, String> {
    let [file, r, n_id, from, n_val, method, block_rows, order] = args else {
        return Err(
            "usage: subspace_dump FILE.csv INPUTS N_ID FROM N_VAL METHOD BLOCK_ROWS ORDER".into(),
        );
    };
    let num = |s: &String| s.parse::<usize>().map_err(|e| format!("{s}: {e}"));
    let (r, n_id, from, n_val) = (num(r)?, num(n_id)?, num(from)?, num(n_val)?);
    let (block_rows, order) = (num(block_rows)?, num(order)?);
    let method: SubspaceMethod = method.parse().map_err(|e| format!("{e}"))?;
    let mut data = mavid::data::csv::read_csv(std::path::Path::new(file), Some(1.0))
        .map_err(|e| format!("{file}: {e}"))?;
    if let Some(k) = data.index_of("k") {
        data.channels.remove(k);
        data.values = data.values.clone().remove_column(k);
    }
    mavid::experiments::daisy::remove_means(&mut data);
    let v = &data.values;
    if r == 0 || r >= v.ncols() || n_id > v.nrows() || from + n_val > v.nrows() {
        return Err(format!(
            "{file} has {} rows and {} channels",
            v.nrows(),
            v.ncols()
        ));
    }
    let u = v.columns(0, r).into_owned();
    let y = v.columns(r, v.ncols() - r).into_owned();
    let dec = subspace::decompose(
        &u.rows(0, n_id).into_owned(),
        &y.rows(0, n_id).into_owned(),
        method,
        block_rows,
    )
    .map_err(|e| e.to_string())?;
    let (ss, x0_id) = dec
        .realize_with_initial_state(order)
        .map_err(|e| e.to_string())?;
    let (u_val, y_val) = (
        u.rows(from, n_val).into_owned(),
        y.rows(from, n_val).into_owned(),
    );
    let mut runs = serde_json::Map::new();
    let estimated = subspace::estimate_x0(&ss, &u_val, &y_val).map_err(|e| e.to_string())?;
    for (name, x0) in [("zero", DVector::zeros(order)), ("estimated", estimated)] {
        let yhat = subspace::simulate(&ss, &x0, &u_val).map_err(|e| e.to_string())?;
        runs.insert(
            name.into(),
            json!({
                "x0": x0.iter().copied().collect::<Vec<f64>>(),
                "error_pct": error_pct(&y_val, &yhat),
                "yhat": rows(&yhat),
            }),
        );
    }
    Ok(json!({
        "method": method.as_str(),
        "block_rows": block_rows,
        "order": order,
        "singular_values": dec.singular_values(),
        "a": rows(&ss.a),
        "b": rows(&ss.b),
        "c": rows(&ss.c),
        "d": rows(&ss.d),
        "x0_identification": x0_id.iter().copied().collect::<Vec<f64>>(),
        "validation": Value::Object(runs),
    }))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(v) => {
            println!("{v}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("subspace_dump: {e}");
            ExitCode::FAILURE
        }
    }
}
