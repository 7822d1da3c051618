//! No code. The crate exists for its Cargo.toml: it asks for the third-party features the
//! workspace's build uses, so that the CLI's ground build reuses the workspace's compiled
//! dependencies instead of compiling 173 of them again.
