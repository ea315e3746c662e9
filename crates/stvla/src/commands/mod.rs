//! One module a subcommand: each parses its arguments into a plain struct, builds the objects and runs.

pub mod compute;
pub mod dagger;
pub mod data;
pub mod demo;
pub mod depth;
pub mod eval;
pub mod model;
pub mod policy;
pub mod serve;
pub mod sim;
pub mod trace;
pub mod track;
pub mod tracker;
pub mod train;
