//! Query points on a regular grid with CoTracker's margin.
