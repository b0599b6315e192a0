//! SVG plots (plotters) and the self-contained HTML report of an identified model.
