//! `vln-bench train tokenizer`.

use std::path::PathBuf;
use std::time::Instant;

use agents::tokenizer::InstructionTokenizer;
use anyhow::{bail, Context, Result};
use harness::lock::Lock;
use r2r::{Dataset, Split};

use crate::commands::Globals;

/// Arguments of `vln-bench train tokenizer`.
#[derive(Debug, clap::Args)]
pub struct TokenizerArgs {
    /// Where to write the tokenizer
    #[arg(long, default_value = "models/tokenizer.json")]
    out: PathBuf,
    /// Keep the words seen at least this many times in the train instructions
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..))]
    min_count: u64,
}

pub fn run(g: &Globals, args: TokenizerArgs) -> Result<()> {
    let start = Instant::now();
    let _lock = Lock::file(&args.out)?;
    let data = g.data()?;
    // Only train instructions: the validation and test splits must stay unseen.
    let train = Dataset::load(&data, Split::Train)?;
    let texts: Vec<&str> = train.episodes().map(|e| e.instruction()).collect();
    let tok = InstructionTokenizer::train(texts.iter().copied(), args.min_count)?;
    // PAD and UNK alone: every instruction would be unknown words, which trains nothing.
    if tok.vocab_size() <= 2 {
        bail!(
            "--min-count {} keeps no word of the {} train instructions; nothing written to {}",
            args.min_count,
            texts.len(),
            args.out.display()
        );
    }
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    tok.save(&args.out)?;
    let unknown = texts
        .iter()
        .map(|t| tok.tokens(t))
        .collect::<Result<Vec<_>, _>>()?
        .iter()
        .flatten()
        .fold((0usize, 0usize), |(u, n), t| {
            (u + usize::from(t == agents::tokenizer::UNK), n + 1)
        });
    println!(
        "tokenizer: {} tokens (words seen >= {} times in {} train instructions; {:.2}% of train tokens unknown), wrote {} in {:.1} s",
        tok.vocab_size(),
        args.min_count,
        texts.len(),
        100.0 * unknown.0 as f64 / unknown.1.max(1) as f64,
        args.out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
