//! Job manifests (TOML) and the batch runner.
