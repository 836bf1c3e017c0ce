//! Instruction-following agents (issue: follower agent).
