//! `vln-bench train compat-match`: the weights of the compatibility ensemble's word-match
//! head, learned on train and scaled on val_seen, written into a copy of the ensemble
//! (`harness::training::word_match`).

use std::path::PathBuf;

use anyhow::Result;
use harness::compat_eval::DEFAULT_MODEL;
use harness::lock::Lock;
use harness::training::word_match::{fit, Options};

use crate::commands::args::{Globals, Tokenizer};

/// Arguments of `vln-bench train compat-match`.
#[derive(Debug, clap::Args)]
pub struct CompatMatchArgs {
    /// The ensemble whose head is fitted (written by `vln-bench compat ensemble`; a head it
    /// has already is replaced)
    #[arg(long, default_value = DEFAULT_MODEL, value_name = "FILE.safetensors")]
    ensemble: PathBuf,
    /// Where to write the ensemble with its head (and its .json beside it)
    #[arg(long, value_name = "FILE.safetensors")]
    out: PathBuf,
    #[command(flatten)]
    tokenizer: Tokenizer,
}

pub fn run(g: &Globals, args: CompatMatchArgs) -> Result<()> {
    let _lock = Lock::file(&args.out)?;
    let data = g.data()?;
    let options = Options {
        ensemble: args.ensemble,
        out: args.out,
        tokenizer: args.tokenizer.tokenizer,
    };
    let fitted = fit(&data, &options)?;
    for line in &fitted.trials {
        eprintln!("{line}");
    }
    println!("{}", fitted.summary);
    Ok(())
}
