//! Imagination: the Pathdreamer-style world model (issue: world model).
