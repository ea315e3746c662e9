//! A byte-level `tokenizer.json` for small checkpoints made here (the published SpatialVLA
//! checkpoints ship Gemma's tokenizer): every UTF-8 byte is one token, ids `first_id ..
//! first_id + 256`, with the special tokens `<pad>`, `<eos>`, `<bos>` and `<image>` at the
//! config's ids. The file is in the Hugging Face `tokenizers` format, so both the `tokenizers`
//! crate and `transformers` load it.

use std::path::Path;

use serde_json::json;

use crate::config::SpatialVlaConfig;
use crate::error::{ModelError, Result};

/// Ids of the 256 byte tokens start here.
pub const FIRST_BYTE_ID: u32 = 3;

/// GPT-2's byte-to-character map used by the byte-level pre-tokenizer.
fn byte_chars() -> Vec<char> {
    let printable = |b: u32| (33..=126).contains(&b) || (161..=172).contains(&b) || b >= 174;
    let mut extra = 0;
    (0u32..256)
        .map(|b| {
            let cp = if printable(b) {
                b
            } else {
                extra += 1;
                255 + extra
            };
            char::from_u32(cp).unwrap_or('?')
        })
        .collect()
}

/// The `tokenizer.json` text for `cfg`; the byte ids must fit below the image token and the
/// action tokens.
pub fn byte_tokenizer_json(cfg: &SpatialVlaConfig) -> Result<String> {
    let last = FIRST_BYTE_ID + 255;
    let specials = [
        cfg.pad_token_id,
        cfg.eos_token_id,
        cfg.bos_token_id,
        cfg.image_token_index,
    ];
    let reserved = specials
        .iter()
        .any(|&s| (FIRST_BYTE_ID..=last).contains(&s));
    if reserved || cfg.action_token_begin_idx <= last {
        return Err(ModelError::Config(format!(
            "byte tokenizer needs ids {FIRST_BYTE_ID}..={last} free of special tokens \
             {specials:?} and below action_token_begin_idx {}",
            cfg.action_token_begin_idx
        )));
    }
    let vocab: serde_json::Map<String, serde_json::Value> = byte_chars()
        .into_iter()
        .enumerate()
        .map(|(i, c)| (c.to_string(), json!(FIRST_BYTE_ID as usize + i)))
        .collect();
    let added: Vec<_> = [
        (cfg.pad_token_id, "<pad>"),
        (cfg.eos_token_id, "<eos>"),
        (cfg.bos_token_id, "<bos>"),
        (cfg.image_token_index, "<image>"),
    ]
    .iter()
    .map(|(id, content)| {
        json!({"id": id, "content": content, "single_word": false, "lstrip": false,
            "rstrip": false, "normalized": false, "special": true})
    })
    .collect();
    let byte_level = json!({"type": "ByteLevel", "add_prefix_space": false,
        "trim_offsets": false, "use_regex": false});
    let v = json!({
        "version": "1.0",
        "truncation": null,
        "padding": null,
        "added_tokens": added,
        "normalizer": null,
        "pre_tokenizer": byte_level,
        "post_processor": null,
        "decoder": byte_level,
        "model": {"type": "BPE", "dropout": null, "unk_token": null,
            "continuing_subword_prefix": null, "end_of_word_suffix": null, "fuse_unk": false,
            "byte_fallback": false, "ignore_merges": false, "vocab": vocab, "merges": []}
    });
    serde_json::to_string_pretty(&v).map_err(|e| ModelError::Config(e.to_string()))
}

/// Writes the byte-level `tokenizer.json` (and a `tokenizer_config.json`) into `dir`.
pub fn write_byte_tokenizer(dir: &Path, cfg: &SpatialVlaConfig) -> Result<()> {
    let text = byte_tokenizer_json(cfg)?;
    st_core::io::write_atomic(&dir.join("tokenizer.json"), text.as_bytes())?;
    let tc = json!({"tokenizer_class": "PreTrainedTokenizerFast", "bos_token": "<bos>",
        "eos_token": "<eos>", "pad_token": "<pad>", "model_max_length": 1024});
    let tc = serde_json::to_string_pretty(&tc).map_err(|e| ModelError::Config(e.to_string()))?;
    st_core::io::write_atomic(&dir.join("tokenizer_config.json"), tc.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_map_to_their_ids_and_back() {
        let cfg = SpatialVlaConfig::tiny();
        let tok = tokenizers::Tokenizer::from_bytes(byte_tokenizer_json(&cfg).unwrap()).unwrap();
        let text = "put carrot on plate\n";
        let ids = tok.encode(text, false).unwrap().get_ids().to_vec();
        let want: Vec<u32> = text.bytes().map(|b| FIRST_BYTE_ID + u32::from(b)).collect();
        assert_eq!(ids, want);
        assert_eq!(tok.decode(&ids, false).unwrap(), text);
        let ids = tok.encode("é", false).unwrap().get_ids().to_vec();
        assert_eq!(ids, vec![FIRST_BYTE_ID + 0xc3, FIRST_BYTE_ID + 0xa9]);
    }

    #[test]
    fn refuses_configs_whose_ids_collide() {
        let mut cfg = SpatialVlaConfig::tiny();
        cfg.action_token_begin_idx = 100;
        assert!(byte_tokenizer_json(&cfg).is_err());
    }
}
