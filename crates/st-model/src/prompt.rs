//! Prompt token sequences.
//!
//! * SpatialVLA / ST-VLA: `N x <image>`, `<bos>`, the lower-cased instruction, `"\n"` (no question
//!   template); the Ego3D term uses the raw depth (SpatialVLA) or the traced depth (ST-VLA).
//! * TraceVLA-style baseline: the original image and the image with traces drawn on it, both given
//!   to the model: `N x <image>` (original), the separator id, `N x <image>` (traced), `<bos>`,
//!   instruction, `"\n"`. `pixel_values` (and `depth`, `intrinsics`) then hold 2 images per
//!   prompt, original first: the `<image>` slots are filled in order. The prompt stays one
//!   bidirectional prefix, and positions are 1-based over the whole (2N + 2 + L)-token sequence.

use crate::error::{ModelError, Result};

/// How the images enter the prompt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputMode {
    /// One image (SpatialVLA with raw depth, or ST-VLA with traced depth).
    Single,
    /// TraceVLA-style: original and traced image, separated by `separator`.
    TraceVla {
        /// The separator token id (Gemma's `"\n"`, 108, in our runs).
        separator: u32,
    },
}

impl InputMode {
    /// Images per prompt.
    #[must_use]
    pub fn images(&self) -> usize {
        match self {
            Self::Single => 1,
            Self::TraceVla { .. } => 2,
        }
    }
}

/// The separator between the two images of a TraceVLA-style prompt: Gemma's `"\n"`.
pub const TRACEVLA_SEPARATOR: u32 = 108;

/// The prompt ids for `text_ids` (the tokenised lower-cased instruction followed by `"\n"`).
#[must_use]
pub fn prompt_ids(
    mode: InputMode,
    image_token: u32,
    n_image_tokens: usize,
    bos: u32,
    text_ids: &[u32],
) -> Vec<u32> {
    let mut ids = vec![image_token; n_image_tokens];
    if let InputMode::TraceVla { separator } = mode {
        ids.push(separator);
        ids.extend(std::iter::repeat_n(image_token, n_image_tokens));
    }
    ids.push(bos);
    ids.extend_from_slice(text_ids);
    ids
}

/// The default limit on an instruction's tokens: SimplerEnv's and LIBERO's instructions are
/// under 40, and attention memory grows with the square of the prompt.
pub const DEFAULT_MAX_TEXT_TOKENS: usize = 512;

/// Token ids of an instruction as SpatialVLA's processor makes them: trimmed, lower-cased,
/// followed by `"\n"`, no bos. An instruction of more than `max_tokens` tokens is refused (it
/// is checked in bytes first, so a huge prompt is not tokenised at all: a token holds at least
/// one byte).
pub fn instruction_ids(
    tokenizer: &tokenizers::Tokenizer,
    instruction: &str,
    max_tokens: usize,
) -> Result<Vec<u32>> {
    let too_long = |n: &str| ModelError::Input {
        name: "prompt".into(),
        message: format!(
            "{n}, more than the limit of {max_tokens} tokens (raise it with --max-prompt-tokens)"
        ),
    };
    let text = format!("{}\n", instruction.trim().to_lowercase());
    if text.len() > max_tokens.saturating_mul(MAX_BYTES_PER_TOKEN) {
        return Err(too_long(&format!("{} bytes", text.len())));
    }
    let ids = tokenizer
        .encode(text.as_str(), false)
        .map_err(|e| ModelError::Input {
            name: "prompt".into(),
            message: format!("tokenizer: {e}"),
        })?
        .get_ids()
        .to_vec();
    if ids.len() > max_tokens {
        return Err(too_long(&format!("{} tokens", ids.len())));
    }
    Ok(ids)
}

/// Bytes per token above which [`instruction_ids`] refuses a prompt before tokenising it.
const MAX_BYTES_PER_TOKEN: usize = 64;

/// Text ids for checkpoints without a `tokenizer.json` (e.g. the upstream tiny fixture): byte
/// `b` of `text` becomes `FIRST_BYTE_ID + b`, the ids of [`crate::byte_tokenizer`]'s
/// `tokenizer.json`, wrapped modulo the room below `image_token` when a config has fewer than
/// 256 free text ids, so ids stay clear of pad/eos/bos (0, 1, 2), `<image>` and the action ids.
#[must_use]
pub fn byte_text_ids(text: &str, image_token: u32) -> Vec<u32> {
    let first = crate::byte_tokenizer::FIRST_BYTE_ID;
    let span = image_token.saturating_sub(first).max(1);
    text.bytes().map(|b| first + u32::from(b) % span).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_ids_stay_below_the_image_token() {
        let ids = byte_text_ids("put the spoon on the towel\n", 299);
        assert!(ids.iter().all(|&i| (3..299).contains(&i)));
        assert_eq!(ids.len(), 27);
    }

    #[test]
    fn long_instructions_are_refused_and_short_ones_encoded() {
        let cfg = crate::config::SpatialVlaConfig::preset("small").unwrap();
        let json = crate::byte_tokenizer::byte_tokenizer_json(&cfg).unwrap();
        let tok = tokenizers::Tokenizer::from_bytes(json.as_bytes()).unwrap();
        let ids = instruction_ids(&tok, "  Put Carrot  ", 16).unwrap();
        assert_eq!(ids, byte_text_ids("put carrot\n", cfg.image_token_index));
        // 16 tokens pass, 17 do not (byte tokenizer: one token per byte, "\n" included).
        assert_eq!(
            instruction_ids(&tok, &"a".repeat(15), 16).unwrap().len(),
            16
        );
        let err = instruction_ids(&tok, &"a".repeat(16), 16)
            .unwrap_err()
            .to_string();
        assert!(err.contains("prompt") && err.contains("17 tokens"), "{err}");
        // A huge prompt is refused by its bytes, before tokenising.
        let err = instruction_ids(&tok, &"a".repeat(1 << 20), 16)
            .unwrap_err()
            .to_string();
        assert!(err.contains("bytes"), "{err}");
    }

    #[test]
    fn tracevla_sequence_layout() {
        let s = prompt_ids(InputMode::Single, 9, 3, 2, &[5, 6]);
        assert_eq!(s, vec![9, 9, 9, 2, 5, 6]);
        let t = prompt_ids(InputMode::TraceVla { separator: 108 }, 9, 3, 2, &[5]);
        assert_eq!(t, vec![9, 9, 9, 108, 9, 9, 9, 2, 5]);
    }
}
