//! The default `identify --auto` on data it was not developed on (`experiments::generalise`):
//! every DaISy set in ../shared/data/daisy and every ArduCopter log in
//! ../shared/data/flight-logs (skipped, not passed, where the folder is absent).
//!
//! What is asserted is what the tool guarantees, not a figure tuned to these sets: no model
//! diverges; on every DaISy set the model beats predicting zero (error below 100 %); on every
//! log axis where the tool offers the trivial model its figures are exactly the trivial
//! baseline's, and no axis diverges. The per-set figures are printed (`mavid bench quality
//! --generalise-only` prints the same table).

use mavid::experiments::{daisy, generalise};

#[path = "common/skip.rs"]
mod skip;

#[test]
fn every_daisy_set_gives_a_model_that_does_not_diverge_and_beats_zero() {
    let Some(dir) = daisy::daisy_dir(None) else {
        skip::skip(
            "ident_generalise/every_daisy_set_gives_a_model_that_does_not_diverge_and_beats_zero",
            "no ../shared/data/daisy (set MAVID_SHARED_DATA)",
        );
        return;
    };
    let rows = generalise::daisy_rows(&dir).unwrap();
    assert_eq!(rows.len(), generalise::ALL_SETS.len());
    for r in &rows {
        println!(
            "{:<22} mavid {:?} best linear {:?} published {:.2} ({})",
            r.set, r.mavid_error_pct, r.best_linear_error_pct, r.published_error_pct, r.structure
        );
    }
    for r in &rows {
        let e = r.mavid_error_pct.unwrap_or(f64::INFINITY);
        assert!(e.is_finite() && e < 100.0, "{}: {e}", r.set);
        let o = r.offset_share_pct.unwrap_or(f64::NAN);
        assert!((0.0..=100.0).contains(&o), "{}: offset share {o}", r.set);
    }
}

#[test]
fn flight_logs_keep_the_trivial_model_where_nothing_beats_it() {
    let Some(dir) = generalise::logs_dir(None) else {
        skip::skip(
            "ident_generalise/flight_logs_keep_the_trivial_model_where_nothing_beats_it",
            "no ../shared/data/flight-logs (set MAVID_SHARED_DATA)",
        );
        return;
    };
    let rows = generalise::log_rows(&dir);
    assert!(rows.len() >= 8, "{} logs", rows.len());
    let mut axes = 0;
    for r in &rows {
        assert!(r.error.is_none(), "{}: {:?}", r.log, r.error);
        for a in &r.axes {
            println!(
                "{:<30} {:<10} mavid {:?} trivial {:?} ratio {:?}{}",
                r.log,
                a.output,
                a.mavid_vaf_pct,
                a.trivial_vaf_pct,
                a.residual_ratio,
                if a.trivial_chosen { " (trivial)" } else { "" }
            );
            let (m, t) = (a.mavid_vaf_pct.unwrap(), a.trivial_vaf_pct.unwrap());
            assert!(m.is_finite(), "{} {}: diverged", r.log, a.output);
            if a.trivial_chosen {
                assert!((m - t).abs() < 1e-9, "{} {}: {m} vs {t}", r.log, a.output);
            }
            axes += 1;
        }
    }
    assert_eq!(axes, 3 * rows.len());
    // Somewhere the tool finds nothing better than the trivial model and says so.
    assert!(rows.iter().flat_map(|r| &r.axes).any(|a| a.trivial_chosen));
}
