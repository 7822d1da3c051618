// Cargo builds a crate's build-dependencies only when it has a build script: this empty one is
// what makes the host-side features above count.
fn main() {}
