//! Candle models of ST-VLA: SigLIP, Gemma2, Ego3D, the SpatialVLA composition, action tokenizer, HF checkpoint loading.
