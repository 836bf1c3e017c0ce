//! Runs that write their results as they go: one JSON line per finished episode, resumed
//! after an interruption, split into shards and merged back.

pub mod journal;
pub mod record;
pub mod shard;
