//! Instruction-following agents for R2R.
//!
//! - [`tokenizer`]: the word-level instruction tokenizer, trained on R2R train instructions
//!   and shared with the compatibility model.

pub mod tokenizer;
