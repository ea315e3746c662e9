//! Where and in what precision a model runs: `--device cpu|cuda[:N]|auto` and
//! `--dtype f32|bf16|f16`, resolved to candle's [`Device`] and [`DType`] with errors that name
//! the fix (a binary built without CUDA, no GPU, an ordinal out of range, too little memory).

use std::fmt;
use std::str::FromStr;

use candle_core::{DType, Device};

use crate::error::{ModelError, Result};

/// A device as the user names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DeviceChoice {
    /// The host (the default).
    #[default]
    Cpu,
    /// GPU number `N` (`cuda` is `cuda:0`).
    Cuda(usize),
    /// The first GPU when the binary was built with CUDA and one is present, else the CPU.
    Auto,
}

impl FromStr for DeviceChoice {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "cpu" => Ok(Self::Cpu),
            "cuda" => Ok(Self::Cuda(0)),
            "auto" => Ok(Self::Auto),
            _ => s
                .strip_prefix("cuda:")
                .and_then(|n| n.parse().ok())
                .map(Self::Cuda)
                .ok_or_else(|| {
                    ModelError::Device(format!(
                        "device `{s}`: expected cpu, cuda, cuda:N (N a GPU number) or auto"
                    ))
                }),
        }
    }
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Cpu => f.write_str("cpu"),
            Self::Cuda(n) => write!(f, "cuda:{n}"),
            Self::Auto => f.write_str("auto"),
        }
    }
}

impl serde::Serialize for DeviceChoice {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for DeviceChoice {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Whether this binary was built with CUDA (`--features cuda`).
#[must_use]
pub fn cuda_compiled() -> bool {
    cfg!(feature = "cuda")
}

/// The devices this binary can run on, for `--version` and `model info`.
#[must_use]
pub fn supported_devices() -> &'static str {
    if cuda_compiled() {
        "cpu, cuda"
    } else {
        "cpu (built without --features cuda)"
    }
}

impl DeviceChoice {
    /// Opens the device.
    pub fn resolve(self) -> Result<Device> {
        match self {
            Self::Cpu => Ok(Device::Cpu),
            Self::Auto if !cuda_compiled() => Ok(Device::Cpu),
            Self::Auto => Ok(Device::new_cuda(0).unwrap_or(Device::Cpu)),
            Self::Cuda(_) if !cuda_compiled() => Err(ModelError::Device(format!(
                "--device {self}: this stvla was built without CUDA; build it with \
                 `tools/cuda/build.sh` (cargo build --features cuda) or use --device cpu"
            ))),
            Self::Cuda(n) => Device::new_cuda(n).map_err(|e| {
                ModelError::Device(format!(
                    "--device {self}: no such GPU ({e}); `nvidia-smi -L` lists the GPUs, or use \
                     --device cpu"
                ))
            }),
        }
    }
}

/// A compute precision as the user names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Precision {
    /// 32-bit floats (the default; what the parity tests hold to 1e-3).
    #[default]
    F32,
    /// bfloat16 (SpatialVLA's own inference dtype).
    Bf16,
    /// IEEE half.
    F16,
}

impl FromStr for Precision {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "f32" | "float32" => Ok(Self::F32),
            "bf16" | "bfloat16" => Ok(Self::Bf16),
            "f16" | "float16" => Ok(Self::F16),
            _ => Err(ModelError::Device(format!(
                "dtype `{s}`: expected f32, bf16 or f16"
            ))),
        }
    }
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::F32 => "f32",
            Self::Bf16 => "bf16",
            Self::F16 => "f16",
        })
    }
}

impl Precision {
    /// candle's dtype.
    #[must_use]
    pub fn dtype(self) -> DType {
        match self {
            Self::F32 => DType::F32,
            Self::Bf16 => DType::BF16,
            Self::F16 => DType::F16,
        }
    }
}

/// Refuses a precision the device cannot compute in: candle's CPU matrix products have no
/// bf16 kernel (f32 and f16 run there).
pub fn check_precision(device: &Device, precision: Precision) -> Result<()> {
    if device.is_cpu() && precision == Precision::Bf16 {
        return Err(ModelError::Device(
            "--dtype bf16 needs a GPU (--device cuda): the CPU has no bf16 matrix product; use \
             --dtype f32 or f16 on the CPU"
                .into(),
        ));
    }
    Ok(())
}

/// Free and total bytes of a GPU's memory; `None` on the CPU.
pub fn memory_info(device: &Device) -> Result<Option<(usize, usize)>> {
    #[cfg(feature = "cuda")]
    if let Device::Cuda(d) = device {
        return d
            .cuda_stream()
            .context()
            .mem_get_info()
            .map(Some)
            .map_err(|e| ModelError::Device(format!("GPU memory query: {e}")));
    }
    let _ = device;
    Ok(None)
}

/// Refuses to load `needed` bytes of weights onto a GPU with less free memory, naming both.
pub fn check_fits(device: &Device, needed: usize, what: &str) -> Result<()> {
    if let Some((free, total)) = memory_info(device)? {
        if needed > free {
            return Err(ModelError::Device(format!(
                "{what}: needs {needed} bytes of GPU memory for its weights, the GPU has {free} \
                 free of {total}; use --dtype bf16 (half the bytes of f32), a smaller model or \
                 --device cpu"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_parse_and_print_back() {
        for (s, d) in [
            ("cpu", DeviceChoice::Cpu),
            ("cuda", DeviceChoice::Cuda(0)),
            ("cuda:3", DeviceChoice::Cuda(3)),
            ("auto", DeviceChoice::Auto),
        ] {
            assert_eq!(s.parse::<DeviceChoice>().unwrap(), d);
        }
        assert_eq!(DeviceChoice::Cuda(3).to_string(), "cuda:3");
        for bad in ["gpu", "cuda:", "cuda:x", "cuda:-1", "CPU"] {
            let e = bad.parse::<DeviceChoice>().unwrap_err().to_string();
            assert!(e.contains(bad) && e.contains("cuda:N"), "{e}");
        }
    }

    #[test]
    fn precisions_parse() {
        assert_eq!("bf16".parse::<Precision>().unwrap().dtype(), DType::BF16);
        assert_eq!("f32".parse::<Precision>().unwrap().dtype(), DType::F32);
        assert_eq!("float16".parse::<Precision>().unwrap().dtype(), DType::F16);
        let e = "f64".parse::<Precision>().unwrap_err().to_string();
        assert!(e.contains("f64") && e.contains("bf16"), "{e}");
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn cuda_on_a_cpu_build_names_the_fix_and_auto_falls_back() {
        let e = DeviceChoice::Cuda(1).resolve().unwrap_err().to_string();
        assert!(
            e.contains("--device cuda:1") && e.contains("--features cuda"),
            "{e}"
        );
        assert!(DeviceChoice::Auto.resolve().unwrap().is_cpu());
        assert!(DeviceChoice::Cpu.resolve().unwrap().is_cpu());
        assert!(check_fits(&Device::Cpu, usize::MAX, "x").is_ok());
        let e = check_precision(&Device::Cpu, Precision::Bf16)
            .unwrap_err()
            .to_string();
        assert!(e.contains("bf16") && e.contains("--device cuda"), "{e}");
        assert!(check_precision(&Device::Cpu, Precision::F16).is_ok());
    }
}
