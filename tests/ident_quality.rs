//! The model-quality figures as checks: the Narendra free run with 2–3 rules (the DaISy and
//! flight-log figures are in `ident_generalise.rs`).

use mavid::experiments::narendra;

#[test]
fn narendra_free_run_with_fuzzy_refinement_reaches_the_papers_table() {
    let r = narendra::free_run_rows().unwrap();
    let train = &r.auto.vaf.train_free_run_vaf_pct;
    println!("Narendra auto: {:?}", r.auto);
    // The paper's Table 2 (91.02 / 71.28), here in free run; the paper's own structure
    // diverges in free run (bench narendra).
    assert!(train[0] >= 91.02 && train[1] >= 71.28, "{train:?}");
    assert!(r.auto.structure.starts_with(['2', '3']));
}

#[test]
fn narendra_trained_on_richer_data_reaches_the_papers_table_on_inputs_it_never_saw() {
    // One seed of `bench quality`'s richer-training rows: 1000 samples of rotating sine/cosine
    // segments, affine consequents, the structure chosen on a second experiment; validated
    // in free run on the paper's eq. 42 input and on period 17, neither fitted nor selected on.
    let r = narendra::rich_training_row(1, true).unwrap();
    println!("{r:?}");
    for (key, v) in [
        ("paper input", &r.paper_input_free_run_vaf_pct),
        ("period 17", &r.period_17_free_run_vaf_pct),
    ] {
        assert!(v[0] >= 91.02 && v[1] >= 71.28, "{key}: {v:?}");
    }
    let rules = &r.structure;
    assert!(rules.starts_with(['2', '3']), "{rules}");
}
