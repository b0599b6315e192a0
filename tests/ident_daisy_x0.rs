//! The initial state of a held-out free run: on every DaISy set, a model identified on the
//! identification part and simulated on the validation part alone scores no worse from the
//! initial state estimated there (`--x0 estimate`) than from rest (`--x0 zero`). Skipped when
//! ../shared/data/daisy is absent.

use mavid::data::Dataset;
use mavid::experiments::daisy;
use mavid::ident::initial::InitialState;
use mavid::ident::{self, AntecedentStructure, IdentifySettings};

#[path = "common/skip.rs"]
mod skip;

/// (file, inputs, outputs, identification samples, validation samples) of
/// ../shared/data/README.md; ball_and_beam is validated on its identification data.
const SPLITS: [(&str, usize, usize, usize, usize); 10] = [
    ("ball_and_beam.csv", 1, 1, 1000, 1000),
    ("cd_player_arm.csv", 2, 2, 1500, 548),
    ("cstr.csv", 1, 2, 3000, 979),
    ("dryer.csv", 1, 1, 750, 250),
    ("dryer2.csv", 3, 3, 600, 267),
    ("evaporator.csv", 3, 3, 5000, 1305),
    ("heat_exchanger.csv", 1, 1, 3000, 1000),
    ("ph_neutralization.csv", 2, 1, 1500, 501),
    ("robot_arm.csv", 1, 1, 800, 224),
    ("thermic_wall.csv", 2, 1, 1000, 680),
];

fn rows(d: &Dataset, from: usize, n: usize) -> Dataset {
    Dataset {
        values: d.values.rows(from, n).into_owned(),
        start_time: d.start_time + from as f64 * d.sample_time,
        ..d.clone()
    }
}

/// Mean DaISy relative error % of the free run (samples k ≥ s).
fn error_pct(model: &ident::FuzzyModel, d: &Dataset, x0: InitialState) -> f64 {
    let e = mavid::job::evaluate(model, d, x0).unwrap();
    let f = &e.validation.free_run;
    assert!(
        !f.is_empty(),
        "free run diverged: {:?}",
        e.validation.free_run_error
    );
    f.iter().map(|m| m.rel_err_pct).sum::<f64>() / f.len() as f64
}

#[test]
fn on_every_daisy_set_the_estimated_initial_state_is_no_worse_than_rest() {
    let Some(dir) = daisy::daisy_dir(None) else {
        skip::skip(
            "ident_daisy_x0/on_every_daisy_set_the_estimated_initial_state_is_no_worse_than_rest",
            "no ../shared/data/daisy (set MAVID_SHARED_DATA)",
        );
        return;
    };
    for (file, r, m, n_id, n_val) in SPLITS {
        let mut data = mavid::data::csv::read_csv(&dir.join(file), Some(1.0)).unwrap();
        if let Some(k) = data.index_of("k") {
            data.channels.remove(k);
            data.values = data.values.clone().remove_column(k);
        }
        daisy::remove_means(&mut data);
        let u: Vec<String> = (1..=r).map(|i| format!("u{i}")).collect();
        let y: Vec<String> = (1..=m).map(|i| format!("y{i}")).collect();
        let u: Vec<&str> = u.iter().map(String::as_str).collect();
        let y: Vec<&str> = y.iter().map(String::as_str).collect();
        let mut settings = IdentifySettings {
            rules: 1,
            s: 10,
            alpha: 15,
            beta: 15,
            order: None,
            least_squares: ident::okid::LeastSquares::MinimumNorm,
            ..IdentifySettings::default()
        };
        settings.antecedent.structure = AntecedentStructure::Linear;
        let model = ident::identify(&rows(&data, 0, n_id), &u, &y, &settings).unwrap();
        let from = if n_val == n_id { 0 } else { n_id };
        let val = rows(&data, from, n_val);
        let est = error_pct(&model, &val, InitialState::Estimate);
        let zero = error_pct(&model, &val, InitialState::Zero);
        println!(
            "{file}: n = {}, x0 estimate {est:.2} %, x0 zero {zero:.2} %",
            model.order
        );
        assert!(est <= zero + 1e-9, "{file}: estimate {est} > zero {zero}");
    }
}
