//! The per-episode Spatial Traces step pipeline.
