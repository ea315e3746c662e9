//! `--device` and `--dtype`, shared by every command that runs a model.

use st_model::{DeviceChoice, LoadOptions, Precision};

/// Where and in what precision models run.
#[derive(clap::Args, Debug, Clone, Copy, Default)]
pub struct ComputeArgs {
    /// Where models run: cpu, cuda (GPU 0), cuda:N, or auto (the first GPU when this binary was
    /// built with --features cuda and one is present, else the CPU).
    #[arg(long, default_value = "cpu", value_parser = parse_device)]
    pub device: DeviceChoice,
    /// Compute precision of the weights: f32, bf16 or f16.
    #[arg(long, default_value = "f32", value_parser = parse_dtype)]
    pub dtype: Precision,
}

fn parse_device(s: &str) -> Result<DeviceChoice, String> {
    s.parse().map_err(|e: st_model::ModelError| e.to_string())
}

fn parse_dtype(s: &str) -> Result<Precision, String> {
    s.parse().map_err(|e: st_model::ModelError| e.to_string())
}

impl ComputeArgs {
    /// Opens the device: the load options of every model the command runs.
    pub fn load_options(&self) -> anyhow::Result<LoadOptions> {
        let device = self.device.resolve()?;
        st_model::device::check_precision(&device, self.dtype)?;
        if !device.is_cpu() {
            tracing::info!("models run on {} in {}", self.device, self.dtype);
        }
        Ok(LoadOptions {
            dtype: self.dtype.dtype(),
            device,
            ..LoadOptions::default()
        })
    }
}
