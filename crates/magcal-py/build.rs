//! No build step: this script exists so that the build-dependencies of Cargo.toml (feature
//! alignment with the rest of the workspace) take part in the build.

fn main() {}
