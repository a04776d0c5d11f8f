//! Rod benchmark (placeholder being written).
