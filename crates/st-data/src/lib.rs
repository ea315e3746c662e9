//! Datasets: Bridge RLDS/TFRecord reader, the project's episode store, statistics, training samples with traces.
