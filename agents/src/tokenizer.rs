//! The instruction tokenizer: lower-cased, accent-stripped words and punctuation, a word-level
//! vocabulary of the R2R train instructions (HF `tokenizers`), saved as one JSON file.

use std::path::Path;

use tokenizers::decoders::DecoderWrapper;
use tokenizers::models::wordlevel::{WordLevel, WordLevelTrainerBuilder};
use tokenizers::normalizers::{Lowercase, Sequence, StripAccents, NFD};
use tokenizers::pre_tokenizers::whitespace::Whitespace;
use tokenizers::processors::PostProcessorWrapper;
use tokenizers::{AddedToken, Tokenizer, TokenizerBuilder, TokenizerImpl};

/// Padding (id 0).
pub const PAD: &str = "[PAD]";
/// Words outside the vocabulary (id 1).
pub const UNK: &str = "[UNK]";

/// Errors of training, saving and loading the tokenizer.
#[derive(Debug, thiserror::Error)]
pub enum TokenizerError {
    /// The tokenizer file could not be read or parsed.
    #[error("cannot load tokenizer {path}: {msg}; train one with `vln-bench train tokenizer`")]
    Load {
        /// The file.
        path: String,
        /// What went wrong.
        msg: String,
    },
    /// Training or saving failed.
    #[error("tokenizer: {0}")]
    Other(String),
}

fn other(e: impl std::fmt::Display) -> TokenizerError {
    TokenizerError::Other(e.to_string())
}

/// The trained tokenizer.
#[derive(Clone)]
pub struct InstructionTokenizer {
    inner: Tokenizer,
    pad: u32,
}

impl std::fmt::Debug for InstructionTokenizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InstructionTokenizer")
            .field("vocab_size", &self.vocab_size())
            .finish()
    }
}

impl InstructionTokenizer {
    /// Trains a word-level vocabulary on `texts`: every word seen at least `min_count` times,
    /// after [`PAD`] and [`UNK`].
    pub fn train<'a>(
        texts: impl Iterator<Item = &'a str> + Send,
        min_count: u64,
    ) -> Result<Self, TokenizerError> {
        let mut trainer = WordLevelTrainerBuilder::default()
            .min_frequency(min_count)
            .vocab_size(100_000)
            .show_progress(false)
            .special_tokens(vec![
                AddedToken::from(PAD, true),
                AddedToken::from(UNK, true),
            ])
            .build()
            .map_err(other)?;
        let model = WordLevel::builder()
            .unk_token(UNK.to_string())
            .build()
            .map_err(other)?;
        let mut tok: TokenizerImpl<
            WordLevel,
            Sequence,
            Whitespace,
            PostProcessorWrapper,
            DecoderWrapper,
        > = TokenizerBuilder::new()
            .with_model(model)
            .with_normalizer(Some(Sequence::new(vec![
                NFD.into(),
                StripAccents.into(),
                Lowercase.into(),
            ])))
            .with_pre_tokenizer(Some(Whitespace {}))
            .with_post_processor(None)
            .with_decoder(None)
            .build()
            .map_err(other)?;
        tok.train(&mut trainer, texts).map_err(other)?;
        let json = tok.to_string(false).map_err(other)?;
        Self::from_json(&json)
    }

    fn from_json(json: &str) -> Result<Self, TokenizerError> {
        let inner: Tokenizer = json.parse().map_err(other)?;
        let pad = inner
            .token_to_id(PAD)
            .ok_or_else(|| other("the vocabulary has no [PAD]"))?;
        Ok(InstructionTokenizer { inner, pad })
    }

    /// Loads a tokenizer saved by [`InstructionTokenizer::save`].
    pub fn load(path: &Path) -> Result<Self, TokenizerError> {
        let load_err = |msg: String| TokenizerError::Load {
            path: path.display().to_string(),
            msg,
        };
        let json = std::fs::read_to_string(path).map_err(|e| load_err(e.to_string()))?;
        Self::from_json(&json).map_err(|e| load_err(e.to_string()))
    }

    /// Writes the tokenizer as one JSON file.
    pub fn save(&self, path: &Path) -> Result<(), TokenizerError> {
        let json = self.inner.to_string(true).map_err(other)?;
        r2r::fs::write_atomic(path, json.as_bytes())
            .map_err(|e| other(format!("cannot write {}: {e}", path.display())))
    }

    /// Vocabulary size, special tokens included.
    pub fn vocab_size(&self) -> usize {
        self.inner.get_vocab_size(true)
    }

    /// The id of [`PAD`].
    pub fn pad_id(&self) -> u32 {
        self.pad
    }

    /// The token ids of `text`, at most `max_len` of them (the rest is cut).
    pub fn encode(&self, text: &str, max_len: usize) -> Result<Vec<u32>, TokenizerError> {
        let enc = self.inner.encode(text, false).map_err(other)?;
        let mut ids = enc.get_ids().to_vec();
        ids.truncate(max_len);
        Ok(ids)
    }

    /// The token of an id.
    pub fn token(&self, id: u32) -> Option<String> {
        self.inner.id_to_token(id)
    }

    /// For each token id, its word in the caption vocabulary `vocab` plus one (0 for a token
    /// that is no caption word: punctuation, function words, words the captions never use):
    /// what the follower's word-match cue reads. Both tokenizers normalise alike, and the
    /// vocabulary folds plurals, so "chairs" is the captions' "chair".
    pub fn caption_word_map(&self, vocab: &r2r::observation::language::CaptionVocab) -> Vec<u32> {
        (0..self.vocab_size() as u32)
            .map(|id| {
                self.token(id)
                    .and_then(|t| vocab.id(&t))
                    .map_or(0, |w| u32::from(w) + 1)
            })
            .collect()
    }

    /// The tokens of `text` as strings (for inspection).
    pub fn tokens(&self, text: &str) -> Result<Vec<String>, TokenizerError> {
        Ok(self
            .inner
            .encode(text, false)
            .map_err(other)?
            .get_tokens()
            .to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trains_saves_loads_and_encodes() {
        let texts = [
            "Walk past the couch and stop.",
            "Walk to the couch, then stop at the door.",
            "Turn left at the door and WALK.",
        ];
        let tok = InstructionTokenizer::train(texts.iter().copied(), 2).unwrap();
        assert_eq!(tok.pad_id(), 0);
        let toks = tok.tokens("Walk past the Sofa.").unwrap();
        assert_eq!(toks, vec!["walk", UNK, "the", UNK, "."]);
        let tmp = tempfile::tempdir().unwrap();
        let f = tmp.path().join("tok.json");
        tok.save(&f).unwrap();
        let back = InstructionTokenizer::load(&f).unwrap();
        assert_eq!(back.vocab_size(), tok.vocab_size());
        assert_eq!(
            back.encode("walk the door", 10).unwrap(),
            tok.encode("walk the door", 10).unwrap()
        );
        assert_eq!(back.encode("walk the door", 2).unwrap().len(), 2);
        let err = InstructionTokenizer::load(&tmp.path().join("none.json")).unwrap_err();
        assert!(err.to_string().contains("vln-bench train tokenizer"));
    }
}
