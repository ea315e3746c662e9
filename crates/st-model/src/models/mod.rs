//! The networks, one file each in candle-transformers' layout.

pub mod cotracker3;
pub mod ego3d;
pub mod gemma2;
pub mod siglip;
pub mod spatialvla;
pub mod zoedepth;
