//! Tables and plots (polars, plotters): the thin output layer.
