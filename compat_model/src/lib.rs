//! The instruction-trajectory compatibility model (issue: compatibility model).
