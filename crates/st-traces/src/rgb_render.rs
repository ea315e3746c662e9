//! Drawing traces onto RGB frames for people and for the TraceVLA-style baseline.
