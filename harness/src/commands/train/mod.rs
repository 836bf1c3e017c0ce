//! `vln-bench train …`: every model the harness ships is trained by one of these commands.

mod agent;
mod compat;
mod compat_match;
mod structure_gen;
mod tokenizer;
mod view_gen;

use anyhow::Result;

use super::Globals;

/// Subcommands of `vln-bench train`.
#[derive(Debug, clap::Subcommand)]
pub enum TrainCommand {
    /// Train the word-level instruction tokenizer on the R2R train instructions
    Tokenizer(tokenizer::TokenizerArgs),
    /// Train the follower agent by imitation learning on R2R train (teacher, then student
    /// forcing), keeping the checkpoint with the best val_seen SPL
    Agent(agent::AgentArgs),
    /// Train the instruction-trajectory compatibility model (contrastive, hard negatives,
    /// truncated paths)
    Compat(compat::CompatArgs),
    /// Fit the compatibility ensemble's word-match head (how much of the instruction's
    /// caption words are in view along a path): weights learned on train, scaled on val_seen
    CompatMatch(compat_match::CompatMatchArgs),
    /// Train the world model's Structure Generator on random walks over the train scans
    /// (teacher forcing, then recurrent)
    StructureGen(structure_gen::StructureGenArgs),
    /// Train the world model's View Generator (the language of each view) on random walks
    /// over the train scans, over the shipped Structure Generator
    ViewGen(view_gen::ViewGenArgs),
}

pub fn run(g: &Globals, cmd: TrainCommand) -> Result<()> {
    match cmd {
        TrainCommand::Tokenizer(args) => tokenizer::run(g, args),
        TrainCommand::Agent(args) => agent::run(g, args),
        TrainCommand::Compat(args) => compat::run(g, args),
        TrainCommand::CompatMatch(args) => compat_match::run(g, args),
        TrainCommand::StructureGen(args) => structure_gen::run(g, args),
        TrainCommand::ViewGen(args) => view_gen::run(g, args),
    }
}
