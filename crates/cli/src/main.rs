//! The `formation` command line (work in progress).
fn main() {}
