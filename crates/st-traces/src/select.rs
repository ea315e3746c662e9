//! Trace selection: which tracks become the step's traces.
