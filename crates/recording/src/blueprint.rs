//! The layout a run recording opens on in the viewer.

use estlab_sim::Experiment;
use rerun::blueprint::{Blueprint, Horizontal, Spatial2DView, TimeSeriesView, Vertical};

/// The layout every run recording opens on: the states, the input and NEES
/// stacked on the left, the phase-space and plant views on the right.
pub fn run_blueprint(exp: &Experiment) -> Blueprint {
    let l = exp.layout();
    let mut left: Vec<rerun::blueprint::ContainerLike> = l
        .shown_states()
        .into_iter()
        .map(|k| {
            let s = &l.states[k];
            TimeSeriesView::new(format!("{} ({}), ±2σ", s.symbol, s.unit))
                .with_origin(format!("/{}", s.name))
                .into()
        })
        .collect();
    for i in l.shown_inputs().into_iter().map(|k| &l.inputs[k]) {
        left.push(
            TimeSeriesView::new(format!("{} ({})", i.name, i.unit))
                .with_origin(format!("/{}", i.name))
                .into(),
        );
    }
    // A replayed log has no truth and so no NEES: its consistency view is NIS.
    left.push(if exp.is_replay() {
        TimeSeriesView::new("NIS (no truth in a log)")
            .with_origin("/nis")
            .into()
    } else {
        TimeSeriesView::new("NEES").with_origin("/nees").into()
    });
    // Adaptive filters: the R they use now (Q is in runs.parquet).
    if exp.adapts_noise() {
        left.push(
            TimeSeriesView::new("adapted R")
                .with_origin("/adapted")
                .into(),
        );
    }
    let (up, fo) = (&l.states[l.upright], &l.states[l.focus]);
    Blueprint::new(Horizontal::new([
        Vertical::new(left).into(),
        Vertical::new([
            Spatial2DView::new(format!(
                "phase space ({} →, {} ↓) with 2σ ellipses",
                up.symbol, fo.symbol
            ))
            .with_origin("/phase")
            .into(),
            Spatial2DView::new(l.plant).with_origin("/plant").into(),
        ])
        .into(),
    ]))
}
