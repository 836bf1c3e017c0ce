//! `vln-bench train …`: every model the harness ships is trained by one of these commands.

mod tokenizer;

use anyhow::Result;

use super::Globals;

/// Subcommands of `vln-bench train`.
#[derive(Debug, clap::Subcommand)]
pub enum TrainCommand {
    /// Train the word-level instruction tokenizer on the R2R train instructions
    Tokenizer(tokenizer::TokenizerArgs),
}

pub fn run(g: &Globals, cmd: TrainCommand) -> Result<()> {
    match cmd {
        TrainCommand::Tokenizer(args) => tokenizer::run(g, args),
    }
}
